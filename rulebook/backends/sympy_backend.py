"""sympy backend: IR -> sympy expressions with `Piecewise`, for LaTeX and for lambdified scorers.

Two modes. `expand(node, n_objects)` unrolls aggregates over n symbolic objects (symbols named like
world keys, `obj.d[0]`); `lambdify_rule` turns that into a numpy function, a thin layer tested
against the reference interpreter. `display(node)` keeps aggregates symbolic (`\\sum_{o \\in O}`) and
definitions by name, for `rulebook show --latex`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import numpy as np
import sympy as sp
from sympy.logic.boolalg import BooleanFunction
from sympy.printing.numpy import NumPyPrinter

from rulebook import ir
from rulebook.errors import BackendError

_REL = {"lt": sp.Lt, "le": sp.Le, "gt": sp.Gt, "ge": sp.Ge}
_AGG_LATEX = {"sum": r"\sum", "min": r"\min", "max": r"\max", "all": r"\bigwedge", "any": r"\bigvee",
              "count": r"\#"}


class _SetAggregate(sp.Function):
    """An aggregate kept symbolic for display; subclasses carry op, variable and set name."""

    op = "sum"
    var = "o"
    set_name = "O"

    @classmethod
    def eval(cls, *args):
        return None

    def _latex(self, printer):
        body = printer._print(self.args[0])
        sub = rf"{self.var} \in {self.set_name}"
        if len(self.args) > 1:
            sub += r",\ " + printer._print(self.args[1])
        if self.op == "count":
            return rf"\left|\left\{{ {self.var} \in {self.set_name} : {body} \right\}}\right|"
        return rf"{_AGG_LATEX[self.op]}_{{{sub}}} \left({body}\right)"


class _BoolSetAggregate(BooleanFunction):
    """`all`/`any` kept symbolic: a Boolean, so that it can be an `if` condition."""

    op = "all"
    var = "o"
    set_name = "O"
    _latex = _SetAggregate._latex

    @classmethod
    def eval(cls, *args):
        return None


def _aggregate_class(op: str, var: str, set_name: str) -> type:
    base = _BoolSetAggregate if op in ("all", "any") else _SetAggregate
    return type(f"Agg_{op}_{set_name}", (base,), {"op": op, "var": var, "set_name": set_name})


class Where(sp.Function):
    """`if c then a else b` in the expanded (numeric) form, printed as numpy.where.

    sympy's own Piecewise folds conditions that contain Piecewise through `simplify_logic`, which
    fails on the nested Max/oo of our rules; an opaque function keeps the form exactly as written.
    """

    @classmethod
    def eval(cls, cond, a, b):
        if cond is sp.true:
            return a
        if cond is sp.false:
            return b
        return None


def _select(cond, a, b, boolean: bool):
    return sp.ITE(cond, a, b) if boolean else Where(cond, a, b)


class SympyTranslator:
    """One translation of a program's IR; `n_objects=None` means the display mode."""

    def __init__(self, program: ir.Program, params: Mapping[str, float] | None = None,
                 n_objects: int | None = None):
        self.program = program
        self.params = params
        self.n = n_objects
        self._defs: dict[str, sp.Expr] = {}

    # -- symbols
    def ego(self, name: str, ty: ir.Type) -> sp.Symbol:
        if self.n is None:
            return sp.Symbol(f"{name}_{{e}}")
        return sp.Symbol(f"ego.{name}") if isinstance(ty, ir.BoolT) else sp.Symbol(f"ego.{name}", real=True)

    def obj(self, var: str | int, name: str, ty: ir.Type) -> sp.Symbol:
        if self.n is None:
            return sp.Symbol(f"{name}_{{{var}}}")
        key = f"obj.{name}[{var}]"
        return sp.Symbol(key) if isinstance(ty, ir.BoolT) else sp.Symbol(key, real=True)

    def translate(self, node: ir.Node, env: Mapping[str, object] | None = None) -> sp.Basic:
        env = env or {}
        t = self.translate
        if isinstance(node, ir.Const):
            if isinstance(node.value, bool):
                return sp.true if node.value else sp.false
            if node.value == float("inf"):
                return sp.oo
            return sp.Integer(node.value) if float(node.value).is_integer() else sp.Float(node.value, 17)
        if isinstance(node, ir.Param):
            if self.params is not None and self.n is not None:
                return sp.Float(self.params[node.name], 17)
            return sp.Symbol(node.name, real=True)
        if isinstance(node, ir.EgoField):
            return self.ego(node.name, node.ty)
        if isinstance(node, ir.ObjField):
            return self.obj(env[node.var], node.name, node.ty)
        if isinstance(node, ir.DefRef):
            if self.n is None:
                return sp.Symbol(node.name)
            if node.name not in self._defs:
                self._defs[node.name] = t(self.program.def_body(node.name), {})
            return self._defs[node.name]
        if isinstance(node, ir.Unary):
            x = t(node.operand, env)
            return sp.Not(x) if node.op == "not" else -x
        if isinstance(node, ir.Binary):
            a, b = t(node.left, env), t(node.right, env)
            op = node.op
            if op in _REL:
                return _REL[op](a, b)
            if op in ("eq", "ne"):
                if isinstance(node.left.ty, ir.BoolT):
                    same = sp.Equivalent(a, b)
                else:
                    same = sp.Eq(a, b, evaluate=False)
                return same if op == "eq" else sp.Not(same)
            return {"add": lambda: a + b, "sub": lambda: a - b, "mul": lambda: a * b, "div": lambda: a / b,
                    "pow": lambda: a**b, "and": lambda: sp.And(a, b), "or": lambda: sp.Or(a, b)}[op]()
        if isinstance(node, ir.Call):
            args = [t(a, env) for a in node.args]
            if node.fn == "sqrt":
                return sp.sqrt(sp.Max(args[0], 0))
            if node.fn == "abs":
                return sp.Abs(args[0])
            if node.fn == "min":
                return sp.Min(*args)
            if node.fn == "max":
                return sp.Max(*args)
            if node.fn == "clip":
                return sp.Min(sp.Max(args[0], args[1]), args[2])
            raise BackendError(f"sympy backend: no function `{node.fn}`")
        if isinstance(node, ir.Piecewise):
            if self.n is None:
                pieces = [(t(v, env), t(c, env)) for c, v in node.cases]
                return sp.Piecewise(*pieces, (t(node.otherwise, env), True))
            result = t(node.otherwise, env)
            for c, v in reversed(node.cases):
                result = _select(t(c, env), t(v, env), result, isinstance(node.ty, ir.BoolT))
            return result
        if isinstance(node, ir.Aggregate):
            return self._aggregate(node, env)
        raise BackendError(f"sympy backend: unknown node {type(node).__name__}")

    def _aggregate(self, node: ir.Aggregate, env) -> sp.Basic:
        if self.n is None:
            inner = {**env, node.var: "o"}
            body = self.translate(node.body, inner)
            return _aggregate_class(node.op, "o", node.set_name)(body)
        members, bodies = [], []
        for j in range(self.n):
            inner = {**env, node.var: j}
            members.append(sp.And(sp.Symbol(f"obj.valid[{j}]"), *(self.translate(c, inner) for c in node.conds)))
            bodies.append(self.translate(node.body, inner))
        if node.op == "sum":
            return sp.Add(*(Where(m, b, 0) for m, b in zip(members, bodies)))
        if node.op == "count":
            return sp.Add(*(Where(sp.And(m, b), 1, 0) for m, b in zip(members, bodies)))
        if node.op == "all":
            return sp.And(*(sp.Or(sp.Not(m), b) for m, b in zip(members, bodies)))
        if node.op == "any":
            return sp.Or(*(sp.And(m, b) for m, b in zip(members, bodies)))
        fill = sp.oo if node.op == "min" else -sp.oo
        terms = [Where(m, b, fill) for m, b in zip(members, bodies)]
        if not terms:
            return fill
        return sp.Min(*terms) if node.op == "min" else sp.Max(*terms)


