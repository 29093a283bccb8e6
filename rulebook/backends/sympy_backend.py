"""sympy backend: IR -> sympy expressions, for `rulebook show` / `--latex` and for lambdified scorers.

Two forms. `SympyTranslator` unrolls aggregates over n symbolic objects (symbols named like world
keys, `obj.d[0]`); `lambdify_rule` turns that into a numpy function. `display(node)` is what `show`
prints: aggregates over named sets with their `if` filters and their own variables, definitions by
name, `if` chains as written, each operator as written (no reordering or folding); `latex` prints it
in the subset of LaTeX that matplotlib's mathtext parses, names escaped. `evaluate_display` computes
a display form back from the sympy tree alone: tests compare it with the reference interpreter, so
what is shown is what is scored.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import sympy as sp
from sympy.logic.boolalg import BooleanFunction
from sympy.printing.numpy import NumPyPrinter

from rulebook import ir
from rulebook.errors import BackendError

# aggregate -> its LaTeX operator (count is printed as the size of a set: `|{o in O : ...}|`)
AGGREGATE_LATEX = {"sum": r"\sum", "min": r"\min", "max": r"\max", "all": r"\bigwedge", "any": r"\bigvee",
                   "count": None}


def latex_name(name: str) -> str:
    """A rule-language name as LaTeX that mathtext accepts: one letter italic, else upright, `_` escaped."""
    if len(name) == 1:
        return name
    return r"\mathrm{" + name.replace("\\", "").replace("_", r"\_").replace("{", "").replace("}", "") + "}"


class DisplaySymbol(sp.Symbol):
    """A name of the display form: `k` (parameter), `v_max` (definition), `ego.v`, `o.d` (a field of the
    object bound as `o`), or an enum member `"truck"#1` (its index after `#`). Printed as LaTeX by
    `_latex`; evaluated by `evaluate_display`."""

    def _latex(self, printer):
        name = self.name
        if name.startswith('"'):  # an enum member
            return r"\mathrm{" + name[1:name.index('"', 1)].replace("_", r"\_") + "}"
        if "." in name:
            base, field = name.split(".", 1)
            return f"{latex_name(field)}_{{{latex_name(base)}}}"
        return latex_name(name)

    def _sympystr(self, printer):
        return self.name.split("#")[0]


class _SetAggregate(sp.Function):
    """An aggregate kept symbolic for display: args are (body, *membership conditions); subclasses
    carry the op, the variable as written, the set's name and how many conditions are the set's own."""

    op = "sum"
    var = "o"
    set_name = "O"
    set_conds = 0

    @classmethod
    def eval(cls, *args):
        return None

    def _latex(self, printer):
        body = printer._print(self.args[0])
        filters = [printer._print(c) for c in self.args[1 + self.set_conds:]]
        sub = rf"{self.var} \in {latex_name(self.set_name)}"
        if self.op == "count":
            conds = filters + ([] if self.args[0] is sp.true else [body])
            cond = r" \wedge ".join(r"\left(" + c + r"\right)" for c in conds) or r"\top"
            return r"\left|\left\{ " + sub + " : " + cond + r" \right\}\right|"
        if self.op == "any" and self.args[0] is sp.true:  # not empty(S)
            return r"\left(\exists\, " + sub + (r" : " + r" \wedge ".join(filters) if filters else "") + r"\right)"
        if filters:
            sub += r",\ " + r",\ ".join(filters)
        return rf"{AGGREGATE_LATEX[self.op]}_{{{sub}}} \left({body}\right)"

    def _sympystr(self, printer):
        body = printer._print(self.args[0])
        filters = [printer._print(c) for c in self.args[1 + self.set_conds:]]
        if self.op == "count" and self.args[0] is sp.true and not filters:
            return f"count({self.set_name})"
        where = f" if {' and '.join(filters)}" if filters else ""
        return f"{self.op}({body} for {self.var} in {self.set_name}{where})"


class _BoolSetAggregate(BooleanFunction):
    """`all`/`any` kept symbolic: a Boolean, so that it can be an `if` condition."""

    op = "all"
    var = "o"
    set_name = "O"
    set_conds = 0
    _latex = _SetAggregate._latex
    _sympystr = _SetAggregate._sympystr

    @classmethod
    def eval(cls, *args):
        return None


def _aggregate_class(op: str, var: str, set_name: str, set_conds: int) -> type:
    base = _BoolSetAggregate if op in ("all", "any") else _SetAggregate
    return type(f"Agg_{op}_{var}_{set_name}_{set_conds}", (base,),
                {"op": op, "var": var, "set_name": set_name, "set_conds": set_conds})


class DisplayPiecewise(sp.Function):
    """`if c1 then a elif c2 then b else d`, kept exactly as written: args (c1, a, c2, b, ..., d).

    sympy's Piecewise prints as `\\begin{cases}` (not in mathtext) and may fold branches."""

    op = "if"  # the loosest binding: parenthesized as an operand

    @classmethod
    def eval(cls, *args):
        return None

    def _latex(self, printer):
        *pairs, otherwise = self.args
        parts = [rf"{printer._print(v)}\ \mathrm{{if}}\ {printer._print(c)}" for c, v in zip(pairs[::2], pairs[1::2])]
        parts.append(rf"{printer._print(otherwise)}\ \mathrm{{otherwise}}")
        return r"\left\{ " + r";\ ".join(parts) + r" \right."

    def _sympystr(self, printer):
        *pairs, otherwise = self.args
        parts = [f"if {printer._print(c)} then {printer._print(v)}" for c, v in zip(pairs[::2], pairs[1::2])]
        return "(" + " el".join(parts) + f" else {printer._print(otherwise)})"


