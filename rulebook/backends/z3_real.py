"""The z3 encoding the proofs share: real arithmetic made total, and aggregates for any number of objects.

A layer over backends/z3_backend.py's `Z3Encoder` (IR -> real terms), read by the two provers:
nonneg.py (lint / load: every rule >= 0) and check/engine.py (a lemma's `sum` whose terms are >= 0).

- `RealEncoder`: the language's infinities and powers made total. `inf` is a fresh positive real,
  `-inf` a fresh negative one; a power other than an integer or 1/2 an unconstrained value. Its third
  semantics, `hazard_<Node>` (`RealEncoder.hazard`), is the condition under which the real term may
  differ from the IEEE value in a way "inf is some real beyond every finite value" does not cover (a
  NaN from inf - inf, 0 * inf, 0/0, a fractional power of a negative; a quotient by an infinity).
  Divisors are recorded (`divisors`) for a counterexample search; `work` counts encoded nodes against
  MAX_PROOF_WORK (`OverBudget`).
- `AbstractEncoder`: each aggregate through one generic *witness* member (a fresh symbolic object), so
  that what holds for every value of these symbols holds in every world, whatever its number of
  objects: `min`/`max` equal their witness's body when the set is not empty; `sum` is >= 0 when its
  body is proved >= 0 for a generic member (a sub-query); `count` is a natural number, >= 1 exactly
  when a witness satisfies it; `all` false / `any` true have a witness.
- `param_symbols`: every parameter as a z3 real `param.NAME` with the facts its `where` constraint
  states; `solve`: one solver call with a timeout -> "unsat" (the goal is proved) / "sat" + model /
  "unknown".

The tables below (`UNARY_HAZARD` ... `ABSTRACT_AGGREGATE_HAZARD`) are this encoding's dispatch; the
registry lists them (backends/registry.py, the `nonneg` proof backend) for the cover test.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import z3

from rulebook import ir
from rulebook.backends.reference import BINARY as REF_BINARY
from rulebook.backends.z3_backend import AT, Z3Encoder, level, level_env, refusal

TIMEOUT_MS = 5000  # a proof for any number of objects (solve's default)
SUB_TIMEOUT_MS = 2000  # a `sum`'s "body >= 0" sub-query
MAX_EXPANDED_POWER = 64  # x^k with a larger constant |k| is not expanded into k products
# The work one encoder may do (encoded nodes; a `sum` sub-query counts SUB_QUERY_WORK): nested aggregates
# over per-object defs multiply the encoding at each level (h/nested_objdefs.rb of docs/audit/2026-12-15).
MAX_PROOF_WORK = 200_000
SUB_QUERY_WORK = 2_000


class OverBudget(Exception):
    """The encoding of one goal needs more than MAX_PROOF_WORK: not proved, said so."""


def constant_value(node: ir.Node) -> float | None:
    """The value of a subtree made of numbers and arithmetic only (`3 ^ 2` in `2 ^ 3 ^ 2`), else None."""
    if isinstance(node, ir.Const) and isinstance(node.value, float | int) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ir.Unary) and node.op == "neg":
        v = constant_value(node.operand)
        return None if v is None else -v
    if isinstance(node, ir.Binary) and node.op in ("add", "sub", "mul", "div", "pow"):
        a, b = constant_value(node.left), constant_value(node.right)
        return None if a is None or b is None else float(REF_BINARY[node.op](a, b))
    return None


class RealEncoder(Z3Encoder):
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
        # (id(node), binding) -> (node, its hazard triple): the node is kept, so its id stays its own
        self._hazard_memo: dict[tuple, tuple[ir.Node, Hazard]] = {}
        super().__init__(program, params, n_objects, prefix)

    def spend(self, amount: int = 1) -> None:
        self.work += amount
        if self.work > MAX_PROOF_WORK:
            raise OverBudget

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
        k = constant_value(node.right)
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
        key = (id(node), tuple(sorted(env.items())))
        hit = self._hazard_memo.get(key)
        if hit is not None and hit[0] is node:
            return hit[1]
        self.spend()
        out = self._ih_node(node, env)
        self._hazard_memo[key] = (node, out)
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
            member = z3.And(self.present(j, env), *(self.encode(c, inner) for c in node.conds))
            bp, bn, bh = self._ih(node.body, inner)
            hc = z3.Or(F, *[self._ih(c, inner)[2] for c in node.conds])
            hazards.append(z3.And(self.present(j, env), z3.Or(hc, z3.And(member, bh))))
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


def _both(enc: RealEncoder, node: ir.Binary, env) -> tuple[Hazard, Hazard]:
    return enc._ih(node.left, env), enc._ih(node.right, env)


def _add_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    return z3.Or(pa, pb), z3.Or(na, nb), z3.Or(ha, hb, z3.And(pa, nb), z3.And(na, pb))


def _sub_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    return z3.Or(pa, nb), z3.Or(na, pb), z3.Or(ha, hb, z3.And(pa, pb), z3.And(na, nb))


def _mul_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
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


def _div_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
    """x/0 is +-inf (either sign: -0.0), 0/0 NaN, x/inf 0 (not a real quotient)."""
    (pa, na, ha), (pb, nb, hb) = _both(enc, node, env)
    ia, ib = z3.Or(pa, na), z3.Or(pb, nb)
    a, b = enc.encode(node.left, env), enc.encode(node.right, env)
    by_zero = z3.And(b == 0, z3.Or(ia, a != 0))
    pos = z3.Or(by_zero, z3.And(pa, b > 0), z3.And(na, b < 0))
    neg = z3.Or(by_zero, z3.And(na, b > 0), z3.And(pa, b < 0))
    return pos, neg, z3.Or(ha, hb, ib, z3.And(z3.Not(ia), a == 0, b == 0))


def _pow_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
    pa, na, ha = enc._ih(node.left, env)
    ia = z3.Or(pa, na)
    k = constant_value(node.right)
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


def _logic_hazard(op: str) -> Callable[[RealEncoder, ir.Binary, Any], Hazard]:
    def hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
        """A wrong operand matters unless the other one decides the result."""
        (_, _, ha), (_, _, hb) = _both(enc, node, env)
        a, b = enc.encode(node.left, env), enc.encode(node.right, env)
        deciding_a, deciding_b = (z3.Not(a), z3.Not(b)) if op == "and" else (a, b)
        return _F, _F, z3.Or(z3.And(ha, z3.Or(hb, z3.Not(deciding_b))), z3.And(hb, z3.Or(ha, z3.Not(deciding_a))))

    return hazard


def _comparison_hazard(enc: RealEncoder, node: ir.Binary, env) -> Hazard:
    """"inf is beyond every real" decides a comparison as IEEE does: only the operands' hazards."""
    (_, _, ha), (_, _, hb) = _both(enc, node, env)
    return _F, _F, z3.Or(ha, hb)


