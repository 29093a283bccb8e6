"""z3 backend: IR -> real-arithmetic terms over a bounded number of symbolic objects.

Encoding (what worked on this problem, see docs/language.md): `sqrt(e)` is a fresh y with
y >= 0, e >= 0 -> y^2 = e, e < 0 -> y = 0 (our sqrt of a negative is 0); `min/max` are `If`;
a division is a fresh q with b != 0 -> q*b = a (guarded: where b = 0 the quotient is unconstrained);
an empty `min`/`max` aggregate is a fresh symbol standing for +-inf, constrained by nothing, so a
proof cannot depend on its value. The side constraints accumulate in `Z3Encoder.side`.
Integer powers expand to products; other powers are refused by name.

IEEE values (x/0 = +-inf or nan, an empty min = +inf, the literal `inf`) have no real number: where
they can arise, the encoded real is meaningless. `Z3Encoder.defined(node)` is the z3 condition under
which a node's IEEE value is finite (for a bool: computed from finite numbers only), so that its
encoding is its value. A proof adds `defined(goal)` to its goal: a state where the statement is not
defined is a counterexample (`undefined: ...`), never an arbitrary real. `hazards` lists each place
that can leave the reals, with the condition under which it does (for a report).

Earlier states (`prev`): a node is encoded at a *level* of the realization, `env[AT]` (0 = x_t, absent
from env; -k = k states earlier). `prev(x)` at level L is `If(E, x at L-1, x at L)` (hold) or
`If(E, x at L-1, initial)`, `prev(c)` is `Or(Not(E), c at L-1)`, where E says the earlier state exists:
`time.pos >= 1 - L` (`time.pos`, an Int >= 0, is x_t's index in its realization: docs/language.md's
first-state value at pos = 0), and, for an operand that reads a bound object, that the object is
present there (`obj.prevK:valid[j]`). The fields of level -k are fresh constants `ego.prevK:f` and
`obj.prevK:f[j]`, created when first read, constrained by nothing here but the enums' ranges: an
earlier state is any state of the world's shape. `rulebook check` (check/engine.py) connects them by
its one-step model; the non-negativity proof keeps them arbitrary. Windows, bounded-future operators
and robustness are refused by name (`refusal`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from fractions import Fraction
from typing import Any

import z3

from rulebook import ir
from rulebook.errors import BackendError

NAME = "z3 backend"
Env = Mapping[str, int]
AT = "@at"  # env key: the level a node is evaluated at (0, x_t, when absent; -k: k states earlier)
EARLIER = "prev"  # prefix of an earlier state's field: `ego.prev1:v` is ego.v one state before x_t


def level(env: Mapping[str, int]) -> int:
    """The state `env` evaluates at: 0 is x_t, -k the state k steps earlier."""
    return env.get(AT, 0)


def level_env(env: Mapping[str, int]) -> dict[str, int]:
    """`env` without its object bindings (a definition's body is closed) but at the same level."""
    at = level(env)
    return {AT: at} if at else {}


WINDOW_WITHOUT_STEP = ("it reads a window of earlier states, window/dt of them, and this encoding has no step: "
                       "`rulebook check` unrolls one with dt and the bounds fixed (--param dt=...); `prev` needs none")
PAST_WINDOWS = ("once", "historically", "since")


def refusal(node: ir.Node, backend: str = NAME) -> BackendError:
    """Why a temporal node has no z3 term: a proof over x_t, its earlier states and one step cannot
    decide what reads the future (or a window's states not yet encoded)."""
    if isinstance(node, ir.Temporal):
        if node.op in ("next", "eventually", "always", "until"):
            why = ("it reads states after x_t: a bounded-future operator is decided by states a proof over "
                   "one step does not have")
        else:
            why = WINDOW_WITHOUT_STEP
        return ir.unsupported(backend, f"the temporal op `{node.op}` ({why})")
    if isinstance(node, ir.WindowAggregate):
        future = "it reads states after x_t: a proof over one step cannot decide it"
        why = future if node.future else WINDOW_WITHOUT_STEP
        return ir.unsupported(backend, f"node kind `WindowAggregate` ({why})")
    if isinstance(node, ir.Robustness):
        return ir.unsupported(backend, "node kind `Robustness` (a signed distance over the realization, +-inf at "
                              "its ends: a proof over one step cannot decide it)")
    return ir.unsupported(backend, type(node))


class Z3Encoder(ir.Visitor[z3.ExprRef]):
    """Encodes IR nodes of `program` for `n_objects` symbolic objects.

    `params` maps a parameter to a number or a z3 term (symbolic parameters for proofs). World fields
    become z3 constants named like the world dict keys: `ego.v`, `obj.d[0]`, `obj.valid[0]`.
    Two semantics, one method per node kind each: `visit_<Node>` (the term) and `defined_<Node>` (the
    condition under which the term is the node's IEEE value); the op tables follow the class.
    Subclasses (z3_real.py, check/engine.py) override `_encode` (every node), `_aggregate` and
    `_defined_aggregate` (the aggregates), `divide` and `sqrt`.
    """

    backend = NAME
    semantics: tuple[str, ...] = ("visit", "defined")

    def __init__(self, program: ir.Program, params: Mapping[str, float | z3.ExprRef], n_objects: int,
                 prefix: str = ""):
        self.program = program
        self.params = dict(params)
        self.n = n_objects
        self.prefix = prefix
        self.side: list[z3.BoolRef] = []
        # fresh symbols that stand for +-inf, each with "the aggregate had a member"
        self.infinities: list[tuple[z3.ArithRef, z3.BoolRef]] = []
        self._fresh = 0
        self._defs: dict[str, z3.ExprRef] = {}
        self.hazards: list[tuple[z3.BoolRef, str]] = []  # (a place leaves the reals here, what it is)
        self._defined_memo: dict[tuple, tuple[ir.Node, z3.BoolRef]] = {}
        # encode's memos: (id(node), binding) -> (node, term), the node kept so that its id stays its own
        # (the fast path: the same node objects are encoded again and again), and (node, binding) -> term,
        # by structure (equal subtrees share terms); `_may_be_undefined`'s static test, by node id likewise
        self._memo_by_id: dict[tuple, tuple[ir.Node, z3.ExprRef]] = {}
        self._memo: dict[tuple, z3.ExprRef] = {}
        self._leaves_reals: dict[int, tuple[ir.Node, bool]] = {}
        self.ego = {f.name: self._const(f"ego.{f.name}", f.ty) for f in program.ego}
        # earlier states: (level, "ego" | object index) -> field -> constant (`earlier`), and x_t's index
        self.earlier_fields: dict[tuple[int, str | int], dict[str, z3.ExprRef]] = {}
        self.pos: z3.ArithRef | None = None
        self.objects: list[dict[str, z3.ExprRef]] = []
        for _ in range(n_objects):
            self.add_object()

    def add_object(self) -> int:
        """A new symbolic object (fields named obj.FIELD[j]); returns its index j."""
        j = len(self.objects)
        self.objects.append({**{f.name: self._const(f"obj.{f.name}[{j}]", f.ty) for f in self.program.objects},
                             "valid": z3.Bool(f"{self.prefix}obj.valid[{j}]")})
        return j

    def _const(self, name: str, ty: ir.Type) -> z3.ExprRef:
        name = self.prefix + name
        if isinstance(ty, ir.BoolT):
            return z3.Bool(name)
        if isinstance(ty, ir.EnumT):
            return z3.Int(name)
        return z3.Real(name)

    def fresh(self, stem: str) -> z3.ArithRef:
        self._fresh += 1
        return z3.Real(f"{self.prefix}{stem}!{self._fresh}")

    def world_constraints(self) -> list[z3.BoolRef]:
        """Enum codes within range (the only constraint every world satisfies), at x_t and at every
        earlier state read; x_t's index in its realization is >= 0."""
        out = []
        for f in self.program.ego:
            if isinstance(f.ty, ir.EnumT):
                out.append(z3.And(self.ego[f.name] >= 0, self.ego[f.name] < len(f.ty.members)))
        for obj in self.objects:
            for f in self.program.objects:
                if isinstance(f.ty, ir.EnumT):
                    out.append(z3.And(obj[f.name] >= 0, obj[f.name] < len(f.ty.members)))
        fields = {"ego": {f.name: f.ty for f in self.program.ego}, "obj": {f.name: f.ty for f in self.program.objects}}
        for (_, who), values in self.earlier_fields.items():
            for name, term in values.items():
                ty = fields["ego" if who == "ego" else "obj"].get(name)
                if isinstance(ty, ir.EnumT) and not z3.is_int_value(term):
                    out.append(z3.And(term >= 0, term < len(ty.members)))
        if self.pos is not None:
            out.append(self.pos >= 0)
        return out

    # ------------------------------------------------------------ earlier states (prev)
    def position(self) -> z3.ArithRef:
        """x_t's index in its realization (`time.pos`, an Int >= 0: 0 is the first state)."""
        if self.pos is None:
            self.pos = z3.Int(f"{self.prefix}time.pos")
        return self.pos

    def earlier(self, at: int, who: str | int, name: str) -> z3.ExprRef:
        """Field `name` of the ego (`who` = "ego") or of object `who` at level `at` < 0 (created when first
        read; `at` = 0 is x_t's own symbol)."""
        if at == 0:
            return self.ego[name] if who == "ego" else self.objects[int(who)][name]
        if name.startswith(ir.NEXT):  # prev(next(x)) is refused by the typechecker; never reached from a lemma
            raise ir.unsupported(self.backend, f"the field `{name}` at an earlier state (next(...) inside prev(...))")
        values = self.earlier_fields.setdefault((at, who), {})
        if name not in values:
            values[name] = self._earlier_const(at, who, name)
        return values[name]

    def _earlier_const(self, at: int, who: str | int, name: str) -> z3.ExprRef:
        """A fresh constant for an earlier state's field (subclasses identify fields a model carries)."""
        if name == "valid":
            return z3.Bool(f"{self.prefix}obj.{EARLIER}{-at}:valid[{who}]")
        fields = self.program.ego if who == "ego" else self.program.objects
        ty = next((f.ty for f in fields if f.name == name), None)
        if ty is None:
            raise ir.unsupported(self.backend, f"the field `{name}` at an earlier state")
        return self._const(f"ego.{EARLIER}{-at}:{name}" if who == "ego" else f"obj.{EARLIER}{-at}:{name}[{who}]", ty)

    def present(self, j: int, env: Env) -> z3.BoolRef:
        """Object j's presence (`valid`) at the state `env` is at: x_t's own symbol, or the earlier state's
        (an aggregate inside `prev` ranges over the objects present then, not now)."""
        return self.earlier(level(env), j, "valid")

    def earlier_exists(self, operand: ir.Node, env: Env) -> z3.BoolRef:
        """The state before the one `env` is at exists (and an operand's bound object was present there)."""
        at = level(env)
        conds = [self.position() >= 1 - at]
        free = ir.free_object_vars(operand)
        if len(free) > 1:
            raise ir.unsupported(self.backend, f"a temporal operator over two objects ({', '.join(sorted(free))})")
        if free:
            conds.append(self.earlier(at - 1, env[next(iter(free))], "valid"))
        return z3.And(*conds)

    # ------------------------------------------------------------ the op tables
    def encode(self, node: ir.Node, env: Mapping[str, int] | None = None) -> z3.ExprRef:
        """The term of `node` with bound variables mapped to object indices; equal subtrees share terms
        (and their fresh sqrt / quotient symbols).

        Looked up by the node's identity first: the structural key hashes a whole IR tree, and the same
        node objects are encoded again and again (every rule, definition and lemma reuses them)."""
        env = env or {}
        bound = tuple(sorted(env.items()))
        by_id = self._memo_by_id
        hit = by_id.get((id(node), bound))
        if hit is not None and hit[0] is node:
            return hit[1]
        cache = self._memo
        key = (node, bound)
        if key not in cache:
            cache[key] = self._encode(node, env)
        by_id[(id(node), bound)] = (node, cache[key])  # the node is kept, so its id stays its own
        return cache[key]

    def _encode(self, node: ir.Node, env: Env) -> z3.ExprRef:
        return self.visit(node, env)

    def visit_Const(self, node: ir.Const, env: Env) -> z3.ExprRef:
        if isinstance(node.value, bool):
            return z3.BoolVal(node.value)
        if isinstance(node.ty, ir.EnumT):
            return z3.IntVal(node.value)
        if node.value in (float("inf"), float("-inf")) or node.value != node.value:
            return self.fresh("inf")  # meaningless: `defined` is false here
        return z3.RealVal(Fraction(node.value))

    def visit_Param(self, node: ir.Param, env: Env) -> z3.ExprRef:
        v = self.params[node.name]
        if isinstance(v, z3.ExprRef):
            return v
        if not math.isfinite(v):
            return self.fresh("inf")
        return z3.RealVal(Fraction(v))

    def visit_EgoField(self, node: ir.EgoField, env: Env) -> z3.ExprRef:
        return self.earlier(level(env), "ego", node.name) if AT in env else self.ego[node.name]

    def visit_ObjField(self, node: ir.ObjField, env: Env) -> z3.ExprRef:
        if AT in env:
            return self.earlier(level(env), env[node.var], node.name)
        return self.objects[env[node.var]][node.name]

    def visit_DefRef(self, node: ir.DefRef, env: Env) -> z3.ExprRef:
        key = node.name if AT not in env else f"{node.name}@{level(env)}"
        if key not in self._defs:
            self._defs[key] = self.encode(self.program.def_body(node.name), level_env(env))
        return self._defs[key]

    def visit_Unary(self, node: ir.Unary, env: Env) -> z3.ExprRef:
        return ir.rule_for(UNARY, node.op, self.backend, "the unary op")(self.encode(node.operand, env))

    def visit_Binary(self, node: ir.Binary, env: Env) -> z3.ExprRef:
        return ir.rule_for(BINARY, node.op, self.backend, "the binary op")(self, node, env)

    def visit_Call(self, node: ir.Call, env: Env) -> z3.ExprRef:
        fn = ir.rule_for(CALLS, node.fn, self.backend, "the function")
        return fn(self, *[self.encode(a, env) for a in node.args])

    def visit_Piecewise(self, node: ir.Piecewise, env: Env) -> z3.ExprRef:
        result = self.encode(node.otherwise, env)
        for cond, value in reversed(node.cases):
            result = z3.If(self.encode(cond, env), self.encode(value, env), result)
        return result

    def visit_Aggregate(self, node: ir.Aggregate, env: Env) -> z3.ExprRef:
        return self._aggregate(node, env)

    def divide(self, a, b) -> z3.ArithRef:
        q = self.fresh("quot")
        self.side.append(z3.Implies(b != 0, q * b == a))
        return q

    def sqrt(self, e) -> z3.ArithRef:
        y = self.fresh("sqrt")
        self.side.extend([y >= 0, z3.Implies(e >= 0, y * y == e), z3.Implies(e < 0, y == 0)])
        return y

    def _pow(self, node: ir.Binary, env) -> z3.ExprRef:
        exponent = node.right
        if not isinstance(exponent, ir.Const | ir.Unary):
            raise BackendError("z3 backend: `x ^ y` needs a constant exponent")
        value = exponent.value if isinstance(exponent, ir.Const) else (
            -exponent.operand.value if isinstance(exponent.operand, ir.Const) else None)
        if value is None:
            raise BackendError("z3 backend: `x ^ y` needs a constant exponent")
        base = self.encode(node.left, env)
        if value == 0.5:
            return self.sqrt(base)
        if float(value).is_integer():
            k = int(value)
            out = z3.RealVal(1)
            for _ in range(abs(k)):
                out = out * base
            return out if k >= 0 else self.divide(z3.RealVal(1), out)
        raise BackendError(f"z3 backend: `x ^ {value:g}` (a non-integer power other than 1/2) is not supported")

    def _aggregate(self, node: ir.Aggregate, env: Env) -> z3.ExprRef:
        """Over the n objects: each one's membership and body, combined by the op's AGGREGATE entry."""
        combine = ir.rule_for(AGGREGATE, node.op, self.backend, "the aggregate")
        members, bodies = [], []
        for j in range(self.n):
            inner = {**env, node.var: j}
            member = z3.And(self.present(j, env), *(self.encode(c, inner) for c in node.conds))
            members.append(member)
            bodies.append(self.encode(node.body, inner))
        return combine(self, members, bodies)

    def extreme(self, op: str, members: list, bodies: list) -> z3.ExprRef:
        """min / max: a fold over the members, from a fresh symbol that stands for +-inf (the empty set)."""
        infinity = self.fresh("inf" if op == "min" else "neginf")
        acc, seen = infinity, z3.BoolVal(False)
        better = (lambda x, y: x < y) if op == "min" else (lambda x, y: x > y)
        for m, b in zip(members, bodies):
            acc = z3.If(m, z3.If(z3.Or(z3.Not(seen), better(b, acc)), b, acc), acc)
            seen = z3.Or(seen, m)
        self.infinities.append((infinity, seen))
        return acc

    # ------------------------------------------------------------ definedness (IEEE values)
    def defined(self, node: ir.Node, env: Mapping[str, int] | None = None) -> z3.BoolRef:
        """The condition under which `node`'s IEEE value is finite and equal to `encode(node, env)`.

        Conservative: any inf or nan on the way makes the node undefined (even where IEEE would give a
        finite result, as in min(x, inf)); a condition whose value does not depend on an undefined
        operand is defined (false and X). sqrt of a negative is 0, a finite value of the language."""
        env = env or {}
        key = (id(node), tuple(sorted(env.items())))
        hit = self._defined_memo.get(key)
        if hit is not None and hit[0] is node:
            return hit[1]
        value = z3.simplify(self.dispatch("defined", node, env)) \
            if _may_be_undefined(self.program, node, self._leaves_reals) else z3.BoolVal(True)
        self._defined_memo[key] = (node, value)
        return value

    def defined_Const(self, node: ir.Const, env: Env) -> z3.BoolRef:
        finite = isinstance(node.value, bool | int) or math.isfinite(node.value)
        if not finite:
            self.hazards.append((z3.BoolVal(True), f"`{node.value}` (the literal)"))
        return z3.BoolVal(finite)

    def defined_Param(self, node: ir.Param, env: Env) -> z3.BoolRef:
        v = self.params[node.name]
        return z3.BoolVal(isinstance(v, z3.ExprRef) or math.isfinite(v))

    def defined_EgoField(self, node: ir.EgoField, env: Env) -> z3.BoolRef:
        return z3.BoolVal(True)  # world fields are finite numbers

    def defined_ObjField(self, node: ir.ObjField, env: Env) -> z3.BoolRef:
        return z3.BoolVal(True)

    def defined_DefRef(self, node: ir.DefRef, env: Env) -> z3.BoolRef:
        return self.defined(self.program.def_body(node.name), level_env(env))

    def defined_Unary(self, node: ir.Unary, env: Env) -> z3.BoolRef:
        ir.rule_for(UNARY, node.op, self.backend, "the unary op")  # both unary ops are total
        return self.defined(node.operand, env)

    def defined_Binary(self, node: ir.Binary, env: Env) -> z3.BoolRef:
        rule = ir.rule_for(DEFINED_BINARY, node.op, self.backend, "the definedness of the binary op")
        return rule(self, node, env, self.defined(node.left, env), self.defined(node.right, env))

    def defined_Call(self, node: ir.Call, env: Env) -> z3.BoolRef:
        ir.rule_for(CALLS, node.fn, self.backend, "the function")  # every function is total on finite arguments
        return z3.And(*[self.defined(a, env) for a in node.args])

    def defined_Piecewise(self, node: ir.Piecewise, env: Env) -> z3.BoolRef:
        out = self.defined(node.otherwise, env)
        for cond, value in reversed(node.cases):
            out = z3.And(self.defined(cond, env), z3.If(self.encode(cond, env), self.defined(value, env), out))
        return out

    # Temporal nodes: `prev` over earlier states (see the module's docstring), past windows over the
    # samples `window_offsets` gives; the others refused by name in both semantics (`refusal` says why):
    # a lemma or a nonneg proof that meets one is "not proved".
    def window_offsets(self, node: ir.Temporal | ir.WindowAggregate) -> tuple[int, int]:
        """(lo, hi): the window's samples k = lo..hi states before the one it is read at. The number of
        states is window/dt with dt the realization's step, which this encoder does not have: refused
        (check/engine.py's LemmaEncoder has it: the control period, fixed)."""
        raise refusal(node, self.backend)

    def _samples(self, node: ir.Temporal | ir.WindowAggregate, env: Env, hi: int) -> list[tuple[z3.BoolRef, dict]]:
        """For k = 0..hi: (the sample k states before `env`'s exists, and where an operand's bound object is
        present there; the env at it)."""
        operands = node.args if isinstance(node, ir.Temporal) else (node.operand,)
        read = [n for a in operands for n in ir.walk_with_defs(a, self.program)
                if isinstance(n, ir.EgoField | ir.ObjField | ir.DefRef)]
        if any(n.name.startswith(ir.NEXT) for n in read):  # to_next keeps a window's fields shifted
            raise ir.unsupported(self.backend, f"`{text(node)}` at x_t+dt (a window at the next state is not "
                                 "encoded; the window at x_t is)")
        if not any(isinstance(n, ir.EgoField | ir.ObjField) and n.name not in ir.STEP_QUANTITIES for n in read):
            raise ir.unsupported(self.backend, f"`{text(node)}` (a window over no field of a state)")
        at = level(env)
        free = ir.free_object_vars(node)
        if len(free) > 1:
            raise ir.unsupported(self.backend, f"a temporal operator over two objects ({', '.join(sorted(free))})")
        j = env[next(iter(free))] if free else None
        out = []
        for k in range(hi + 1):
            there = {**env, AT: at - k} if at - k else {v: i for v, i in env.items() if v != AT}
            conds = [self.position() >= k - at] if k else []
            if k and j is not None:
                conds.append(self.earlier(at - k, j, "valid"))
            out.append((z3.And(*conds), there))
        return out

    def _past_temporal(self, node: ir.Temporal, env: Env, semantics: Callable) -> z3.BoolRef:
        """once / historically / since over the window's samples (`semantics`: encode, or defined)."""
        lo, hi = self.window_offsets(node)
        samples = self._samples(node, env, hi)
        window = samples[lo:]
        if semantics == self.defined:  # computed from finite values: each sample's operands (conservative)
            read = samples if node.op == "since" else window  # since reads p after q's sample, below lo too
            return z3.And(*[z3.Implies(e, semantics(a, there)) for e, there in read for a in node.args])
        if node.op == "once":
            return z3.Or(*[z3.And(e, self.encode(node.args[0], there)) for e, there in window])
        if node.op == "historically":
            return z3.And(*[z3.Implies(e, self.encode(node.args[0], there)) for e, there in window])
        p, q = node.args  # p since q: q at some sample d of the window, p at every sample after it
        return z3.Or(*[z3.And(e, self.encode(q, there), *[z3.Implies(e2, self.encode(p, there2))
                                                           for e2, there2 in samples[:d]])
                       for d, (e, there) in enumerate(samples) if d >= lo])

    def visit_Temporal(self, node: ir.Temporal, env: Env) -> z3.ExprRef:
        if node.op in PAST_WINDOWS:
            return self._past_temporal(node, env, self.encode)
        if node.op != "prev":
            raise refusal(node, self.backend)
        before = {**env, AT: level(env) - 1}
        return z3.Or(z3.Not(self.earlier_exists(node.args[0], env)), self.encode(node.args[0], before))

    def visit_PrevValue(self, node: ir.PrevValue, env: Env) -> z3.ExprRef:
        before = {**env, AT: level(env) - 1}
        fallback = self.encode(node.operand if node.hold else node.initial, env)
        return z3.If(self.earlier_exists(node.operand, env), self.encode(node.operand, before), fallback)

    def visit_WindowAggregate(self, node: ir.WindowAggregate, env: Env) -> z3.ExprRef:
        if node.future:
            raise refusal(node, self.backend)
        lo, hi = self.window_offsets(node)
        window = self._samples(node, env, hi)[lo:]
        values = [self.encode(node.operand, there) for _, there in window]
        if node.op == "sum":
            return z3.Sum([z3.If(e, v, 0) for (e, _), v in zip(window, values)]) if window else z3.RealVal(0)
        rule = ir.rule_for({"max": "max", "min": "min"}, node.op, self.backend, "the window aggregate")
        return self.extreme(rule, [e for e, _ in window], values)  # a fresh +-inf where no sample exists

    def visit_Robustness(self, node: ir.Robustness, env: Env) -> z3.ExprRef:
        raise refusal(node, self.backend)

    def defined_Temporal(self, node: ir.Temporal, env: Env) -> z3.BoolRef:
        if node.op in PAST_WINDOWS:
            return self._past_temporal(node, env, self.defined)
        if node.op != "prev":
            raise refusal(node, self.backend)
        before = {**env, AT: level(env) - 1}  # true where there is no earlier state, whatever c is
        return z3.Or(z3.Not(self.earlier_exists(node.args[0], env)), self.defined(node.args[0], before))

    def defined_PrevValue(self, node: ir.PrevValue, env: Env) -> z3.BoolRef:
        before = {**env, AT: level(env) - 1}
        fallback = self.defined(node.operand if node.hold else node.initial, env)
        return z3.If(self.earlier_exists(node.operand, env), self.defined(node.operand, before), fallback)

    def defined_WindowAggregate(self, node: ir.WindowAggregate, env: Env) -> z3.BoolRef:
        if node.future:
            raise refusal(node, self.backend)
        lo, hi = self.window_offsets(node)
        window = self._samples(node, env, hi)[lo:]
        every = z3.And(*[z3.Implies(e, self.defined(node.operand, there)) for e, there in window])
        if node.op == "sum":
            return every
        nonempty = z3.Or(*[e for e, _ in window])  # an empty max / min is -inf / +inf
        self.hazards.append((z3.Not(nonempty), f"empty {node.op} in `{text(node)}`"))
        return z3.And(every, nonempty)

    def defined_Robustness(self, node: ir.Robustness, env: Env) -> z3.BoolRef:
        raise refusal(node, self.backend)

    def defined_Aggregate(self, node: ir.Aggregate, env: Env) -> z3.BoolRef:
        return self._defined_aggregate(node, env)

    def member_ok(self, node: ir.Aggregate, env: Mapping[str, int], j: int) -> z3.BoolRef:
        """Object j's part of an aggregate is defined: its filter, and its body where it is a member."""
        inner = {**env, node.var: j}
        conds = [self.encode(c, inner) for c in node.conds]
        ok = [self.defined(c, inner) for c in node.conds]
        ok.append(z3.Implies(z3.And(*conds), self.defined(node.body, inner)))
        return z3.Implies(self.present(j, env), z3.And(*ok))

    def _defined_aggregate(self, node: ir.Aggregate, env: Env) -> z3.BoolRef:
        """Every member's part is defined; a min / max also needs a member (empty is +-inf)."""
        needs_member = ir.rule_for(NEEDS_MEMBER, node.op, self.backend, "the definedness of the aggregate")
        every = z3.And(*[self.member_ok(node, env, j) for j in range(self.n)])
        if not needs_member:
            return every
        inner = [{**env, node.var: j} for j in range(self.n)]
        nonempty = z3.Or(*[z3.And(self.present(j, env), *(self.encode(c, inner[j]) for c in node.conds))
                           for j in range(self.n)])
        self.hazards.append((z3.Not(nonempty), f"empty {node.op} in `{text(node)}`"))
        return z3.And(every, nonempty)


def _exponent(node: ir.Binary) -> float | None:
    e = node.right
    if isinstance(e, ir.Const):
        return float(e.value)
    if isinstance(e, ir.Unary) and e.op == "neg" and isinstance(e.operand, ir.Const):
        return -float(e.operand.value)
    return None


def _finite_default(program: ir.Program, name: str) -> bool:
    return all(math.isfinite(p.default) for p in program.params if p.name == name)


def _division_leaves_reals(node: ir.Binary) -> bool:
    return not (isinstance(node.right, ir.Const) and node.right.value != 0)


def _power_leaves_reals(node: ir.Binary) -> bool:
    exponent = _exponent(node) or 0.0
    return exponent < 0 or not float(exponent).is_integer()


# binary op -> can it leave the reals on finite operands (x/0, 0^-1, (-1)^0.5)?
LEAVES_REALS_BINARY: dict[str, Callable[[ir.Binary], bool]] = {
    **{op: (lambda node: False) for op in ("add", "sub", "mul", "lt", "le", "gt", "ge", "eq", "ne", "and", "or")},
    "div": _division_leaves_reals,
    "pow": _power_leaves_reals,
}


def _unary_leaves_reals(program: ir.Program, node: ir.Unary) -> bool:
    ir.rule_for(UNARY, node.op, NAME, "the unary op")  # both are total
    return False


def _call_leaves_reals(program: ir.Program, node: ir.Call) -> bool:
    ir.rule_for(CALLS, node.fn, NAME, "the function")  # total on finite arguments (sqrt of a negative is 0)
    return False


# node class -> can this node itself (its children aside) leave the reals: a division by a non-constant,
# an inf, an empty min. `_may_be_undefined` adds the children.
_LEAVES_REALS: dict[type, Callable[[ir.Program, Any, dict], bool]] = {
    ir.Const: lambda program, node, memo: isinstance(node.value, float) and not math.isfinite(node.value),
    ir.Param: lambda program, node, memo: not _finite_default(program, node.name),
    ir.EgoField: lambda program, node, memo: False,
    ir.ObjField: lambda program, node, memo: False,
    ir.DefRef: lambda program, node, memo: _may_be_undefined(program, program.def_body(node.name), memo),
    ir.Unary: lambda program, node, memo: _unary_leaves_reals(program, node),
    ir.Binary: lambda program, node, memo: ir.rule_for(LEAVES_REALS_BINARY, node.op, NAME, "the binary op")(node),
    ir.Call: lambda program, node, memo: _call_leaves_reals(program, node),
    ir.Piecewise: lambda program, node, memo: False,
    ir.Aggregate: lambda program, node, memo: ir.rule_for(NEEDS_MEMBER, node.op, NAME, "the aggregate"),
    # prev itself is finite where its operand (or initial value, a child) is; the other temporal kinds
    # are refused here as in visit_ (a definedness pass never passes them as total)
    ir.PrevValue: lambda program, node, memo: False,
    # a window: its definedness is asked of the encoder (which refuses it without a step)
    ir.Temporal: lambda program, node, memo: node.op != "prev" and (node.op in PAST_WINDOWS or _refused(node)),
    ir.WindowAggregate: lambda program, node, memo: _refused(node) if node.future else True,
    ir.Robustness: lambda program, node, memo: _refused(node),
}


def _refused(node: ir.Node) -> bool:
    raise refusal(node)


def _may_be_undefined(program: ir.Program, node: ir.Node, memo: dict[int, tuple[ir.Node, bool]]) -> bool:
    """Can `node` leave the reals at all (a division by a non-constant, an inf, an empty min)?
    A static test that spares the definedness condition of most nodes. `memo` is the caller's (an
    encoder's `_leaves_reals`): id(node) -> (node, answer), the node kept so that its id stays its own."""
    key = id(node)
    hit = memo.get(key)
    if hit is not None and hit[0] is node:
        return hit[1]
    rule = _LEAVES_REALS.get(type(node))
    if rule is None:
        raise ir.unsupported(NAME, type(node))
    out = rule(program, node, memo) or any(_may_be_undefined(program, c, memo) for c in node.children())
    memo[key] = (node, out)
    return out


_TEXT_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "^", "lt": "<", "le": "<=", "gt": ">",
                "ge": ">=", "eq": "==", "ne": "!=", "and": "and", "or": "or"}