class _BoolPiecewise(BooleanFunction):
    """A DisplayPiecewise whose branches are conditions."""

    op = "if"

    _latex = DisplayPiecewise._latex
    _sympystr = DisplayPiecewise._sympystr

    @classmethod
    def eval(cls, *args):
        return None


class Where(sp.Function):
    """`if c then a else b` in the expanded (numeric) form, printed as numpy.where.

    sympy's own Piecewise folds conditions that contain Piecewise through `simplify_logic`, which
    fails on the nested Max/oo of our rules; an opaque function keeps the form exactly as written.
    Numeric only (a bool `if` is an ITE): real, so that a comparison with it is not refused
    (`Where(Eq(o.v, 0), ...)` would otherwise read as non-real inside an inequality).
    """

    is_extended_real = True

    @classmethod
    def eval(cls, cond, a, b):
        if cond is sp.true:
            return a
        if cond is sp.false:
            return b
        return None


class Divide(sp.Function):
    """`a / b` in the expanded form, printed as numpy.true_divide: sympy would fold `x/0` to zoo and
    `0/0` to nan at translation time, which numpy cannot print and IEEE does not say."""

    is_extended_real = True  # for sympy's Min/Max, which refuse what they cannot order

    @classmethod
    def eval(cls, a, b):
        return None

    def _eval_evalf(self, prec):  # never folded to a number: 0/0 stays for numpy to compute
        return None


class Power(sp.Function):
    """`a ^ b` in the expanded form, printed as the numpy backend's power (sympy folds `0^-1` to zoo)."""

    is_extended_real = True

    @classmethod
    def eval(cls, a, b):
        return None

    def _eval_evalf(self, prec):
        return None


class Minimum(sp.Function):
    """min of the expanded form, printed as numpy.minimum folded (NaN-propagating, as the language's);
    sympy's Min refuses arguments it cannot order and folds others."""

    @classmethod
    def eval(cls, *args):
        return None


class Maximum(sp.Function):
    @classmethod
    def eval(cls, *args):
        return None


def _select(cond, a, b, boolean: bool):
    return sp.ITE(cond, a, b) if boolean else Where(cond, a, b)


def _same(a, b, node: ir.Binary, evaluate: bool = True) -> sp.Basic:
    """`a == b`: an equivalence for conditions, an equation for numbers (kept unevaluated)."""
    if isinstance(node.left.ty, ir.BoolT):
        return sp.Equivalent(a, b) if evaluate else sp.Equivalent(a, b, evaluate=False)
    return sp.Eq(a, b, evaluate=False)


NAME = "backend `sympy`"

