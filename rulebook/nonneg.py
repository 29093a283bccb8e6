"""The static proof that every rule's per-state score is >= 0 (a rule is a map to R>=0).

Runs on the IR (typecheck.py) when a file is linted or loaded; `require_nonnegative` turns the
verdicts into errors. The claim is: for every world with any number of objects and every parameter
valuation the constraints allow, the rule's score is >= 0, in real arithmetic, where a quotient by
zero may be any value, `inf` is some positive number, an empty `min` is some positive number and an
empty `max` some negative one (docs/language.md, "The non-negativity contract"), and where these
stand-ins differ from IEEE (a NaN from inf - inf, 0 * inf, 0/0 or a fractional power of a negative,
a quotient by an infinity) is a further goal: `_RealEncoder.hazard` must be unreachable too.
Floating-point rounding and overflow are not modelled: the scorers check every state's value (api.py).

1. *Proof for any number of objects*: each aggregate is encoded through one generic *witness*
   member (a fresh symbolic object): `min`/`max` equal their witness's body when the set is not
   empty; `sum` is >= 0 when its body is proved >= 0 for a generic member (a sub-query); `count` is
   a natural number, >= 1 exactly when a witness satisfies it; `all` false / `any` true have a
   witness. Whatever holds for every value of these symbols holds for every world: unsat is a proof.
0. *Probe*: a fixed, seeded grid of small worlds through the reference interpreter (a NaN, which
   real arithmetic cannot see, or a plain negative value is refuted at once).
2. *Counterexample search*: the exact encoding over 0, 1, ... SEARCH_MAX_OBJECTS symbolic objects,
   first with every divisor non-zero, then without; each model is replayed through the reference
   interpreter and only a negative replay is a counterexample.
A rule neither proved nor refuted is `unknown`: an error unless the rule is declared `unproved`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import z3

from rulebook import ir
from rulebook.backends.reference import BINARY as REF_BINARY
from rulebook.backends.reference import Interpreter, State
from rulebook.backends.z3_backend import AT, Z3Encoder, level, level_env, refusal, value_of
from rulebook.errors import BackendError, NonNegativityError, WorldError

TIMEOUT_MS = 5000  # the proof for any number of objects
SUB_TIMEOUT_MS = 2000  # a `sum`'s "body >= 0" sub-query
SEARCH_TIMEOUT_MS = 2000  # each counterexample query (at most 2 per object count): lint stays bounded
SEARCH_MAX_OBJECTS = 3
MAX_EXPANDED_POWER = 64  # x^k with a larger constant |k| is not expanded into k products
# The work one encoder may do (encoded nodes; a `sum` sub-query counts SUB_QUERY_WORK): nested aggregates
# over per-object defs multiply the encoding at each level (h/nested_objdefs.rb of docs/audit/2026-12-15).
MAX_PROOF_WORK = 200_000
SUB_QUERY_WORK = 2_000


class _OverBudget(Exception):
    """The proof of one rule needs more than MAX_PROOF_WORK: not proved, said so."""


@dataclass(frozen=True)
class NonnegResult:
    rule: str
    status: str  # "proved" | "counterexample" | "unknown"
    detail: str = ""


def _constant(node: ir.Node) -> float | None:
    """The value of a subtree made of numbers and arithmetic only (`3 ^ 2` in `2 ^ 3 ^ 2`), else None."""
    if isinstance(node, ir.Const) and isinstance(node.value, float | int) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ir.Unary) and node.op == "neg":
        v = _constant(node.operand)
        return None if v is None else -v
    if isinstance(node, ir.Binary) and node.op in ("add", "sub", "mul", "div", "pow"):
        a, b = _constant(node.left), _constant(node.right)
        return None if a is None or b is None else float(REF_BINARY[node.op](a, b))
    return None


class _RealEncoder(Z3Encoder):
    """The shared z3 encoding, with the language's infinities and powers made total.

    `inf` (a literal, or a constant that evaluates to it) is a fresh positive real, `-inf` a fresh
    negative one: every comparison `inf` satisfies with a finite number it satisfies with some large
    one. A power with a non-constant or non-integer exponent (other than 1/2) is an unconstrained
    value: sound, only less precise. Divisors are recorded for the counterexample search.
    """

    backend = "nonneg proof"
    semantics = ("visit", "defined", "hazard")

    def __init__(self, program: ir.Program, params, n_objects: int, prefix: str = ""):
        self.divisors: list[z3.ArithRef] = []
        self.work = 0
        super().__init__(program, params, n_objects, prefix)

    def spend(self, amount: int = 1) -> None:
        self.work += amount
        if self.work > MAX_PROOF_WORK:
            raise _OverBudget

    def _encode(self, node: ir.Node, env):
        self.spend()
        return super()._encode(node, env)

    def visit_Const(self, node: ir.Const, env):
        if isinstance(node.value, float) and math.isinf(node.value):
            return self.infinity(node.value > 0)
        return super().visit_Const(node, env)

    def visit_Param(self, node: ir.Param, env):
        v = self.params[node.name]
        if not isinstance(v, z3.ExprRef) and math.isinf(v):
            return self.infinity(v > 0)
        return super().visit_Param(node, env)

    # A temporal condition (`once[0, 3 [s]](phi)`, `prev(phi)`, ...) reads other states, which this
    # proof does not model: it stands for a fresh Boolean, one per object binding. Sound: the rule is
    # proved >= 0 whatever the condition's value, so also for the value it has. `prev(x)` is the
    # Z3Encoder's term: x at an earlier state whose fields are arbitrary (finite, enums in range; the
    # object present there or not; x_t the first state or not), its hazards those of x there or of the
    # first-state value. The other temporal numbers (max(x over last ...), robustness) stay refused by
    # name (the Z3Encoder's visit_): they may be an infinity or come from states this proof does not see.
    def visit_Temporal(self, node: ir.Temporal, env):
        self._fresh += 1
        return z3.Bool(f"{self.prefix}{node.op}!{self._fresh}")

    def defined_Temporal(self, node: ir.Temporal, env):
        return _T

    def hazard_Temporal(self, node: ir.Temporal, env) -> Hazard:
        return _F, _F, _F

    def hazard_PrevValue(self, node: ir.PrevValue, env) -> Hazard:
        """x's hazards at the earlier state where it exists, else those of the first-state value."""
        exists = self.earlier_exists(node.operand, env)
        p1, n1, h1 = self._ih(node.operand, {**env, AT: level(env) - 1})
        p0, n0, h0 = self._ih(node.operand if node.hold else node.initial, env)
        return z3.If(exists, p1, p0), z3.If(exists, n1, n0), z3.If(exists, h1, h0)

    # the other temporal numbers: refused by name (visit_ is the Z3Encoder's refusal; the hazard pass too)

    def hazard_WindowAggregate(self, node: ir.WindowAggregate, env) -> Hazard:
        raise refusal(node, NAME)

    def hazard_Robustness(self, node: ir.Robustness, env) -> Hazard:
        raise refusal(node, NAME)

    def infinity(self, positive: bool) -> z3.ArithRef:
        v = self.fresh("inf" if positive else "neginf")
        self.side.append(v > 0 if positive else v < 0)
        return v

    def divide(self, a, b):
        self.divisors.append(b)
        return super().divide(a, b)

    def _pow(self, node: ir.Binary, env):
        k = _constant(node.right)
        if k is None or math.isnan(k) or not (k == 0.5 or (k.is_integer() and abs(k) <= MAX_EXPANDED_POWER)):
            self.encode(node.left, env)
            return self.fresh("pow")
        return super()._pow(replace(node, right=ir.Const(node.right.ty, k)), env)

    # ------------------------------------------------------------ where the real model is not IEEE
    def hazard(self, node: ir.Node, env=None) -> z3.BoolRef:
        """The condition under which the real encoding of `node` may differ from its IEEE value in a
        way that "inf is some real beyond every finite value" does not cover: a NaN (inf - inf,
        0 * inf, 0/0, inf/inf, a fractional power of a negative base) or a quotient by an infinity
        (1/inf is 0, no real 1/v is). A rule proved >= 0 in the reals whose hazard is unsatisfiable
        is >= 0 in IEEE arithmetic (up to rounding and overflow, which are not modelled)."""
        return self._ih(node, env or {})[2]

    def _ih(self, node: ir.Node, env) -> tuple[z3.BoolRef, z3.BoolRef, z3.BoolRef]:
        """(may be +inf, may be -inf, hazard) of `node` under `env`, memoized per node and binding."""
        memo = self.__dict__.setdefault("_hazard_memo", {})
        key = (id(node), tuple(sorted(env.items())))
        hit = memo.get(key)
        if hit is not None and hit[0] is node:
            return hit[1]
        self.spend()
        out = self._ih_node(node, env)
        memo[key] = (node, out)
        return out

    def _ih_node(self, node: ir.Node, env) -> Hazard:
        return self.dispatch("hazard", node, env)

    def hazard_Const(self, node: ir.Const, env) -> Hazard:
        return _number_hazard(node.value)

    def hazard_Param(self, node: ir.Param, env) -> Hazard:
        return _number_hazard(self.params[node.name])

    def hazard_EgoField(self, node: ir.EgoField, env) -> Hazard:
        return _F, _F, _F  # world fields are finite numbers

    def hazard_ObjField(self, node: ir.ObjField, env) -> Hazard:
        return _F, _F, _F

    def hazard_DefRef(self, node: ir.DefRef, env) -> Hazard:
        return self._ih(self.program.def_body(node.name), level_env(env))

    def hazard_Unary(self, node: ir.Unary, env) -> Hazard:
        rule = ir.rule_for(UNARY_HAZARD, node.op, NAME, "the hazard of the unary op")
        return rule(*self._ih(node.operand, env))

    def hazard_Binary(self, node: ir.Binary, env) -> Hazard:
        return ir.rule_for(BINARY_HAZARD, node.op, NAME, "the hazard of the binary op")(self, node, env)

    def hazard_Call(self, node: ir.Call, env) -> Hazard:
        rule = ir.rule_for(CALL_HAZARD, node.fn, NAME, "the hazard of the function")
        parts = [self._ih(a, env) for a in node.args]
        pos, neg = rule(parts)
        return pos, neg, z3.Or(_F, *[q[2] for q in parts])

    def hazard_Piecewise(self, node: ir.Piecewise, env) -> Hazard:
        pos, neg, hz = self._ih(node.otherwise, env)
        for cond, value in reversed(node.cases):
            c = self.encode(cond, env)
            hc = self._ih(cond, env)[2]
            vp, vn, vh = self._ih(value, env)
            pos, neg, hz = z3.If(c, vp, pos), z3.If(c, vn, neg), z3.Or(hc, z3.If(c, vh, hz))
        return pos, neg, hz

    def hazard_Aggregate(self, node: ir.Aggregate, env) -> Hazard:
        return self._aggregate_hazard(node, env)

    def _aggregate_hazard(self, node: ir.Aggregate, env) -> Hazard:
        """Over the n concrete objects (the counterexample search)."""
        F = z3.BoolVal(False)
        members, parts, hazards = [], [], []
        for j in range(self.n):
            inner = {**env, node.var: j}
            member = z3.And(self.objects[j]["valid"], *(self.encode(c, inner) for c in node.conds))
            bp, bn, bh = self._ih(node.body, inner)
            hc = z3.Or(F, *[self._ih(c, inner)[2] for c in node.conds])
            hazards.append(z3.And(self.objects[j]["valid"], z3.Or(hc, z3.And(member, bh))))
            members.append(member)
            parts.append((bp, bn))
        hz = z3.Or(F, *hazards)
        rule = ir.rule_for(AGGREGATE_HAZARD, node.op, NAME, "the hazard of the aggregate")
        return (*rule(members, parts), hz)