def _text_piecewise(node: ir.Piecewise, depth: int) -> str:
    parts = " ".join(f"{'if' if i == 0 else 'elif'} {text(c, depth + 1)} then {text(v, depth + 1)}"
                     for i, (c, v) in enumerate(node.cases))
    return f"({parts} else {text(node.otherwise, depth + 1)})"


# node class -> (node, depth) -> the node as rule-language text
TEXT: dict[type, Callable[[Any, int], str]] = {
    ir.Const: lambda node, depth: str(node.value).lower() if isinstance(node.value, bool) else f"{node.value:g}",
    ir.Param: lambda node, depth: node.name,
    ir.EgoField: lambda node, depth: _next_text(f"ego.{node.name}"),
    ir.ObjField: lambda node, depth: _next_text(f"{node.var}.{node.name}"),
    ir.DefRef: lambda node, depth: _next_text(node.name.replace("rule:", "").replace("ctrl:", "")),
    ir.Unary: lambda node, depth: f"{'not ' if node.op == 'not' else '-'}{text(node.operand, depth + 1)}",
    ir.Binary: lambda node, depth: (f"({text(node.left, depth + 1)} {_TEXT_BINARY.get(node.op, node.op)} "
                                    f"{text(node.right, depth + 1)})"),
    ir.Call: lambda node, depth: f"{node.fn}({', '.join(text(a, depth + 1) for a in node.args)})",
    ir.Piecewise: _text_piecewise,
    ir.Aggregate: lambda node, depth: f"{node.op}({text(node.body, depth + 1)} for {node.var} in {node.set_name})",
    ir.Temporal: lambda node, depth: (f"{node.op}({', '.join(text(a, depth + 1) for a in node.args)})"
                                      if node.op in ("prev", "next") else
                                      f"{node.op}[{text(node.lo, depth + 1)}, {text(node.hi, depth + 1)}]"
                                      f"({', '.join(text(a, depth + 1) for a in node.args)})"),
    ir.PrevValue: lambda node, depth: (f"prev({text(node.operand, depth + 1)})" if node.hold else
                                       f"prev({text(node.operand, depth + 1)}, {text(node.initial, depth + 1)})"),
    ir.WindowAggregate: lambda node, depth: (f"{node.op}({text(node.operand, depth + 1)} over "
                                             f"{'next' if node.future else 'last'} [{text(node.lo, depth + 1)}, "
                                             f"{text(node.hi, depth + 1)}])"),
    ir.Robustness: lambda node, depth: f"robustness({text(node.formula, depth + 1)})",
}