# The expanded form's op tables: operands already translated (binary ops also get the node, for the
# operand type that `==` depends on).
UNARY: dict[str, Callable[[sp.Basic], sp.Basic]] = {"neg": lambda x: -x, "not": sp.Not}
BINARY: dict[str, Callable[[Any, Any, ir.Binary], sp.Basic]] = {
    "add": lambda a, b, node: a + b,
    "sub": lambda a, b, node: a - b,
    "mul": lambda a, b, node: a * b,
    "div": lambda a, b, node: Divide(a, b),
    "pow": lambda a, b, node: Power(a, b),
    "lt": lambda a, b, node: sp.Lt(a, b),
    "le": lambda a, b, node: sp.Le(a, b),
    "gt": lambda a, b, node: sp.Gt(a, b),
    "ge": lambda a, b, node: sp.Ge(a, b),
    "eq": lambda a, b, node: _same(a, b, node),
    "ne": lambda a, b, node: sp.Not(_same(a, b, node)),
    "and": lambda a, b, node: sp.And(a, b),
    "or": lambda a, b, node: sp.Or(a, b),
}
CALL: dict[str, Callable[..., sp.Basic]] = {
    "sqrt": lambda x: Power(Maximum(x, 0), sp.Rational(1, 2)),  # the language's sqrt: 0 below 0
    "abs": sp.Abs,
    "min": lambda *xs: Minimum(*xs),
    "max": lambda *xs: Maximum(*xs),
    "clip": lambda x, lo, hi: Minimum(Maximum(x, lo), hi),
}


def _extreme(op: str) -> Callable[[list, list], sp.Basic]:
    fill = sp.oo if op == "min" else -sp.oo
    fold = Minimum if op == "min" else Maximum

    def extreme(members: list, bodies: list) -> sp.Basic:
        terms = [Where(m, b, fill) for m, b in zip(members, bodies)]
        return fold(*terms) if terms else fill

    return extreme


# aggregate -> (the members' conditions, their bodies) -> the unrolled expression
AGGREGATE: dict[str, Callable[[list, list], sp.Basic]] = {
    "sum": lambda members, bodies: sp.Add(*(Where(m, b, 0) for m, b in zip(members, bodies))),
    "count": lambda members, bodies: sp.Add(*(Where(sp.And(m, b), 1, 0) for m, b in zip(members, bodies))),
    "all": lambda members, bodies: sp.And(*(sp.Or(sp.Not(m), b) for m, b in zip(members, bodies))),
    "any": lambda members, bodies: sp.Or(*(sp.And(m, b) for m, b in zip(members, bodies))),
    "min": _extreme("min"),
    "max": _extreme("max"),
}