# ---------------------------------------------------------------- the hazard tables
# A hazard triple (may be +inf, may be -inf, hazard) of a node from its operands' triples, per op.
Hazard = tuple[z3.BoolRef, z3.BoolRef, z3.BoolRef]
NAME = "nonneg proof"
_F = z3.BoolVal(False)
_T = z3.BoolVal(True)


def _number_hazard(v) -> Hazard:
    if not isinstance(v, float):  # a z3 parameter symbol, a bool or an enum code: finite
        return _F, _F, _F
    return z3.BoolVal(v == math.inf), z3.BoolVal(v == -math.inf), z3.BoolVal(math.isnan(v))


UNARY_HAZARD: dict[str, Callable[[z3.BoolRef, z3.BoolRef, z3.BoolRef], Hazard]] = {
    "neg": lambda pos, neg, hz: (neg, pos, hz),
    "not": lambda pos, neg, hz: (_F, _F, hz),
}


def _both(enc: _RealEncoder, node: ir.Binary, env) -> tuple[Hazard, Hazard]:
    return enc._ih(node.left, env), enc._ih(node.right, env)


def _add_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    return z3.Or(pa, pb), z3.Or(na, nb), z3.Or(ha, hb, z3.And(pa, nb), z3.And(na, pb))


def _sub_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    return z3.Or(pa, nb), z3.Or(na, pb), z3.Or(ha, hb, z3.And(pa, pb), z3.And(na, nb))