def text(node: ir.Node, depth: int = 0) -> str:
    """An IR node as rule-language text (for messages; deep subtrees are elided). A kind without a TEXT
    entry shows as its class name: a message never fails for want of a spelling."""
    if depth > 6:
        return "..."
    spell = TEXT.get(type(node))
    return spell(node, depth) if spell is not None else type(node).__name__


def _next_text(name: str) -> str:
    if ir.NEXT in name:
        return f"next({name.replace(ir.NEXT, '')})"
    return name


def _min(enc, *xs):
    out = xs[0]
    for x in xs[1:]:
        out = z3.If(x < out, x, out)
    return out


def _max(enc, *xs):
    out = xs[0]
    for x in xs[1:]:
        out = z3.If(x > out, x, out)
    return out


def _terms(f: Callable[..., z3.ExprRef]) -> Callable[[Z3Encoder, ir.Binary, Env], z3.ExprRef]:
    """A binary op of the two operands' terms (most of them): f(encoder, a, b)."""
    return lambda enc, node, env: f(enc, enc.encode(node.left, env), enc.encode(node.right, env))


UNARY: dict[str, Callable[[Any], z3.ExprRef]] = {"neg": lambda x: -x, "not": z3.Not}
# op -> (encoder, node, env) -> term: `pow` reads its exponent from the node (a constant), not a term
BINARY: dict[str, Callable[[Z3Encoder, ir.Binary, Env], z3.ExprRef]] = {
    "add": _terms(lambda enc, a, b: a + b),
    "sub": _terms(lambda enc, a, b: a - b),
    "mul": _terms(lambda enc, a, b: a * b),
    "div": _terms(lambda enc, a, b: enc.divide(a, b)),
    "pow": lambda enc, node, env: enc._pow(node, env),
    "lt": _terms(lambda enc, a, b: a < b),
    "le": _terms(lambda enc, a, b: a <= b),
    "gt": _terms(lambda enc, a, b: a > b),
    "ge": _terms(lambda enc, a, b: a >= b),
    "eq": _terms(lambda enc, a, b: a == b),
    "ne": _terms(lambda enc, a, b: a != b),
    "and": _terms(lambda enc, a, b: z3.And(a, b)),
    "or": _terms(lambda enc, a, b: z3.Or(a, b)),
}