BINARY_HAZARD: dict[str, Callable[[RealEncoder, ir.Binary, Any], Hazard]] = {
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


class AbstractEncoder(RealEncoder):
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
        member = z3.And(self.present(j, env), *(self.encode(c, inner) for c in node.conds))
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
        member = z3.And(self.present(k, env), *(self.encode(c, inner) for c in node.conds))
        bp, bn, bh = self._ih(node.body, inner)
        hc = z3.Or(_F, *[self._ih(c, inner)[2] for c in node.conds])
        hazard = z3.And(self.present(k, env), z3.Or(hc, z3.And(member, bh)))
        some_pos, some_neg = z3.And(member, bp), z3.And(member, bn)
        wp, wn, _ = self._ih(node.body, {**env, node.var: j})
        return rule(some_pos, some_neg, z3.Not(nonempty), wp, wn, hazard, sum_proved)


# ---------------------------------------------------------------- the generic-member tables
# aggregate -> (encoder, its key, the witness's membership, its body, "a witness exists") -> the value


def _abstract_any(enc: AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    b = z3.Bool(f"{enc.prefix}any!{enc._fresh}")
    enc.side.append(z3.Implies(b, z3.And(member, body)))  # true: some member satisfies the body
    return b


def _abstract_all(enc: AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    b = z3.Bool(f"{enc.prefix}all!{enc._fresh}")
    enc.side.append(z3.Implies(z3.Not(b), z3.And(member, z3.Not(body))))  # false: some member violates it
    return b


def _abstract_count(enc: AbstractEncoder, key: tuple, member, body, nonempty):
    enc._fresh += 1
    v = z3.ToReal(z3.Int(f"{enc.prefix}count!{enc._fresh}"))
    enc.side.extend([v >= 0, z3.Implies(v >= 1, z3.And(member, body))])  # a natural number
    return v


def _abstract_extreme(op: str):
    def extreme(enc: AbstractEncoder, key: tuple, member, body, nonempty):
        v = enc.fresh(op)
        enc.side.append(z3.Implies(nonempty, z3.And(member, v == body)))
        enc.side.append(z3.Implies(z3.Not(nonempty), v > 0 if op == "min" else v < 0))  # +-inf
        return v

    return extreme


def _abstract_sum(enc: AbstractEncoder, key: tuple, member, body, nonempty):
    """>= 0 when every member's term is (a sub-query); 0 when the set is empty."""
    v = enc.fresh("sum")
    enc.side.append(z3.Implies(z3.Not(nonempty), v == 0))
    enc.spend(SUB_QUERY_WORK)
    verdict, _ = solve([*enc.assumptions, *enc.side, *enc.world_constraints(), member], body < 0,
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


def param_symbols(program: ir.Program, enc_cls: type[RealEncoder] = RealEncoder) -> tuple[dict[str, z3.ArithRef], list]:
    """Every parameter as the z3 real `param.NAME`, and the facts its `where` constraint states (with the
    side conditions of their encoding): what a proof for every allowed parameter valuation assumes."""
    symbols = {p.name: z3.Real(f"param.{p.name}") for p in program.params}
    enc = enc_cls(program, symbols, 0)
    constraints = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    return symbols, constraints + enc.side


def solve(solver_facts: list, goal_negated: z3.BoolRef, timeout_ms: int = TIMEOUT_MS) -> tuple[str, z3.ModelRef | None]:
    """One z3 query in this process: "unsat" (the facts refute `goal_negated`: the goal is proved), "sat" with
    the model, or "unknown" (z3 gave up or ran past `timeout_ms`), never counted as proved."""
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