class SympyTranslator(ir.Visitor[sp.Basic]):
    """The expanded form: aggregates unrolled over `n_objects` symbolic objects (for lambdify)."""

    backend = NAME

    def __init__(self, program: ir.Program, params: Mapping[str, float] | None = None,
                 n_objects: int = 1):
        self.program = program
        self.params = params
        self.n = n_objects
        self._defs: dict[str, sp.Expr] = {}

    # -- symbols
    def ego(self, name: str, ty: ir.Type) -> sp.Symbol:
        return sp.Symbol(f"ego.{name}") if isinstance(ty, ir.BoolT) else sp.Symbol(f"ego.{name}", real=True)

    def obj(self, var: str | int, name: str, ty: ir.Type) -> sp.Symbol:
        key = f"obj.{name}[{var}]"
        return sp.Symbol(key) if isinstance(ty, ir.BoolT) else sp.Symbol(key, real=True)

    def translate(self, node: ir.Node, env: Mapping[str, str | int] | None = None) -> sp.Basic:
        return self.visit(node, env or {})

    def visit_Const(self, node: ir.Const, env) -> sp.Basic:
        if isinstance(node.value, bool):
            return sp.true if node.value else sp.false
        if node.value == float("inf"):
            return sp.oo
        return sp.Integer(node.value) if float(node.value).is_integer() else sp.Float(node.value, 17)

    def visit_Param(self, node: ir.Param, env) -> sp.Basic:
        if self.params is not None:
            return sp.Float(self.params[node.name], 17)
        return sp.Symbol(node.name, real=True)

    def visit_EgoField(self, node: ir.EgoField, env) -> sp.Basic:
        return self.ego(node.name, node.ty)

    def visit_ObjField(self, node: ir.ObjField, env) -> sp.Basic:
        return self.obj(env[node.var], node.name, node.ty)

    def visit_DefRef(self, node: ir.DefRef, env) -> sp.Basic:
        if node.name not in self._defs:
            self._defs[node.name] = self.translate(self.program.def_body(node.name), {})
        return self._defs[node.name]

    def visit_Unary(self, node: ir.Unary, env) -> sp.Basic:
        return ir.rule_for(UNARY, node.op, NAME, "the unary op")(self.translate(node.operand, env))

    def visit_Binary(self, node: ir.Binary, env) -> sp.Basic:
        fn = ir.rule_for(BINARY, node.op, NAME, "the binary op")
        return fn(self.translate(node.left, env), self.translate(node.right, env), node)

    def visit_Call(self, node: ir.Call, env) -> sp.Basic:
        fn = ir.rule_for(CALL, node.fn, NAME, "the function")
        return fn(*[self.translate(a, env) for a in node.args])

    def visit_Piecewise(self, node: ir.Piecewise, env) -> sp.Basic:
        result = self.translate(node.otherwise, env)
        for c, v in reversed(node.cases):
            result = _select(self.translate(c, env), self.translate(v, env), result, isinstance(node.ty, ir.BoolT))
        return result

    def visit_Aggregate(self, node: ir.Aggregate, env) -> sp.Basic:
        combine = ir.rule_for(AGGREGATE, node.op, NAME, "the aggregate")
        members, bodies = [], []
        for j in range(self.n):
            inner = {**env, node.var: j}
            members.append(sp.And(sp.Symbol(f"obj.valid[{j}]"), *(self.translate(c, inner) for c in node.conds)))
            bodies.append(self.translate(node.body, inner))
        return combine(members, bodies)


    # The expanded form is one state's formula (lambdify over a state's symbols): an operator that reads
    # other states has none. Refused by name; `show` prints the display form (DisplayTranslator).
    def visit_Temporal(self, node: ir.Temporal, env) -> sp.Basic:
        raise ir.unsupported(self.backend, f"the temporal op `{node.op}` (it reads other states; "
                                           "the display form shows it)")

    def visit_PrevValue(self, node: ir.PrevValue, env) -> sp.Basic:
        raise ir.unsupported(self.backend, "node kind `PrevValue` (it reads the previous state)")

    def visit_WindowAggregate(self, node: ir.WindowAggregate, env) -> sp.Basic:
        raise ir.unsupported(self.backend, "node kind `WindowAggregate` (it reads a window of states)")

    def visit_Robustness(self, node: ir.Robustness, env) -> sp.Basic:
        raise ir.unsupported(self.backend, "node kind `Robustness` (it reads other states)")


class _NumpyPrinter(NumPyPrinter):
    """sympy's numpy printer, minus `simplify_logic` on conditions (it can fail on nested Max/oo)."""

    def _print_Where(self, expr):
        return "{}({}, {}, {})".format(self._module_format("numpy.where"), *map(self._print, expr.args))

    def _print_Minimum(self, expr):
        return self._fold("minimum", expr)

    def _print_Maximum(self, expr):
        return self._fold("maximum", expr)

    def _print_Divide(self, expr):
        return "{}({}, {})".format(self._module_format("numpy.true_divide"), *map(self._print, expr.args))

    def _print_Power(self, expr):
        return "language_pow({}, {})".format(*map(self._print, expr.args))  # lambdify_rule passes it

    def _print_And(self, expr):  # sympy's `logical_and.reduce((a, b))` fails on a scalar beside an array
        return self._fold("logical_and", expr)

    def _print_Or(self, expr):
        return self._fold("logical_or", expr)

    def _fold(self, ufunc, expr):
        return "{}({}, [{}])".format(self._module_format("functools.reduce"), self._module_format(f"numpy.{ufunc}"),
                                     ", ".join(self._print(a) for a in expr.args))

    def _print_ITE(self, expr):
        return "{}({}, {}, {})".format(self._module_format("numpy.where"), *map(self._print, expr.args))

    def _print_Piecewise(self, expr):
        conds = ", ".join(self._print(c) for _, c in expr.args)
        values = ", ".join(self._print(e) for e, _ in expr.args)
        return "{}([{}], [{}], default={})".format(self._module_format("numpy.select"), conds, values,
                                                   self._module_format("numpy.nan"))