def _defined_operands(enc: Z3Encoder, node: ir.Binary, env: Env, da: z3.BoolRef, db: z3.BoolRef) -> z3.BoolRef:
    return z3.And(da, db)


def _defined_and(enc: Z3Encoder, node: ir.Binary, env: Env, da: z3.BoolRef, db: z3.BoolRef) -> z3.BoolRef:
    a, b = enc.encode(node.left, env), enc.encode(node.right, env)  # false and X is false whatever X is
    return z3.Or(z3.And(da, db), z3.And(da, z3.Not(a)), z3.And(db, z3.Not(b)))


def _defined_or(enc: Z3Encoder, node: ir.Binary, env: Env, da: z3.BoolRef, db: z3.BoolRef) -> z3.BoolRef:
    a, b = enc.encode(node.left, env), enc.encode(node.right, env)
    return z3.Or(z3.And(da, db), z3.And(da, a), z3.And(db, b))


def _defined_div(enc: Z3Encoder, node: ir.Binary, env: Env, da: z3.BoolRef, db: z3.BoolRef) -> z3.BoolRef:
    b = enc.encode(node.right, env)
    enc.hazards.append((z3.And(da, db, b == 0), f"x/0 in `{text(node)}`"))
    return z3.And(da, db, b != 0)


def _defined_pow(enc: Z3Encoder, node: ir.Binary, env: Env, da: z3.BoolRef, db: z3.BoolRef) -> z3.BoolRef:
    exponent = _exponent(node)
    if exponent is not None and not float(exponent).is_integer():
        # a fractional power of a negative number is nan in the language (IEEE pow), not sqrt's 0
        base = enc.encode(node.left, env)
        enc.hazards.append((z3.And(da, base < 0), f"negative^{exponent:g} in `{text(node)}`"))
        ok = [da, base >= 0] + ([base != 0] if exponent < 0 else [])
        return z3.And(*ok)
    if exponent is not None and exponent < 0:
        base = enc.encode(node.left, env)
        enc.hazards.append((z3.And(da, base == 0), f"0^negative in `{text(node)}`"))
        return z3.And(da, base != 0)
    return z3.And(da, db)