def _mul_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    """The sign of a product with an infinity: from the other factor."""
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    ia, ib = z3.Or(pa, na), z3.Or(pb, nb)
    a, b = enc.encode(node.left, env), enc.encode(node.right, env)
    fa, fb = z3.Not(ia), z3.Not(ib)
    pos = z3.Or(z3.And(pa, pb), z3.And(na, nb), z3.And(pa, fb, b > 0), z3.And(na, fb, b < 0),
                z3.And(pb, fa, a > 0), z3.And(nb, fa, a < 0))
    neg = z3.Or(z3.And(pa, nb), z3.And(na, pb), z3.And(pa, fb, b < 0), z3.And(na, fb, b > 0),
                z3.And(pb, fa, a < 0), z3.And(nb, fa, a > 0))
    return pos, neg, z3.Or(ha, hb, z3.And(ia, fb, b == 0), z3.And(ib, fa, a == 0))


def _div_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    """x/0 is +-inf (either sign: -0.0), 0/0 NaN, x/inf 0 (not a real quotient)."""
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    ia, ib = z3.Or(pa, na), z3.Or(pb, nb)
    a, b = enc.encode(node.left, env), enc.encode(node.right, env)
    by_zero = z3.And(b == 0, z3.Or(ia, a != 0))
    pos = z3.Or(by_zero, z3.And(pa, b > 0), z3.And(na, b < 0))
    neg = z3.Or(by_zero, z3.And(na, b > 0), z3.And(pa, b < 0))
    return pos, neg, z3.Or(ha, hb, ib, z3.And(z3.Not(ia), a == 0, b == 0))