class DisplayTranslator(ir.Visitor[sp.Basic]):
    """IR -> the display form: aggregates over named sets with their filters, definitions by name,
    `if` as written, every name a DisplaySymbol. `evaluate_display` computes it back (the test that the
    display is the scored formula). One `visit_<Node>` per node kind; the op tables follow the class."""

    backend = "backend `sympy` (display)"

    def __init__(self, program: ir.Program):
        self.program = program

    def translate(self, node: ir.Node, env: Mapping[str, str] | None = None) -> sp.Basic:
        return self.visit(node, env or {})

    def visit_Const(self, node: ir.Const, env) -> sp.Basic:
        if isinstance(node.value, bool):
            return sp.true if node.value else sp.false
        if isinstance(node.ty, ir.EnumT):
            return DisplaySymbol(f'"{node.ty.members[int(node.value)]}"#{node.value}')  # an enum's code
        if node.value == float("inf"):
            return sp.oo
        if node.value == float("-inf"):
            return -sp.oo
        return sp.Integer(int(node.value)) if float(node.value).is_integer() else sp.Float(node.value, 17)

    def visit_Param(self, node: ir.Param, env) -> sp.Basic:
        return DisplaySymbol(node.name, real=True)

    def visit_EgoField(self, node: ir.EgoField, env) -> sp.Basic:
        return DisplaySymbol(f"ego.{node.name}", **({} if isinstance(node.ty, ir.BoolT) else {"real": True}))

    def visit_ObjField(self, node: ir.ObjField, env) -> sp.Basic:
        return DisplaySymbol(f"{env[node.var]}.{node.name}", **({} if isinstance(node.ty, ir.BoolT) else
                                                                  {"real": True}))

    def visit_DefRef(self, node: ir.DefRef, env) -> sp.Basic:
        return DisplaySymbol(node.name, **({} if isinstance(node.ty, ir.BoolT) else {"real": True}))

    def visit_Unary(self, node: ir.Unary, env) -> sp.Basic:
        return ir.rule_for(DISPLAY_UNARY, node.op, self.backend, "the unary op")(self.translate(node.operand, env))

    def visit_Binary(self, node: ir.Binary, env) -> sp.Basic:
        fn = ir.rule_for(DISPLAY_BINARY, node.op, self.backend, "the binary op")
        return fn(self.translate(node.left, env), self.translate(node.right, env), node)

    def visit_Call(self, node: ir.Call, env) -> sp.Basic:
        fn = ir.rule_for(DISPLAY_CALL, node.fn, self.backend, "the function")
        return fn(*[self.translate(a, env) for a in node.args])

    def visit_Piecewise(self, node: ir.Piecewise, env) -> sp.Basic:
        args = [x for c, v in node.cases for x in (self.translate(c, env), self.translate(v, env))]
        cls = _BoolPiecewise if isinstance(node.ty, ir.BoolT) else DisplayPiecewise
        return cls(*args, self.translate(node.otherwise, env))

    def visit_Aggregate(self, node: ir.Aggregate, env) -> sp.Basic:
        ir.rule_for(AGGREGATE_LATEX, node.op, self.backend, "the aggregate")
        var = node.written_var or "o"
        while var in env.values():  # a shadowing variable gets a prime, so the two stay apart
            var += "'"
        inner = {**env, node.var: var}
        body = self.translate(node.body, inner)
        conds = [self.translate(c, inner) for c in node.conds]
        return _aggregate_class(node.op, var, node.set_name, min(node.set_conds, len(conds)))(body, *conds)


    # -- temporal nodes (docs/language.md "Time"): kept symbolic, printed as STL
    def visit_Temporal(self, node: ir.Temporal, env) -> sp.Basic:
        args = [self.translate(a, env) for a in node.args]
        return _temporal_class(node.op, _interval_text(self, node, env, node.op))(*args)

    def visit_PrevValue(self, node: ir.PrevValue, env) -> sp.Basic:
        args = [self.translate(node.operand, env)] + ([] if node.hold else [self.translate(node.initial, env)])
        return _temporal_class("prev_value", ("", ""))(*args)

    def visit_WindowAggregate(self, node: ir.WindowAggregate, env) -> sp.Basic:
        direction = "next" if node.future else "last"
        cls = _temporal_class(f"{node.op}_{direction}", _interval_text(self, node, env, direction))
        return cls(self.translate(node.operand, env))

    def visit_Robustness(self, node: ir.Robustness, env) -> sp.Basic:
        return _temporal_class("robustness", ("", ""))(self.translate(node.formula, env))