# op -> (encoder, node, env, left defined, right defined) -> the node is defined
DEFINED_BINARY: dict[str, Callable[[Z3Encoder, ir.Binary, Env, z3.BoolRef, z3.BoolRef], z3.BoolRef]] = {
    **{op: _defined_operands for op in ("add", "sub", "mul", "lt", "le", "gt", "ge", "eq", "ne")},
    "and": _defined_and,
    "or": _defined_or,
    "div": _defined_div,
    "pow": _defined_pow,
}
# aggregate -> (encoder, members, bodies) -> term
AGGREGATE: dict[str, Callable[[Z3Encoder, list, list], z3.ExprRef]] = {
    "sum": lambda enc, members, bodies: z3.Sum([z3.If(m, b, 0) for m, b in zip(members, bodies)]) if members
    else z3.RealVal(0),
    "count": lambda enc, members, bodies: z3.Sum([z3.If(z3.And(m, b), 1, 0) for m, b in zip(members, bodies)])
    if members else z3.RealVal(0),
    "all": lambda enc, members, bodies: z3.And([z3.Implies(m, b) for m, b in zip(members, bodies)]),
    "any": lambda enc, members, bodies: z3.Or([z3.And(m, b) for m, b in zip(members, bodies)]),
    "min": lambda enc, members, bodies: enc.extreme("min", members, bodies),
    "max": lambda enc, members, bodies: enc.extreme("max", members, bodies),
}
# aggregate -> is it undefined on the empty set (+-inf)?
NEEDS_MEMBER: dict[str, bool] = {"sum": False, "count": False, "all": False, "any": False, "min": True, "max": True}
CALLS: dict[str, Callable[..., z3.ExprRef]] = {
    "sqrt": lambda enc, x: enc.sqrt(x),
    "abs": lambda enc, x: z3.If(x >= 0, x, -x),
    "min": _min,
    "max": _max,
    "clip": lambda enc, x, lo, hi: _min(enc, _max(enc, x, lo), hi),
}