class _NumpyPrinter(NumPyPrinter):
    """sympy's numpy printer, minus `simplify_logic` on conditions (it can fail on nested Max/oo)."""

    def _print_Where(self, expr):
        return "{}({}, {}, {})".format(self._module_format("numpy.where"), *map(self._print, expr.args))

    def _print_ITE(self, expr):
        return "{}({}, {}, {})".format(self._module_format("numpy.where"), *map(self._print, expr.args))

    def _print_Piecewise(self, expr):
        conds = ", ".join(self._print(c) for _, c in expr.args)
        values = ", ".join(self._print(e) for e, _ in expr.args)
        return "{}([{}], [{}], default={})".format(self._module_format("numpy.select"), conds, values,
                                                   self._module_format("numpy.nan"))


def display(program: ir.Program, node: ir.Node) -> sp.Basic:
    """A readable symbolic form: aggregates over named sets, definitions by name."""
    return SympyTranslator(program).translate(node)


def latex(program: ir.Program, node: ir.Node) -> str:
    return sp.latex(display(program, node))


def lambdify_rule(program: ir.Program, node: ir.Node,
                  n_objects: int) -> Callable[[Mapping[str, np.ndarray], Mapping[str, float]], np.ndarray]:
    """A numpy function `f(world, params)` computing `node` on N states x n_objects, via lambdify.

    Parameters stay symbols (arguments of the function), so one compilation serves every value.
    """
    tr = SympyTranslator(program, None, n_objects)
    expr = tr.translate(node)
    symbols = sorted(expr.free_symbols, key=lambda s: s.name)
    fn = sp.lambdify(symbols, expr, modules=[{"functools": functools}, "numpy"], printer=_NumpyPrinter)

    def run(world: Mapping[str, np.ndarray], params: Mapping[str, float]) -> np.ndarray:
        args = []
        for s in symbols:
            name = s.name
            if "[" in name:
                key, j = name[:-1].split("[")
                args.append(np.asarray(world[key])[:, int(j)])
            elif name in params:
                args.append(np.float64(params[name]))
            else:
                args.append(np.asarray(world[name]))
        n = len(world["obj.valid"])
        with np.errstate(all="ignore"):
            return np.broadcast_to(np.asarray(fn(*args), dtype=np.float64), (n,))

    return run
