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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from fractions import Fraction

import z3

from rulebook import ir
from rulebook.errors import BackendError


class Z3Encoder:
    """Encodes IR nodes of `program` for `n_objects` symbolic objects.

    `params` maps a parameter to a number or a z3 term (symbolic parameters for proofs). World fields
    become z3 constants named like the world dict keys: `ego.v`, `obj.d[0]`, `obj.valid[0]`.
    """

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
        self.ego = {f.name: self._const(f"ego.{f.name}", f.ty) for f in program.ego}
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
        """Enum codes within range (the only constraint every world satisfies)."""
        out = []
        for f in self.program.ego:
            if isinstance(f.ty, ir.EnumT):
                out.append(z3.And(self.ego[f.name] >= 0, self.ego[f.name] < len(f.ty.members)))
        for obj in self.objects:
            for f in self.program.objects:
                if isinstance(f.ty, ir.EnumT):
                    out.append(z3.And(obj[f.name] >= 0, obj[f.name] < len(f.ty.members)))
        return out

    # ------------------------------------------------------------ the op tables
    def encode(self, node: ir.Node, env: Mapping[str, int] | None = None) -> z3.ExprRef:
        """The term of `node` with bound variables mapped to object indices; equal subtrees share terms
        (and their fresh sqrt / quotient symbols).

        Looked up by the node's identity first: the structural key hashes a whole IR tree, and the same
        node objects are encoded again and again (every rule, definition and lemma reuses them)."""
        env = env or {}
        bound = tuple(sorted(env.items()))
        by_id = self.__dict__.setdefault("_memo_by_id", {})
        hit = by_id.get((id(node), bound))
        if hit is not None and hit[0] is node:
            return hit[1]
        cache = self.__dict__.setdefault("_memo", {})
        key = (node, bound)
        if key not in cache:
            cache[key] = self._encode(node, env)
        by_id[(id(node), bound)] = (node, cache[key])  # the node is kept, so its id stays its own
        return cache[key]

    def _encode(self, node: ir.Node, env: Mapping[str, int]) -> z3.ExprRef:
        if isinstance(node, ir.Const):
            if isinstance(node.value, bool):
                return z3.BoolVal(node.value)
            if isinstance(node.ty, ir.EnumT):
                return z3.IntVal(node.value)
            if node.value in (float("inf"), float("-inf")) or node.value != node.value:
                return self.fresh("inf")  # meaningless: `defined` is false here
            return z3.RealVal(Fraction(node.value))
        if isinstance(node, ir.Param):
            v = self.params[node.name]
            if isinstance(v, z3.ExprRef):
                return v
            if not math.isfinite(v):
                return self.fresh("inf")
            return z3.RealVal(Fraction(v))
        if isinstance(node, ir.EgoField):
            return self.ego[node.name]
        if isinstance(node, ir.ObjField):
            return self.objects[env[node.var]][node.name]
        if isinstance(node, ir.DefRef):
            if node.name not in self._defs:
                self._defs[node.name] = self.encode(self.program.def_body(node.name), {})
            return self._defs[node.name]
        if isinstance(node, ir.Unary):
            x = self.encode(node.operand, env)
            return z3.Not(x) if node.op == "not" else -x
        if isinstance(node, ir.Binary):
            return self._binary(node, env)
        if isinstance(node, ir.Call):
            args = [self.encode(a, env) for a in node.args]
            return CALLS[node.fn](self, *args)
        if isinstance(node, ir.Piecewise):
            result = self.encode(node.otherwise, env)
            for cond, value in reversed(node.cases):
                result = z3.If(self.encode(cond, env), self.encode(value, env), result)
            return result
        if isinstance(node, ir.Aggregate):
            return self._aggregate(node, env)
        raise BackendError(f"z3 backend: unknown node {type(node).__name__}")

    def _binary(self, node: ir.Binary, env) -> z3.ExprRef:
        if node.op == "pow":
            return self._pow(node, env)
        a, b = self.encode(node.left, env), self.encode(node.right, env)
        if node.op == "div":
            return self.divide(a, b)
        return BINARY[node.op](a, b)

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

    def _aggregate(self, node: ir.Aggregate, env) -> z3.ExprRef:
        members, bodies = [], []
        for j in range(self.n):
            inner = {**env, node.var: j}
            member = z3.And(self.objects[j]["valid"], *(self.encode(c, inner) for c in node.conds))
            members.append(member)
            bodies.append(self.encode(node.body, inner))
        if node.op == "sum":
            return z3.Sum([z3.If(m, b, 0) for m, b in zip(members, bodies)]) if members else z3.RealVal(0)
        if node.op == "count":
            return z3.Sum([z3.If(z3.And(m, b), 1, 0) for m, b in zip(members, bodies)]) if members else \
                z3.RealVal(0)
        if node.op == "all":
            return z3.And([z3.Implies(m, b) for m, b in zip(members, bodies)])
        if node.op == "any":
            return z3.Or([z3.And(m, b) for m, b in zip(members, bodies)])
        # min / max: fold over members, starting from a fresh symbol that stands for +-inf
        infinity = self.fresh("inf" if node.op == "min" else "neginf")
        acc, seen = infinity, z3.BoolVal(False)
        better = (lambda x, y: x < y) if node.op == "min" else (lambda x, y: x > y)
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
        value = z3.simplify(self._defined(node, env)) if _may_be_undefined(self.program, node) else z3.BoolVal(True)
        self._defined_memo[key] = (node, value)
        return value

    def _defined(self, node: ir.Node, env: Mapping[str, int]) -> z3.BoolRef:
        if isinstance(node, ir.Const):
            finite = isinstance(node.value, bool | int) or math.isfinite(node.value)
            if not finite:
                self.hazards.append((z3.BoolVal(True), f"`{node.value}` (the literal)"))
            return z3.BoolVal(finite)
        if isinstance(node, ir.Param):
            v = self.params[node.name]
            return z3.BoolVal(isinstance(v, z3.ExprRef) or math.isfinite(v))
        if isinstance(node, ir.EgoField | ir.ObjField):
            return z3.BoolVal(True)  # world fields are finite numbers
        if isinstance(node, ir.DefRef):
            return self.defined(self.program.def_body(node.name), {})
        if isinstance(node, ir.Unary):
            return self.defined(node.operand, env)
        if isinstance(node, ir.Binary):
            da, db = self.defined(node.left, env), self.defined(node.right, env)
            if node.op == "and":  # false and X is false whatever X is
                a, b = self.encode(node.left, env), self.encode(node.right, env)
                return z3.Or(z3.And(da, db), z3.And(da, z3.Not(a)), z3.And(db, z3.Not(b)))
            if node.op == "or":
                a, b = self.encode(node.left, env), self.encode(node.right, env)
                return z3.Or(z3.And(da, db), z3.And(da, a), z3.And(db, b))
            if node.op == "div":
                b = self.encode(node.right, env)
                self.hazards.append((z3.And(da, db, b == 0), f"x/0 in `{text(node)}`"))
                return z3.And(da, db, b != 0)
            exponent = _exponent(node) if node.op == "pow" else None
            if exponent is not None and not float(exponent).is_integer():
                # a fractional power of a negative number is nan in the language (IEEE pow), not sqrt's 0
                base = self.encode(node.left, env)
                self.hazards.append((z3.And(da, base < 0), f"negative^{exponent:g} in `{text(node)}`"))
                ok = [da, base >= 0] + ([base != 0] if exponent < 0 else [])
                return z3.And(*ok)
            if exponent is not None and exponent < 0:
                base = self.encode(node.left, env)
                self.hazards.append((z3.And(da, base == 0), f"0^negative in `{text(node)}`"))
                return z3.And(da, base != 0)
            return z3.And(da, db)
        if isinstance(node, ir.Call):
            return z3.And(*[self.defined(a, env) for a in node.args])
        if isinstance(node, ir.Piecewise):
            out = self.defined(node.otherwise, env)
            for cond, value in reversed(node.cases):
                out = z3.And(self.defined(cond, env), z3.If(self.encode(cond, env), self.defined(value, env), out))
            return out
        if isinstance(node, ir.Aggregate):
            return self._defined_aggregate(node, env)
        raise BackendError(f"z3 backend: unknown node {type(node).__name__}")

    def member_ok(self, node: ir.Aggregate, env: Mapping[str, int], j: int) -> z3.BoolRef:
        """Object j's part of an aggregate is defined: its filter, and its body where it is a member."""
        inner = {**env, node.var: j}
        conds = [self.encode(c, inner) for c in node.conds]
        ok = [self.defined(c, inner) for c in node.conds]
        ok.append(z3.Implies(z3.And(*conds), self.defined(node.body, inner)))
        return z3.Implies(self.objects[j]["valid"], z3.And(*ok))

    def _defined_aggregate(self, node: ir.Aggregate, env: Mapping[str, int]) -> z3.BoolRef:
        every = z3.And(*[self.member_ok(node, env, j) for j in range(self.n)])
        if node.op not in ("min", "max"):
            return every
        inner = [{**env, node.var: j} for j in range(self.n)]
        nonempty = z3.Or(*[z3.And(self.objects[j]["valid"], *(self.encode(c, inner[j]) for c in node.conds))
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


def _may_be_undefined(program: ir.Program, node: ir.Node, _seen: dict | None = None) -> bool:
    """Can `node` leave the reals at all (a division by a non-constant, an inf, an empty min)?
    A static test that spares the definedness condition of most nodes."""
    memo = _seen if _seen is not None else program.__dict__.setdefault("_z3_may_be_undefined", {})
    key = id(node)
    if key in memo and memo[key][0] is node:
        return memo[key][1]
    out = False
    if isinstance(node, ir.Const):
        out = isinstance(node.value, float) and not math.isfinite(node.value)
    elif isinstance(node, ir.Param):
        out = not math.isfinite(program.param(node.name).default) if any(
            p.name == node.name for p in program.params) else False
    elif isinstance(node, ir.DefRef):
        out = _may_be_undefined(program, program.def_body(node.name), memo)
    elif isinstance(node, ir.Binary) and node.op == "div":
        out = not (isinstance(node.right, ir.Const) and node.right.value != 0)
    elif isinstance(node, ir.Binary) and node.op == "pow":
        exponent = _exponent(node) or 0.0
        out = exponent < 0 or not float(exponent).is_integer()
    elif isinstance(node, ir.Aggregate) and node.op in ("min", "max"):
        out = True
    if not out:
        out = any(_may_be_undefined(program, c, memo) for c in node.children())
    memo[key] = (node, out)
    return out


_TEXT_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "^", "lt": "<", "le": "<=", "gt": ">",
                "ge": ">=", "eq": "==", "ne": "!=", "and": "and", "or": "or"}


def text(node: ir.Node, depth: int = 0) -> str:
    """An IR node as rule-language text (for messages; deep subtrees are elided)."""
    if depth > 6:
        return "..."
    if isinstance(node, ir.Const):
        return str(node.value).lower() if isinstance(node.value, bool) else f"{node.value:g}"
    if isinstance(node, ir.Param):
        return node.name
    if isinstance(node, ir.EgoField):
        return _next_text(f"ego.{node.name}")
    if isinstance(node, ir.ObjField):
        return _next_text(f"{node.var}.{node.name}")
    if isinstance(node, ir.DefRef):
        return _next_text(node.name.replace("rule:", "").replace("ctrl:", ""))
    if isinstance(node, ir.Unary):
        return f"{'not ' if node.op == 'not' else '-'}{text(node.operand, depth + 1)}"
    if isinstance(node, ir.Binary):
        return f"({text(node.left, depth + 1)} {_TEXT_BINARY[node.op]} {text(node.right, depth + 1)})"
    if isinstance(node, ir.Call):
        return f"{node.fn}({', '.join(text(a, depth + 1) for a in node.args)})"
    if isinstance(node, ir.Piecewise):
        parts = " ".join(f"{'if' if i == 0 else 'elif'} {text(c, depth + 1)} then {text(v, depth + 1)}"
                         for i, (c, v) in enumerate(node.cases))
        return f"({parts} else {text(node.otherwise, depth + 1)})"
    if isinstance(node, ir.Aggregate):
        return f"{node.op}({text(node.body, depth + 1)} for {node.var} in {node.set_name})"
    return type(node).__name__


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


BINARY = {
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
    "lt": lambda a, b: a < b, "le": lambda a, b: a <= b, "gt": lambda a, b: a > b, "ge": lambda a, b: a >= b,
    "eq": lambda a, b: a == b, "ne": lambda a, b: a != b, "and": z3.And, "or": z3.Or,
}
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