def value_of(model: z3.ModelRef, term: z3.ExprRef) -> float | bool:
    """A model's value of a term as a Python number (algebraic numbers to double precision)."""
    v = model.eval(term, model_completion=True)
    if z3.is_true(v) or z3.is_false(v):
        return bool(z3.is_true(v))
    if z3.is_int_value(v):
        return v.as_long()
    if z3.is_rational_value(v):
        return v.numerator_as_long() / v.denominator_as_long()
    if z3.is_algebraic_value(v):
        return float(v.approx(20).as_fraction())
    raise BackendError(f"z3 backend: cannot read a number from {v}")


def exact_text(model: z3.ModelRef, term: z3.ExprRef) -> str:
    """A model's value as exact text: a rational `p/q`, or a root approximated to 20 digits."""
    v = model.eval(term, model_completion=True)
    if z3.is_rational_value(v):
        return str(v.as_fraction())
    if z3.is_algebraic_value(v):
        return v.approx(20).as_decimal(20)
    return str(v)


def evaluate_state(program: ir.Program, params: Mapping[str, float], roots: list[ir.Node],
                   ego: Mapping[str, float | bool | int], objects: list[Mapping[str, float | bool | int]],
                   timeout_ms: int = 10000) -> tuple[list[float | bool | None], bool]:
    """Values of `roots` on one concrete state, by solving the encoding with every input fixed.

    Every fresh symbol (sqrt, quotient) is then determined, except the ones standing for +-inf and
    quotients by zero: a root whose value depends on those reads as None. The second result says
    whether some empty min/max (a +-inf) occurred in this state.
    """
    enc = Z3Encoder(program, params, len(objects))
    terms = [enc.encode(r) for r in roots]
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    s.add(*enc.side)
    for f in program.ego:
        s.add(enc.ego[f.name] == _z3_value(ego[f.name]))
    for j, obj in enumerate(objects):
        s.add(enc.objects[j]["valid"] == bool(obj["valid"]))
        for f in program.objects:
            s.add(enc.objects[j][f.name] == _z3_value(obj[f.name]))
    if s.check() != z3.sat:
        raise BackendError("z3 backend: the encoding of a concrete state is unsatisfiable")
    model = s.model()
    through_infinity = any(z3.is_false(model.eval(seen, model_completion=True)) for _, seen in enc.infinities)
    out = []
    for t in terms:
        value = value_of(model, t)
        # determined? ask for a model where the term differs
        s.push()
        s.add(t != model.eval(t, model_completion=True))
        out.append(value if s.check() == z3.unsat else None)
        s.pop()
    return out, through_infinity


def _z3_value(v: float | bool | int):
    if isinstance(v, bool):
        return z3.BoolVal(v)
    if isinstance(v, int):
        return z3.IntVal(v)
    return z3.RealVal(Fraction(v))