def _pow_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    pa, na, ha = enc._ih(node.left, env)
    ia = z3.Or(pa, na)
    k = _constant(node.right)
    base = enc.encode(node.left, env)
    if k is None or math.isnan(k) or not k.is_integer():  # NaN for a negative base
        pe, ne, he = enc._ih(node.right, env)
        return _T, _T, z3.Or(ha, he, pe, ne, ia, base < 0)
    if abs(k) > MAX_EXPANDED_POWER:
        return _T, _T, ha
    if k == 0:
        return _F, _F, _F
    if k > 0:
        return ia, ia, ha
    return z3.Or(ia, base == 0), z3.Or(ia, base == 0), z3.Or(ha, ia)  # 1/inf is 0, no real 1/v is


def _logic_hazard(op: str) -> Callable[[_RealEncoder, ir.Binary, Any], Hazard]:
    def hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
        """A wrong operand matters unless the other one decides the result."""
        (_, _, ha), (_, _, hb) = _both(enc, node, env)
        a, b = enc.encode(node.left, env), enc.encode(node.right, env)
        deciding_a, deciding_b = (z3.Not(a), z3.Not(b)) if op == "and" else (a, b)
        return _F, _F, z3.Or(z3.And(ha, z3.Or(hb, z3.Not(deciding_b))), z3.And(hb, z3.Or(ha, z3.Not(deciding_a))))

    return hazard


def _comparison_hazard(enc: _RealEncoder, node: ir.Binary, env) -> Hazard:
    """"inf is beyond every real" decides a comparison as IEEE does: only the operands' hazards."""
    (_, _, ha), (_, _, hb) = _both(enc, node, env)
    return _F, _F, z3.Or(ha, hb)