# op -> (LaTeX, text) formats; {i}: the interval, {0}, {1}: the operands. STL's letters F (eventually),
# G (always), O (once), H (historically), S, U: matplotlib's mathtext, which `show --latex` output must
# parse (tests/rulebook/test_show.py), has neither \Diamond nor \Box.
TEMPORAL_LATEX: dict[str, tuple[str, str]] = {
    "prev": (r"\ominus\left({0}\right)", "prev({0})"),
    "next": (r"\bigcirc\left({0}\right)", "next({0})"),
    "once": (r"\mathbf{{O}}_{{{i}}}\left({0}\right)", "once{t}({0})"),
    "historically": (r"\mathbf{{H}}_{{{i}}}\left({0}\right)", "historically{t}({0})"),
    "eventually": (r"\mathbf{{F}}_{{{i}}}\left({0}\right)", "eventually{t}({0})"),
    "always": (r"\mathbf{{G}}_{{{i}}}\left({0}\right)", "always{t}({0})"),
    "since": (r"\left({0}\right) \mathcal{{S}}_{{{i}}} \left({1}\right)", "({0}) since{t} ({1})"),
    "until": (r"\left({0}\right) \mathcal{{U}}_{{{i}}} \left({1}\right)", "({0}) until{t} ({1})"),
    "prev_value": (r"\mathrm{{prev}}\left({args}\right)", "prev({args})"),
    "robustness": (r"\rho\left({0}\right)", "robustness({0})"),
}
for _op in ir.WINDOW_OPS:
    for _d in ("last", "next"):  # max over the last [a, b]: \max^{\mathrm{last}}_{[a, b]}
        TEMPORAL_LATEX[f"{_op}_{_d}"] = (
            "\\" + _op + r"^{{\mathrm{{" + _d + r"}}}}_{{{i}}}\left({0}\right)", _op + "({0} over " + _d + " {t})")


def _interval_text(tr: DisplayTranslator, node: ir.Temporal | ir.WindowAggregate, env, what: str) -> tuple[str, str]:
    """([a, b] in LaTeX, [a, b] as written) of an operator's interval."""
    if isinstance(node, ir.Temporal) and node.op in ("prev", "next"):
        return "", ""
    def text(bound: ir.Node) -> str:
        if isinstance(bound, ir.Const):
            v = float(bound.value)
            return "inf" if math.isinf(v) else ("0" if v == 0 else f"{v:g} [s]")
        return str(tr.translate(bound, env))

    def tex(bound: ir.Node) -> str:
        if isinstance(bound, ir.Const):
            v = float(bound.value)
            return r"\infty" if math.isinf(v) else ("0" if v == 0 else rf"{v:g}\,\mathrm{{s}}")
        return sp.latex(tr.translate(bound, env))

    return rf"[{tex(node.lo)}, {tex(node.hi)}]", f"[{text(node.lo)}, {text(node.hi)}]"


def _temporal_class(op: str, interval: tuple[str, str]) -> type:
    latex_fmt, text_fmt = ir.rule_for(TEMPORAL_LATEX, op, "backend `sympy` (display)", "the temporal op")
    base = BooleanFunction if op in ir.TEMPORAL_OPS else sp.Function

    def _latex(self, printer):
        args = [printer._print(a) for a in self.args]
        return latex_fmt.format(*args, i=interval[0], args=", ".join(args))

    def _sympystr(self, printer):
        args = [printer._print(a) for a in self.args]
        return text_fmt.format(*args, t=interval[1], args=", ".join(args))

    attrs = {"eval": classmethod(lambda cls, *a: None), "_latex": _latex, "_sympystr": _sympystr,
             "temporal_op": op}
    if base is sp.Function:
        attrs["is_extended_real"] = True
    return type(f"Temporal_{op}_{abs(hash(interval))}", (base,), attrs)


def _display_function(name: str, latex_fmt: str) -> type:
    """A function of the display form printed as written (sympy's Min/Max/Abs fold and reorder)."""

    def _latex(self, printer):
        return latex_fmt.format(", ".join(printer._print(a) for a in self.args))

    def _sympystr(self, printer):
        return f"{name}({', '.join(printer._print(a) for a in self.args)})"

    return type(f"Display_{name}", (sp.Function,), {"eval": classmethod(lambda cls, *a: None), "_latex": _latex,
                                                     "_sympystr": _sympystr, "fn": name})


def _operator(name: str, latex_fmt: str, text_fmt: str) -> type:
    """An arithmetic operator of the display form, kept as written (sympy's Add/Mul reorder and fold);
    operands that are themselves operators are parenthesized."""

    def wrap(printer, arg, right: bool, latex_mode: bool):
        out = printer._print(arg)
        mine, theirs = _PRECEDENCE[name], _PRECEDENCE.get(getattr(arg, "op", ""), 9)
        if latex_mode and name == "div" or latex_mode and name == "pow" and right:
            return out  # \frac and a superscript group their operands
        # a right operand of equal precedence keeps its parentheses: `a - (b - c)`, `a + (b + c)` (rounding)
        if theirs < mine or (theirs == mine and (right or name == "pow")):
            return rf"\left({out}\right)" if latex_mode else f"({out})"
        return out

    def _latex(self, printer):
        return latex_fmt.format(*(wrap(printer, a, i > 0, True) for i, a in enumerate(self.args)))

    def _sympystr(self, printer):
        return text_fmt.format(*(wrap(printer, a, i > 0, False) for i, a in enumerate(self.args)))

    return type(f"Display_{name}", (sp.Function,), {"eval": classmethod(lambda cls, *a: None), "_latex": _latex,
                                                     "_sympystr": _sympystr, "op": name})


_Add = _operator("add", "{} + {}", "{} + {}")
_Sub = _operator("sub", "{} - {}", "{} - {}")
_Mul = _operator("mul", r"{} \cdot {}", "{}*{}")
_Div = _operator("div", r"\frac{{{}}}{{{}}}", "{}/{}")
_Pow = _operator("pow", "{{{}}}^{{{}}}", "{}^{}")
_Neg = _operator("neg", "-{}", "-{}")
_OPERATORS = (_Add, _Sub, _Mul, _Div, _Pow, _Neg)
_PRECEDENCE = {"if": 0, "add": 1, "sub": 1, "mul": 2, "div": 2, "neg": 3, "pow": 4}

_DisplaySqrt = _display_function("sqrt", r"\sqrt{{{}}}")
_DisplayAbs = _display_function("abs", r"\left|{}\right|")
_DisplayMin = _display_function("min", r"\min\left({}\right)")
_DisplayMax = _display_function("max", r"\max\left({}\right)")
_DisplayClip = _display_function("clip", r"\mathrm{{clip}}\left({}\right)")

# The display form's op tables (operands already translated; a binary op also gets its node).
DISPLAY_UNARY: dict[str, Callable[[sp.Basic], sp.Basic]] = {
    "neg": lambda x: _Neg(x), "not": lambda x: sp.Not(x, evaluate=False)}
DISPLAY_BINARY: dict[str, Callable[[Any, Any, ir.Binary], sp.Basic]] = {
    "add": lambda a, b, node: _Add(a, b),
    "sub": lambda a, b, node: _Sub(a, b),
    "mul": lambda a, b, node: _Mul(a, b),
    "div": lambda a, b, node: _Div(a, b),
    "pow": lambda a, b, node: _Pow(a, b),
    "lt": lambda a, b, node: sp.Lt(a, b, evaluate=False),
    "le": lambda a, b, node: sp.Le(a, b, evaluate=False),
    "gt": lambda a, b, node: sp.Gt(a, b, evaluate=False),
    "ge": lambda a, b, node: sp.Ge(a, b, evaluate=False),
    "eq": lambda a, b, node: _same(a, b, node, evaluate=False),
    "ne": lambda a, b, node: sp.Not(_same(a, b, node, evaluate=False), evaluate=False),
    "and": lambda a, b, node: sp.And(a, b, evaluate=False),
    "or": lambda a, b, node: sp.Or(a, b, evaluate=False),
}
DISPLAY_CALL: dict[str, Callable[..., sp.Basic]] = {
    "sqrt": _DisplaySqrt, "abs": _DisplayAbs, "min": _DisplayMin, "max": _DisplayMax, "clip": _DisplayClip}