BINARY_HAZARD: dict[str, Callable[[_RealEncoder, ir.Binary, Any], Hazard]] = {
    "add": _add_hazard, "sub": _sub_hazard, "mul": _mul_hazard, "div": _div_hazard, "pow": _pow_hazard,
    "and": _logic_hazard("and"), "or": _logic_hazard("or"),
    **{op: _comparison_hazard for op in ("lt", "le", "gt", "ge", "eq", "ne")},
}
# function -> the arguments' triples -> (may be +inf, may be -inf); the hazard is any argument's
CALL_HAZARD: dict[str, Callable[[list[Hazard]], tuple[z3.BoolRef, z3.BoolRef]]] = {
    "min": lambda parts: (z3.And(*[q[0] for q in parts]), z3.Or(*[q[1] for q in parts])),
    "max": lambda parts: (z3.Or(*[q[0] for q in parts]), z3.And(*[q[1] for q in parts])),
    # clip(x, lo, hi) = min(max(x, lo), hi)
    "clip": lambda parts: (z3.And(z3.Or(parts[0][0], parts[1][0]), parts[2][0]),
                           z3.Or(z3.And(parts[0][1], parts[1][1]), parts[2][1])),
    "abs": lambda parts: (z3.Or(parts[0][0], parts[0][1]), _F),
    "sqrt": lambda parts: (parts[0][0], _F),  # sqrt of a negative (-inf included) is 0
}
# aggregate over n concrete objects -> (members, the bodies' (pos, neg)) -> (may be +inf, may be -inf)
AGGREGATE_HAZARD: dict[str, Callable[[list, list], tuple[z3.BoolRef, z3.BoolRef]]] = {
    # min is +inf when empty or every member is +inf
    "min": lambda members, parts: (z3.And(*[z3.Implies(m, q[0]) for m, q in zip(members, parts)]),
                                   z3.Or(_F, *[z3.And(m, q[1]) for m, q in zip(members, parts)])),
    "max": lambda members, parts: (z3.Or(_F, *[z3.And(m, q[0]) for m, q in zip(members, parts)]),
                                   z3.And(*[z3.Implies(m, q[1]) for m, q in zip(members, parts)])),
    "sum": lambda members, parts: (z3.Or(_F, *[z3.And(m, q[0]) for m, q in zip(members, parts)]),
                                   z3.Or(_F, *[z3.And(m, q[1]) for m, q in zip(members, parts)])),
    "all": lambda members, parts: (_F, _F),
    "any": lambda members, parts: (_F, _F),
    "count": lambda members, parts: (_F, _F),
}


class _AbstractEncoder(_RealEncoder):
    """Aggregates through one generic witness member each: sound for any number of objects."""

    def __init__(self, program: ir.Program, params, n_objects: int, prefix: str = "",
                 assumptions: tuple = ()):
        super().__init__(program, params, n_objects, prefix)
        self.assumptions = list(assumptions)  # parameter constraints, for the sub-queries
        # per aggregate and binding: (node, its nonempty symbol, its sum proved >= 0, its witness)
        self._agg_info: dict[tuple, tuple[ir.Aggregate, z3.BoolRef, bool, int]] = {}

    def _aggregate(self, node: ir.Aggregate, env):
        """Through a fresh generic witness member j; the op's ABSTRACT_AGGREGATE entry says what the
        value is in terms of it."""
        rule = ir.rule_for(ABSTRACT_AGGREGATE, node.op, NAME, "the aggregate")
        j = self.add_object()
        inner = {**env, node.var: j}
        member = z3.And(self.objects[j]["valid"], *(self.encode(c, inner) for c in node.conds))
        body = self.encode(node.body, inner)
        self._fresh += 1
        nonempty = z3.Bool(f"{self.prefix}nonempty!{self._fresh}")  # a witness exists (see each op)
        key = (node, tuple(sorted(env.items())))
        self._agg_info[key] = (node, nonempty, False, j)
        return rule(self, key, member, body, nonempty)

    def _aggregate_hazard(self, node: ir.Aggregate, env) -> Hazard:
        """Through a fresh generic member k (any object of any world): a hazard at some member is a
        hazard at k for some choice of k's fields. A min is +inf when empty or when its witness is."""
        rule = ir.rule_for(ABSTRACT_AGGREGATE_HAZARD, node.op, NAME, "the hazard of the aggregate")
        self.encode(node, env)
        _, nonempty, sum_proved, j = self._agg_info[(node, tuple(sorted(env.items())))]
        k = self.add_object()
        inner = {**env, node.var: k}
        member = z3.And(self.objects[k]["valid"], *(self.encode(c, inner) for c in node.conds))
        bp, bn, bh = self._ih(node.body, inner)
        hc = z3.Or(_F, *[self._ih(c, inner)[2] for c in node.conds])
        hazard = z3.And(self.objects[k]["valid"], z3.Or(hc, z3.And(member, bh)))
        some_pos, some_neg = z3.And(member, bp), z3.And(member, bn)
        wp, wn, _ = self._ih(node.body, {**env, node.var: j})
        return rule(some_pos, some_neg, z3.Not(nonempty), wp, wn, hazard, sum_proved)