def display(program: ir.Program, node: ir.Node, env: Mapping[str, str] | None = None) -> sp.Basic:
    """A readable symbolic form: aggregates over named sets (with their filters), definitions by name;
    `env` names the object variables free in `node` (a set's filter)."""
    return DisplayTranslator(program).translate(node, env)


def latex(program: ir.Program, node: ir.Node) -> str:
    """The display form as LaTeX (matplotlib's mathtext parses it; tests/rulebook/test_show.py)."""
    return sp.latex(display(program, node), order="none")


def evaluate_display(program: ir.Program, expr: sp.Basic, params: Mapping[str, float],
                     state) -> float | bool:
    """The value of a display form on one state (a reference.State), computed from the sympy tree alone:
    the check that what `show` prints is what is scored. Arithmetic in IEEE doubles, as the language's."""
    from rulebook.backends import reference as ref

    if getattr(expr, "temporal_op", None) is not None or any(
            getattr(a, "temporal_op", None) is not None for a in sp.preorder_traversal(expr)):
        raise BackendError("evaluate_display: a temporal operator reads other states; the display form is "
                           "evaluated on one state only")
    defs = {name: display(program, body) for name, body in program.defs}
    cache: dict[str, float | bool] = {}

    def ev(e, objs):
        if isinstance(e, DisplaySymbol):
            name = e.name
            if name.startswith('"'):
                return int(name.split("#")[1])
            if "." in name:
                base, field = name.split(".", 1)
                return state.ego[field] if base == "ego" else objs[base][field]
            if name in params:
                return params[name]
            if name not in cache:
                cache[name] = ev(defs[name], {})
            return cache[name]
        if e is sp.true or e is sp.false:
            return bool(e)
        if e is sp.oo:
            return math.inf
        if e is sp.S.NegativeInfinity:
            return -math.inf
        if isinstance(e, sp.Number):
            return float(e)
        if isinstance(e, _SetAggregate | _BoolSetAggregate):
            identity, combine = ref.AGGREGATE[e.op]
            values = []
            for obj in state.objects:
                if not obj["valid"]:
                    continue
                inner = {**objs, e.var: obj}
                if all(ev(c, inner) for c in e.args[1:]):
                    values.append(ev(e.args[0], inner))
            return combine(values) if values else identity
        if isinstance(e, DisplayPiecewise | _BoolPiecewise):
            *pairs, otherwise = e.args
            for c, v in zip(pairs[::2], pairs[1::2]):
                if ev(c, objs):
                    return ev(v, objs)
            return ev(otherwise, objs)
        args = [ev(a, objs) for a in e.args]
        if isinstance(e, _OPERATORS):
            return -args[0] if e.op == "neg" else ref.BINARY[e.op](*args)
        if hasattr(e, "fn"):
            return ref.CALL[e.fn](*args)
        table = {sp.StrictLessThan: "lt", sp.LessThan: "le", sp.StrictGreaterThan: "gt", sp.GreaterThan: "ge",
                 sp.Equality: "eq"}
        for cls, op in table.items():
            if isinstance(e, cls):
                return ref.BINARY[op](*args)
        if isinstance(e, sp.Not):
            return not args[0]
        if isinstance(e, sp.And):
            return all(args)
        if isinstance(e, sp.Or):
            return any(args)
        if isinstance(e, sp.Equivalent):
            return args[0] == args[1]
        raise BackendError(f"evaluate_display: no value for {type(e).__name__}")

    return ev(expr, {})


def lambdify_rule(program: ir.Program, node: ir.Node,
                  n_objects: int) -> Callable[[Mapping[str, np.ndarray], Mapping[str, float]], np.ndarray]:
    """A numpy function `f(world, params)` computing `node` on N states x n_objects, via lambdify.

    Parameters stay symbols (arguments of the function), so one compilation serves every value.
    """
    tr = SympyTranslator(program, None, n_objects)
    expr = tr.translate(node)
    symbols = sorted(expr.free_symbols, key=lambda s: s.name)
    from rulebook.backends.numpy_backend import ieee_pow

    fn = sp.lambdify(symbols, expr, modules=[{"functools": functools, "language_pow": ieee_pow}, "numpy"],
                     printer=_NumpyPrinter)

    def run(world: Mapping[str, np.ndarray], params: Mapping[str, float]) -> np.ndarray:
        args: list[Any] = []  # lambdify's arguments: arrays and float64 scalars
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