# ---------------------------------------------------------------- the generic-member tables
# aggregate -> (encoder, its key, the witness's membership, its body, "a witness exists") -> the value


def _abstract_any(enc: _AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    b = z3.Bool(f"{enc.prefix}any!{enc._fresh}")
    enc.side.append(z3.Implies(b, z3.And(member, body)))  # true: some member satisfies the body
    return b


def _abstract_all(enc: _AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    b = z3.Bool(f"{enc.prefix}all!{enc._fresh}")
    enc.side.append(z3.Implies(z3.Not(b), z3.And(member, z3.Not(body))))  # false: some member violates it
    return b


def _abstract_count(enc: _AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    v = z3.ToReal(z3.Int(f"{enc.prefix}count!{enc._fresh}"))
    enc.side.extend([v >= 0, z3.Implies(v >= 1, z3.And(member, body))])  # a natural number
    return v


def _abstract_extreme(op: str):
    def extreme(enc: _AbstractEncoder, key: tuple, member, body, nonempty):
        v = enc.fresh(op)
        enc.side.append(z3.Implies(nonempty, z3.And(member, v == body)))
        enc.side.append(z3.Implies(z3.Not(nonempty), v > 0 if op == "min" else v < 0))  # +-inf
        return v

    return extreme


def _abstract_sum(enc: _AbstractEncoder, key: tuple, member, body, nonempty):
    """>= 0 when every member's term is (a sub-query); 0 when the set is empty."""
    v = enc.fresh("sum")
    enc.side.append(z3.Implies(z3.Not(nonempty), v == 0))
    enc.spend(SUB_QUERY_WORK)
    verdict, _ = _check([*enc.assumptions, *enc.side, *enc.world_constraints(), member], body < 0,
                        SUB_TIMEOUT_MS)
    if verdict == "unsat":
        enc.side.append(v >= 0)
        node, _, _, j = enc._agg_info[key]
        enc._agg_info[key] = (node, nonempty, True, j)
    return v


ABSTRACT_AGGREGATE: dict[str, Callable[..., Any]] = {
    "any": _abstract_any, "all": _abstract_all, "count": _abstract_count,
    "min": _abstract_extreme("min"), "max": _abstract_extreme("max"), "sum": _abstract_sum,
}
# aggregate -> (some member may be +inf, some may be -inf, empty, the witness may be +inf, -inf, the
# members' hazard, its sum proved >= 0) -> the hazard triple
ABSTRACT_AGGREGATE_HAZARD: dict[str, Callable[..., Hazard]] = {
    "min": lambda some_pos, some_neg, empty, wp, wn, hz, sum_proved: (z3.Or(empty, wp), some_neg, hz),
    "max": lambda some_pos, some_neg, empty, wp, wn, hz, sum_proved: (some_pos, z3.Or(empty, wn), hz),
    # +inf + -inf is NaN: not when every term is >= 0
    "sum": lambda some_pos, some_neg, empty, wp, wn, hz, sum_proved: (
        some_pos, some_neg, hz if sum_proved else z3.Or(hz, some_pos, some_neg)),
    **{op: (lambda some_pos, some_neg, empty, wp, wn, hz, sum_proved: (_F, _F, hz)) for op in ("all", "any", "count")},
}


def _param_symbols(program: ir.Program, enc_cls=_RealEncoder) -> tuple[dict, list]:
    symbols = {p.name: z3.Real(f"param.{p.name}") for p in program.params}
    enc = enc_cls(program, symbols, 0)
    constraints = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    return symbols, constraints + enc.side


def _check(solver_facts: list, goal_negated, timeout_ms: int = TIMEOUT_MS) -> tuple[str, z3.ModelRef | None]:
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    s.add(*solver_facts)
    s.add(goal_negated)
    r = s.check()
    if r == z3.unsat:
        return "unsat", None
    if r == z3.sat:
        return "sat", s.model()
    return "unknown", None


def _prove_any_objects(program: ir.Program, rule: ir.RuleIR) -> str:
    """"unsat" (proved for every world), "sat" (not proved) or "unknown" (z3 gave up)."""
    symbols, facts = _param_symbols(program)
    enc = _AbstractEncoder(program, symbols, 0, assumptions=tuple(facts))
    value = enc.encode(rule.body)
    hazard = enc.hazard(rule.body)
    return _check([*facts, *enc.side, *enc.world_constraints()], z3.Or(value < 0, hazard))[0]


def _search(program: ir.Program, rule: ir.RuleIR) -> tuple[str, dict | None, float]:
    """A replayed counterexample over 0..SEARCH_MAX_OBJECTS objects: ("sat", world, score), or the
    last verdict ("unsat" / "unknown" / "spurious") with None."""
    last = "unsat"
    for n in range(SEARCH_MAX_OBJECTS + 1):
        symbols, facts = _param_symbols(program)
        enc = _RealEncoder(program, symbols, n)
        value = enc.encode(rule.body)
        hazard = enc.hazard(rule.body)  # a NaN or 1/inf the reals do not see: replayed like the rest
        base = [*facts, *enc.side, *enc.world_constraints()]
        # exact models first (no quotient by zero), then models that divide by zero
        for extra in ([b != 0 for b in enc.divisors], []) if enc.divisors else ([],):
            verdict, model = _check([*base, *extra], z3.Or(value < 0, hazard), SEARCH_TIMEOUT_MS)
            if verdict == "unknown":
                last = "unknown"
            if verdict != "sat":
                continue
            cex = {"params": {name: float(value_of(model, s)) for name, s in symbols.items()},
                   "ego": {f.name: value_of(model, enc.ego[f.name]) for f in program.ego},
                   "objects": [{k: value_of(model, v) for k, v in obj.items()} for obj in enc.objects]}
            score = _replay(program, rule, cex)
            if score < 0 or math.isnan(score):
                return "sat", cex, score
            if last != "unknown":
                last = "spurious"
    return last, None, 0.0


def _replay(program: ir.Program, rule: ir.RuleIR, cex: dict) -> float:
    interp = Interpreter(program, cex["params"])
    return float(interp.eval(rule.body, State(cex["ego"], cex["objects"])))


def _describe(cex: dict, score: float) -> str:
    parts = [f"{k} = {v:.6g}" for k, v in cex["params"].items()]
    parts += [f"ego.{k} = {v:.6g}" if isinstance(v, float) else f"ego.{k} = {v}" for k, v in cex["ego"].items()]
    members = [obj for obj in cex["objects"] if obj.get("valid")]
    for j, obj in enumerate(members):
        parts += [f"obj[{j}].{k} = {v:.6g}" if isinstance(v, float) else f"obj[{j}].{k} = {v}"
                  for k, v in obj.items() if k != "valid"]
    world = f"{len(members)} object{'s' if len(members) != 1 else ''}"
    shown = "score NaN (not >= 0: a 0/0 or inf - inf)" if math.isnan(score) else f"score {score:.6g} < 0"
    return f"{shown} with {world} at " + ", ".join(parts) if parts else f"{shown} with {world}"


PROBE_STATES = 32  # per object count, 0..SEARCH_MAX_OBJECTS
_PALETTE = (0.0, 1.0, -1.0, 2.5, -0.5, 10.0)


def _probe(program: ir.Program, rule: ir.RuleIR) -> tuple[dict, float] | None:
    """A world, from a fixed seeded grid of small ones, where the rule scores < 0 or NaN.

    Real arithmetic cannot see IEEE's NaN (`inf - inf`, `0 * inf`, an empty `min` minus itself): a
    rule proved over the reals can still be NaN somewhere, and these few worlds find the usual cases.
    Evaluated by the numpy backend (linear in a program's shared subtrees; the reference interpreter
    re-evaluates an inlined function at every call); only a refutation comes from here, never a proof."""
    import numpy as np

    from rulebook.backends import numpy_backend

    rng = np.random.default_rng(0)
    params = {p.name: p.default for p in program.params}
    ev = numpy_backend.compile_program(program, params)
    root = ev.rules[[r.name for r in program.rules].index(rule.name)]

    def column(ty, shape):
        if isinstance(ty, ir.BoolT):
            return rng.integers(2, size=shape).astype(bool)
        if isinstance(ty, ir.EnumT):
            return rng.integers(len(ty.members), size=shape)
        return np.asarray(_PALETTE)[rng.integers(len(_PALETTE), size=shape)]

    for n in range(SEARCH_MAX_OBJECTS + 1):
        world = {f"ego.{f.name}": column(f.ty, (PROBE_STATES,)) for f in program.ego}
        world.update({f"obj.{f.name}": column(f.ty, (PROBE_STATES, n)) for f in program.objects})
        world["obj.valid"] = np.ones((PROBE_STATES, n), dtype=bool)
        if ev.temporal:  # one realization sampled every 0.1 s, each slot one object throughout
            world["time.t"] = np.arange(PROBE_STATES) * 0.1
            world["obj.id"] = np.broadcast_to(np.arange(n), (PROBE_STATES, n))
        try:
            scores = numpy_backend.evaluate(ev, [root], world)[:, 0]
        except WorldError:  # a window this probe's step cannot sample: no refutation from here
            return None
        bad = np.flatnonzero(~(scores >= 0))
        if len(bad):
            i = int(bad[0])
            ego = {f.name: world[f"ego.{f.name}"][i].item() for f in program.ego}
            objects = [{**{f.name: world[f"obj.{f.name}"][i, j].item() for f in program.objects}, "valid": True}
                       for j in range(n)]
            return {"params": params, "ego": ego, "objects": objects}, float(scores[i])
    return None


def prove_rule(program: ir.Program, rule: ir.RuleIR) -> NonnegResult:
    probed = _probe(program, rule)
    if probed is not None:
        return NonnegResult(rule.name, "counterexample", _describe(*probed))
    try:
        verdict = _prove_any_objects(program, rule)
        if verdict == "unsat":
            return NonnegResult(rule.name, "proved")
        found, cex, score = _search(program, rule)
    except BackendError as e:  # an encoding this proof cannot make: not proved, said by name
        return NonnegResult(rule.name, "unknown", f"the z3 encoding failed: {e.message}")
    except _OverBudget:
        return NonnegResult(rule.name, "unknown", f"not proved within the budget of {MAX_PROOF_WORK} encoded "
                            "nodes (nested aggregates over per-object defs grow at each level)")
    if found == "sat":
        assert cex is not None  # _search pairs "sat" with the replayed world
        return NonnegResult(rule.name, "counterexample", _describe(cex, score))
    why = "z3 gave up" if "unknown" in (verdict, found) else "no proof"
    return NonnegResult(rule.name, "unknown",
                        f"{why} for every number of objects, and no counterexample with up to "
                        f"{SEARCH_MAX_OBJECTS} objects")


@functools.lru_cache(maxsize=64)
def _prove_cached(key: tuple, program_ref: tuple) -> tuple[NonnegResult, ...]:
    program = program_ref[0]
    return tuple(prove_rule(program, rule) for rule in program.rules)


class _Ref(tuple):
    """Carries the program through lru_cache without making it part of the key."""

    def __hash__(self):
        return 0

    def __eq__(self, other):
        return True


def prove_nonnegative(program: ir.Program) -> tuple[NonnegResult, ...]:
    """One result per rule; cached per program content."""
    key = (program.rules, program.defs, program.params, program.ego, program.objects)
    return _prove_cached(key, _Ref((program,)))


def require_nonnegative(program: ir.Program) -> tuple[NonnegResult, ...]:
    """Raise NonNegativityError at the first rule that is refuted, or unknown and not declared
    `unproved`. Returns every result (an accepted unknown stays "unknown")."""
    results = prove_nonnegative(program)
    for res in results:
        rule = next(r for r in program.rules if r.name == res.rule)
        if res.status == "counterexample":
            raise NonNegativityError(f"rule `{res.rule}` can be negative: {res.detail}", rule.span)
        if res.status == "unknown" and not rule.unproved:
            raise NonNegativityError(
                f"rule `{res.rule}` is not proved >= 0 ({res.detail}); declare `rule {res.rule} unproved = ...` "
                "to accept it without a proof (the scorers still check every state)", rule.span)
    return results
