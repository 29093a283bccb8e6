"""Syntax tree -> typed IR, with every static check that needs no solver.

Resolves names (with did-you-mean), rejects duplicates, checks bool/float/enum use, runs dimensional
analysis, inlines per-object functions, flattens sets into aggregate conditions, orders definitions
and builds the rulebook's priority order (rejecting cycles). The z3 non-negativity proof runs later
(nonneg.py), on the IR this module returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

from rulebook import ir, syntax
from rulebook.errors import (
    PriorityError,
    RuleNameError,
    RuleTypeError,
    Span,
    UnitError,
    did_you_mean,
)
from rulebook.units import ACCELERATION, DIMENSIONLESS, LENGTH, TIME, Dim, resolve_unit

BUILTIN_FUNCTIONS = {"sqrt": 1, "abs": 1, "clip": 3, "min": None, "max": None, "count": 1, "empty": 1}
AGGREGATES = set(ir.AGGREGATE_OPS)
TEMPORAL_CALLS = ("prev", "next", "once", "historically", "robustness")  # written as calls: `prev(x)`
WINDOWED_OPS = ("once", "historically", "eventually", "always")  # written `op[a, b](phi)`
RESERVED = {"ego", "objects", "true", "false", "inf"} | set(BUILTIN_FUNCTIONS) | AGGREGATES

F = ir.FloatT
BOOL = ir.BoolT()


def _unit_text(unit: syntax.UnitExpr | None) -> str:
    if unit is None:
        return "1"
    num = [n if e == 1 else f"{n}^{e}" for n, e in unit.factors if e > 0]
    den = [n if e == -1 else f"{n}^{-e}" for n, e in unit.factors if e < 0]
    top = "*".join(num) or "1"
    return top + ("/" + "*".join(den) if den else "")


@dataclass
class _Scope:
    """Object variables in scope: the name written in the file -> the unique IR variable."""

    vars: dict[str, str]
    depth: int = 0  # how many aggregates enclose this point

    def bind(self, name: str, unique: str) -> _Scope:
        return _Scope({**self.vars, name: unique}, self.depth + 1)


class _Checker:
    def __init__(self, decls: list[syntax.Decl], source: str):
        self.source = source
        self.params: dict[str, syntax.ParamDecl] = {}
        self.ego: dict[str, syntax.FieldDecl] = {}
        self.objects: dict[str, syntax.FieldDecl] = {}
        self.state_defs: dict[str, syntax.DefDecl] = {}
        self.object_defs: dict[str, syntax.DefDecl] = {}
        self.sets: dict[str, syntax.SetDecl] = {}
        self.rules: dict[str, syntax.RuleDecl] = {}
        self.controllers: dict[str, syntax.ControllerDecl] = {}
        self.rulebooks: list[syntax.RulebookDecl] = []
        self.lemma_decls: list[syntax.LemmaDecl] = []
        self.lemma_mode = False  # inside a lemma: rule names, `next(...)`, `o.acc` and `travel` are allowed
        self.lowered_defs: dict[str, ir.Node] = {}
        self.lowered_calls: dict[tuple, ir.Node] = {}  # (per-object function, object, depth, lemma) -> body
        self.def_order: list[str] = []
        self.in_progress: list[str] = []
        self.param_dims: dict[str, Dim] = {}
        self._collect(decls)

    # ------------------------------------------------------------ collection and duplicates
    def _collect(self, decls: list[syntax.Decl]) -> None:
        values: dict[str, Span] = {}

        def claim(name: str, span: Span, what: str) -> None:
            if name in RESERVED:
                raise RuleNameError(f"`{name}` is a reserved word and cannot name a {what}", span)
            if name in values:
                raise RuleNameError(f"`{name}` is already defined at {values[name]}", span)
            values[name] = span

        for d in decls:
            if isinstance(d, syntax.ParamDecl):
                claim(d.name, d.span, "parameter")
                self.params[d.name] = d
            elif isinstance(d, syntax.DefDecl):
                claim(d.name, d.span, "definition")
                (self.object_defs if d.param else self.state_defs)[d.name] = d
            elif isinstance(d, syntax.SetDecl):
                claim(d.name, d.span, "set")
                self.sets[d.name] = d
            elif isinstance(d, syntax.WorldDecl):
                for table, fields in ((self.ego, d.ego), (self.objects, d.objects)):
                    for f in fields:
                        if f.name in table:
                            raise RuleNameError(
                                f"field `{f.name}` is already declared at {table[f.name].span}", f.span
                            )
                        if f.name == "valid" and table is self.objects:
                            raise RuleNameError(
                                "`valid` is implicit: every object has it (the presence mask)", f.span
                            )
                        table[f.name] = f
            elif isinstance(d, syntax.RuleDecl):
                if d.name in self.rules:
                    raise RuleNameError(f"rule `{d.name}` is already defined at {self.rules[d.name].span}", d.span)
                self.rules[d.name] = d
            elif isinstance(d, syntax.ControllerDecl):
                if d.name in self.controllers:
                    raise RuleNameError(
                        f"controller `{d.name}` is already defined at {self.controllers[d.name].span}", d.span
                    )
                self.controllers[d.name] = d
            elif isinstance(d, syntax.LemmaDecl):
                if any(x.name == d.name for x in self.lemma_decls):
                    raise RuleNameError(f"lemma `{d.name}` is already defined", d.span)
                self.lemma_decls.append(d)
            elif isinstance(d, syntax.RulebookDecl):
                # An including file may declare its own rulebook over the included rules (rules/repaired.rb
                # over rules/paper.rb); two in one file is an error. `priority` picks the root file's.
                same_file = [r for r in self.rulebooks if r.span.file == d.span.file]
                if same_file:
                    raise RuleNameError(
                        f"only one rulebook per file; the first is at {same_file[0].span}", d.span
                    )
                self.rulebooks.append(d)
        for f in self.objects.values():
            if f.kind == "enum" and len(set(f.members)) != len(f.members):
                raise RuleNameError(f"enum `{f.name}` repeats a member", f.span)

    # ------------------------------------------------------------ types
    def field_type(self, f: syntax.FieldDecl) -> ir.Type:
        if f.kind == "float":
            assert f.unit is not None  # the grammar gives every float field a unit: `float UNIT`
            return F(resolve_unit(f.unit)[1])
        if f.kind == "bool":
            return BOOL
        return ir.EnumT(f.members)

    def field_info(self, f: syntax.FieldDecl) -> ir.FieldInfo:
        scale = resolve_unit(f.unit)[0] if f.kind == "float" and f.unit is not None else 1.0
        return ir.FieldInfo(f.name, self.field_type(f), f.span, scale, _unit_text(f.unit) if f.kind == "float" else "")

    def param_dim(self, name: str) -> Dim:
        if name not in self.param_dims:
            unit = self.params[name].unit
            self.param_dims[name] = resolve_unit(unit)[1] if unit else DIMENSIONLESS
        return self.param_dims[name]

    @staticmethod
    def unify_dims(a: Dim | None, b: Dim | None, span: Span, what: str) -> Dim | None:
        if a is None:
            return b
        if b is None or a == b:
            return a
        raise UnitError(f"{what} [{a}] and [{b}]: the dimensions differ", span)

    def expect_float(self, node: ir.Node, span: Span, what: str) -> ir.FloatT:
        if not isinstance(node.ty, ir.FloatT):
            raise RuleTypeError(f"{what} needs a number, got {node.ty}", span)
        return node.ty

    def expect_bool(self, node: ir.Node, span: Span, what: str) -> None:
        if not isinstance(node.ty, ir.BoolT):
            raise RuleTypeError(f"{what} needs a condition (bool), got {node.ty}", span)

    # ------------------------------------------------------------ names
    def all_names(self, scope: _Scope) -> set[str]:
        return set(self.params) | set(self.state_defs) | set(self.object_defs) | set(self.sets) | set(
            scope.vars
        ) | {"ego", "objects", "inf"}

    def lower_name(self, e: syntax.Name, scope: _Scope) -> ir.Node:
        n = e.id
        if n in scope.vars:
            raise RuleTypeError(f"`{n}` is an object; use one of its fields, e.g. `{n}.d`", e.span)
        if n in self.params:
            return ir.Param(F(self.param_dim(n)), n)
        if n in self.state_defs:
            body = self.lower_def(n, e.span)
            return ir.DefRef(body.ty, n)
        if n in self.object_defs:
            p = self.object_defs[n].param
            raise RuleTypeError(f"`{n}` is a per-object function: call it as `{n}({p})`", e.span)
        if self.lemma_mode and n in self.rules:
            return self.rule_ref(n)
        if self.lemma_mode and n in self.controllers:
            return self.controller_ref(n)
        if n in self.sets or n == "objects":
            raise RuleTypeError(
                f"`{n}` is a set, not a value: use `count({n})` or an aggregate like `sum(... for o in {n})`",
                e.span,
            )
        if n in ("ego",):
            raise RuleTypeError("`ego` is the ego vehicle; use one of its fields, e.g. `ego.v`", e.span)
        raise RuleNameError(f"unknown name `{n}`{did_you_mean(n, self.all_names(scope))}", e.span)

    def rule_ref(self, name: str) -> ir.Node:
        return self._declaration_ref(f"rule:{name}", self.rules[name].body)

    def controller_ref(self, name: str) -> ir.Node:
        return self._declaration_ref(f"ctrl:{name}", self.controllers[name].body)

    def _declaration_ref(self, key: str, body: syntax.Expr) -> ir.Node:
        """A rule or controller used as a value (lemmas only): a definition named `rule:R` / `ctrl:C`."""
        if key not in self.lowered_defs:
            self.lowered_defs[key] = self.lower(body, _Scope({}))
            self.def_order.append(key)
        return ir.DefRef(self.lowered_defs[key].ty, key)

    def lower_def(self, name: str, span: Span) -> ir.Node:
        if name in self.lowered_defs:
            return self.lowered_defs[name]
        if name in self.in_progress:
            cycle = " -> ".join([*self.in_progress[self.in_progress.index(name):], name])
            raise RuleNameError(f"definitions refer to each other in a cycle: {cycle}", span)
        self.in_progress.append(name)
        d = self.state_defs[name]
        body = self.lower(d.body, _Scope({}))
        self.in_progress.pop()
        self.lowered_defs[name] = body
        self.def_order.append(name)
        return body

    def lower_field(self, e: syntax.Field, scope: _Scope) -> ir.Node:
        if e.base == "ego":
            if e.name == "travel" and self.lemma_mode and "travel" not in self.ego:
                return ir.EgoField(F(LENGTH), "travel")
            if e.name not in self.ego:
                raise RuleNameError(
                    f"the ego has no field `{e.name}`{did_you_mean(e.name, self.ego)}", e.span
                )
            return ir.EgoField(self.field_type(self.ego[e.name]), e.name)
        if e.base in scope.vars:
            if e.name == "acc" and self.lemma_mode and "acc" not in self.objects:
                return ir.ObjField(F(ACCELERATION), scope.vars[e.base], "acc")
            if e.name == "travel" and self.lemma_mode and "travel" not in self.objects:
                return ir.ObjField(F(LENGTH), scope.vars[e.base], "travel")
            if e.name == "valid":
                return ir.ObjField(BOOL, scope.vars[e.base], "valid")
            if e.name not in self.objects:
                raise RuleNameError(
                    f"objects have no field `{e.name}`{did_you_mean(e.name, [*self.objects, 'valid'])}", e.span
                )
            return ir.ObjField(self.field_type(self.objects[e.name]), scope.vars[e.base], e.name)
        if e.base in self.params or e.base in self.state_defs:
            raise RuleTypeError(f"`{e.base}` is a number and has no fields", e.span)
        raise RuleNameError(
            f"unknown name `{e.base}`{did_you_mean(e.base, [*scope.vars, 'ego'])} (fields belong to `ego` or to "
            "an object bound by `for o in SET`)",
            e.span,
        )

    # ------------------------------------------------------------ sets
    def set_conditions(
        self, set_name: str, unique: str, span: Span, depth: int, seen: tuple[str, ...] = ()
    ) -> tuple:
        if set_name == "objects":
            return ()
        if set_name not in self.sets:
            raise RuleNameError(
                f"unknown set `{set_name}`{did_you_mean(set_name, [*self.sets, 'objects'])}", span
            )
        if set_name in seen:
            raise RuleNameError(f"set `{set_name}` is defined in terms of itself", span)
        s = self.sets[set_name]
        conds = self.set_conditions(s.source, unique, s.span, depth, (*seen, set_name))
        if s.filter is None:
            return conds
        if s.var in self.params or s.var in self.state_defs:
            raise RuleNameError(f"`{s.var}` already names a value; pick another object variable", s.span)
        c = self.lower(s.filter, _Scope({s.var: unique}, depth))
        self.expect_bool(c, s.filter.span, f"the filter of set `{set_name}`")
        return (*conds, c)

    # ------------------------------------------------------------ expressions
    def lower(self, e: syntax.Expr, scope: _Scope) -> ir.Node:
        method = getattr(self, "lower_" + type(e).__name__.lower())
        return method(e, scope)

    def lower_number(self, e: syntax.Number, scope: _Scope) -> ir.Node:
        if e.unit is not None:
            scale, dim = resolve_unit(e.unit)
            return ir.Const(F(dim), e.value * scale)
        if e.value == 0 or e.value == float("inf"):
            return ir.Const(F(None), e.value)
        return ir.Const(F(DIMENSIONLESS), e.value)

    def lower_boollit(self, e: syntax.BoolLit, scope: _Scope) -> ir.Node:
        return ir.Const(BOOL, e.value)

    def lower_stringlit(self, e: syntax.StringLit, scope: _Scope) -> ir.Node:
        raise RuleTypeError(
            "a string can only be compared with an enum field, as in `o.kind == \"truck\"`", e.span
        )

    def lower_unary(self, e: syntax.Unary, scope: _Scope) -> ir.Node:
        x = self.lower(e.operand, scope)
        if e.op == "not":
            self.expect_bool(x, e.operand.span, "`not`")
            return ir.Unary(BOOL, "not", x)
        t = self.expect_float(x, e.operand.span, "`-`")
        return ir.Unary(t, "neg", x)

    def enum_const(self, other: ir.Node, s: syntax.StringLit) -> ir.Node:
        assert isinstance(other.ty, ir.EnumT)
        if s.value not in other.ty.members:
            raise RuleTypeError(
                f"`{s.value}` is not one of {', '.join(other.ty.members)}{did_you_mean(s.value, other.ty.members)}",
                s.span,
            )
        return ir.Const(other.ty, other.ty.members.index(s.value))

    def lower_binary(self, e: syntax.Binary, scope: _Scope) -> ir.Node:
        op = e.op
        if op in ("eq", "ne") and isinstance(e.right, syntax.StringLit):
            left = self.lower(e.left, scope)
            if not isinstance(left.ty, ir.EnumT):
                raise RuleTypeError(f"a string compares only with an enum field, not with {left.ty}", e.span)
            return ir.Binary(BOOL, op, left, self.enum_const(left, e.right))
        if op in ("eq", "ne") and isinstance(e.left, syntax.StringLit):
            right = self.lower(e.right, scope)
            if not isinstance(right.ty, ir.EnumT):
                raise RuleTypeError(f"a string compares only with an enum field, not with {right.ty}", e.span)
            return ir.Binary(BOOL, op, self.enum_const(right, e.left), right)
        left, right = self.lower(e.left, scope), self.lower(e.right, scope)
        if op in ("and", "or"):
            self.expect_bool(left, e.left.span, f"`{op}`")
            self.expect_bool(right, e.right.span, f"`{op}`")
            return ir.Binary(BOOL, op, left, right)
        if op in ("eq", "ne") and not isinstance(left.ty, ir.FloatT):
            if left.ty != right.ty:
                raise RuleTypeError(f"cannot compare {left.ty} with {right.ty}", e.span)
            return ir.Binary(BOOL, op, left, right)
        lt = self.expect_float(left, e.left.span, f"`{_SYMBOL[op]}`")
        rt = self.expect_float(right, e.right.span, f"`{_SYMBOL[op]}`")
        if op in ("lt", "le", "gt", "ge", "eq", "ne"):
            self.unify_dims(lt.dim, rt.dim, e.span, "cannot compare")
            return ir.Binary(BOOL, op, left, right)
        if op in ("add", "sub"):
            verb = "cannot add" if op == "add" else "cannot subtract"
            return ir.Binary(F(self.unify_dims(lt.dim, rt.dim, e.span, verb)), op, left, right)
        if op in ("mul", "div"):
            if lt.dim is None or rt.dim is None:
                dim = None
            else:
                dim = lt.dim * rt.dim if op == "mul" else lt.dim / rt.dim
            return ir.Binary(F(dim), op, left, right)
        # pow
        exponent = _constant_value(e.right)
        if rt.dim is not None and not rt.dim.dimensionless:
            raise UnitError(f"an exponent must be dimensionless, got [{rt.dim}]", e.right.span)
        if lt.dim is None or lt.dim.dimensionless:
            return ir.Binary(F(lt.dim), op, left, right)
        if exponent is None:
            raise UnitError(
                f"a quantity with dimension [{lt.dim}] can only be raised to a constant power", e.right.span
            )
        return ir.Binary(F(lt.dim ** Fraction(exponent).limit_denominator(1000)), op, left, right)

    def lower_ifexpr(self, e: syntax.IfExpr, scope: _Scope) -> ir.Node:
        cases = []
        values = []
        for cond, value in e.branches:
            c = self.lower(cond, scope)
            self.expect_bool(c, cond.span, "`if`")
            v = self.lower(value, scope)
            cases.append((c, v))
            values.append((v, value.span))
        other = self.lower(e.otherwise, scope)
        values.append((other, e.otherwise.span))
        ty = values[0][0].ty
        for v, span in values[1:]:
            ty = self.join_types(ty, v.ty, span)
        return ir.Piecewise(ty, tuple(cases), other)

    def join_types(self, a: ir.Type, b: ir.Type, span: Span) -> ir.Type:
        if isinstance(a, ir.FloatT) and isinstance(b, ir.FloatT):
            return F(self.unify_dims(a.dim, b.dim, span, "the branches have"))
        if a == b:
            return a
        raise RuleTypeError(f"the branches of this `if` have different types: {a} and {b}", span)

    def lower_call(self, e: syntax.Call, scope: _Scope) -> ir.Node:
        fn, args = e.fn, e.args
        if fn in self.object_defs:
            d = self.object_defs[fn]
            if len(args) != 1 or not isinstance(args[0], syntax.Name) or args[0].id not in scope.vars:
                raise RuleTypeError(
                    f"`{fn}` takes one object, bound by an aggregate: e.g. `sum({fn}(o) for o in O)`", e.span
                )
            if fn in self.in_progress:
                cycle = " -> ".join([*self.in_progress[self.in_progress.index(fn):], fn])
                raise RuleNameError(f"definitions refer to each other in a cycle: {cycle}", e.span)
            # The body depends only on which object it gets and how deep it sits: lowered once per
            # pair, so `def f2(o) = f1(o) + f1(o)` chained 40 times shares f1's tree, not 2^40 copies.
            key = (fn, scope.vars[args[0].id], scope.depth, self.lemma_mode)
            assert d.param is not None  # object_defs holds only the definitions that take an object
            if key not in self.lowered_calls:
                self.in_progress.append(fn)
                self.lowered_calls[key] = self.lower(d.body, _Scope({d.param: scope.vars[args[0].id]}, scope.depth))
                self.in_progress.pop()
            return self.lowered_calls[key]
        if fn == "next" and self.lemma_mode and fn not in self.object_defs:
            if len(args) != 1:
                raise RuleTypeError("`next` takes one expression: its value at the next state", e.span)
            try:
                inner = self.lower(args[0], scope)
                step_field = next((n for n in ir.walk(inner) if isinstance(n, ir.EgoField | ir.ObjField)
                                   and n.name in ir.STEP_QUANTITIES), None)
                if step_field is not None:  # the step's own quantities have no value "at the next state"
                    raise ValueError(f"next(...) of `{step_field.name}`: acc and travel belong to the step "
                                     "from x_t to x_t+dt, not to a state; write it without next")
                return ir.to_next(inner)
            except ValueError as err:
                raise RuleTypeError(str(err), e.span) from None
        if fn in TEMPORAL_CALLS and fn not in self.state_defs and fn not in self.params:
            return self.lower_temporal_call(e, scope)
        if fn in self.state_defs or fn in self.params:
            raise RuleTypeError(f"`{fn}` is a value, not a function; write `{fn}` without arguments", e.span)
        if fn in ("count", "empty"):
            if len(args) != 1 or not isinstance(args[0], syntax.Name):
                raise RuleTypeError(f"`{fn}` takes a set, as in `{fn}(O)`", e.span)
            unique = f"o{scope.depth + 1}"
            conds = self.set_conditions(args[0].id, unique, args[0].span, scope.depth + 1)
            if fn == "count":
                return ir.Aggregate(F(DIMENSIONLESS), "count", unique, args[0].id, conds, ir.Const(BOOL, True),
                                    "o", len(conds))
            anyone = ir.Aggregate(BOOL, "any", unique, args[0].id, conds, ir.Const(BOOL, True), "o", len(conds))
            return ir.Unary(BOOL, "not", anyone)
        if fn not in BUILTIN_FUNCTIONS and fn not in AGGREGATES:
            candidates = [*BUILTIN_FUNCTIONS, *self.object_defs, "sum", "all", "any"]
            raise RuleNameError(f"unknown function `{fn}`{did_you_mean(fn, candidates)}", e.span)
        if fn in ("sum", "all", "any"):
            raise RuleTypeError(f"`{fn}` aggregates over a set: `{fn}(EXPR for o in SET)`", e.span)
        expected = BUILTIN_FUNCTIONS[fn]
        if expected is None and len(args) < 2:
            raise RuleTypeError(
                f"`{fn}` takes two or more numbers, or aggregates: `{fn}(EXPR for o in SET)`", e.span
            )
        if expected is not None and len(args) != expected:
            raise RuleTypeError(f"`{fn}` takes {expected} argument(s), got {len(args)}", e.span)
        nodes = [self.lower(a, scope) for a in args]
        dims = [self.expect_float(n, a.span, f"`{fn}`").dim for n, a in zip(nodes, args)]
        if fn == "sqrt":
            return ir.Call(F(None if dims[0] is None else dims[0] ** Fraction(1, 2)), fn, tuple(nodes))
        dim = dims[0]
        for arg_dim, a in zip(dims[1:], args[1:]):
            dim = self.unify_dims(dim, arg_dim, a.span, f"the arguments of `{fn}` have")
        return ir.Call(F(dim), fn, tuple(nodes))

    def lower_aggregate(self, e: syntax.Aggregate, scope: _Scope) -> ir.Node:
        if e.op not in AGGREGATES or e.op == "empty":
            raise RuleNameError(
                f"`{e.op}` is not an aggregate{did_you_mean(e.op, AGGREGATES)}; use one of "
                "sum, min, max, all, any, count",
                e.span,
            )
        if e.var in self.params or e.var in self.state_defs or e.var in self.sets or e.var == "ego":
            raise RuleNameError(f"`{e.var}` already names something else; pick another object variable", e.span)
        unique = f"o{scope.depth + 1}"
        inner = scope.bind(e.var, unique)
        conds = self.set_conditions(e.set_name, unique, e.span, inner.depth)
        set_conds = len(conds)
        if e.cond is not None:
            c = self.lower(e.cond, inner)
            self.expect_bool(c, e.cond.span, "the `if` filter")
            conds = (*conds, c)
        body = self.lower(e.body, inner)
        if e.op in ("all", "any", "count"):
            self.expect_bool(body, e.body.span, f"`{e.op}`")
            ty = BOOL if e.op != "count" else F(DIMENSIONLESS)
        else:
            ty = self.expect_float(body, e.body.span, f"`{e.op}`")
        return ir.Aggregate(ty, e.op, unique, e.set_name, conds, body, e.var, set_conds)

    # ------------------------------------------------------------ temporal operators (docs/language.md "Time")
    def lower_temporal_call(self, e: syntax.Call, scope: _Scope) -> ir.Node:
        """`prev(x)`, `prev(x, initial)`, `prev(phi)`, `next(phi)`, `once(phi)`, `historically(phi)`
        (over the whole past), `robustness(phi)`."""
        fn, args = e.fn, e.args
        arity = (1, 2) if fn == "prev" else (1,)
        if len(args) not in arity:
            raise RuleTypeError(f"`{fn}` takes {' or '.join(map(str, arity))} argument(s), got {len(args)}", e.span)
        operand = self.lower(args[0], scope)
        if self.lemma_mode and fn == "prev" and any(
                isinstance(n, ir.EgoField | ir.ObjField | ir.DefRef) and n.name.startswith(ir.NEXT)
                for n in ir.walk(operand)):
            # prev(next(x)) is next(x) one state earlier, except at the first state, where it holds next(x):
            # the checker's step program has no node for that; next(prev(x)) is x, prev(x) is prev(x)
            raise RuleTypeError("`prev(next(...))` in a lemma: write the state you mean (next(prev(x)) is x at "
                                "x_t; prev(x) is x at the state before x_t)", e.span)
        if fn == "robustness":
            self.expect_bool(operand, args[0].span, "`robustness`")
            dim = self.robustness_dim(operand, args[0].span)
            return ir.Robustness(F(dim), operand)
        self.follows_one_object(operand, scope, e.span, fn)
        zero = ir.Const(F(None), 0.0)
        if fn == "prev" and not isinstance(operand.ty, ir.BoolT):
            if isinstance(operand.ty, ir.EnumT) and len(args) == 2:
                raise RuleTypeError("`prev` of an enum takes no initial value (it holds the first state's)",
                                    args[1].span)
            if len(args) == 1:
                return ir.PrevValue(operand.ty, operand, zero, True)
            ty = self.expect_float(operand, args[0].span, "`prev`")
            initial = self.lower(args[1], scope)
            it = self.expect_float(initial, args[1].span, "the initial value of `prev`")
            self.unify_dims(ty.dim, it.dim, args[1].span, "`prev`'s value and its initial value have")
            if not isinstance(initial, ir.Const | ir.Param):
                raise RuleTypeError("the initial value of `prev` must be a number or a parameter (the value "
                                    "before the first state)", args[1].span)
            return ir.PrevValue(F(self.unify_dims(ty.dim, it.dim, args[1].span, "")), operand, initial, False)
        self.expect_bool(operand, args[0].span, f"`{fn}`" if fn != "prev" else "`prev` of a condition")
        if len(args) == 2:
            raise RuleTypeError("`prev` of a condition takes no initial value (it is true at the first state: "
                                "no previous state is no violation)", args[1].span)
        if fn in ("prev", "next"):
            return ir.Temporal(BOOL, fn, (operand,), zero, zero)
        return ir.Temporal(BOOL, fn, (operand,), zero, ir.Const(F(None), math.inf))

    def lower_windowed(self, e: syntax.Windowed, scope: _Scope) -> ir.Node:
        if e.op not in WINDOWED_OPS:
            raise RuleNameError(f"`{e.op}[...]` is not a temporal operator{did_you_mean(e.op, WINDOWED_OPS)}; "
                                f"use one of {', '.join(WINDOWED_OPS)}", e.span)
        operand = self.lower(e.operand, scope)
        self.expect_bool(operand, e.operand.span, f"`{e.op}`")
        self.follows_one_object(operand, scope, e.span, e.op)
        lo, hi = self.interval(e.interval, scope, future=e.op in ("eventually", "always"), what=f"`{e.op}`")
        return ir.Temporal(BOOL, e.op, (operand,), lo, hi)

    def lower_temporalbinary(self, e: syntax.TemporalBinary, scope: _Scope) -> ir.Node:
        left, right = self.lower(e.left, scope), self.lower(e.right, scope)
        self.expect_bool(left, e.left.span, f"`{e.op}`")
        self.expect_bool(right, e.right.span, f"`{e.op}`")
        both = ir.Binary(BOOL, "and", left, right)  # only for the check of the objects both sides read
        self.follows_one_object(both, scope, e.span, e.op)
        future = e.op == "until"
        if e.interval is None:
            if future:
                raise RuleTypeError("`until` needs a bounded interval, as in `p until[0, 2 [s]] q`: an unbounded "
                                    "future is never decided by an online monitor", e.span)
            lo: ir.Node = ir.Const(F(None), 0.0)
            hi: ir.Node = ir.Const(F(None), math.inf)
        else:
            lo, hi = self.interval(e.interval, scope, future, f"`{e.op}`")
        return ir.Temporal(BOOL, e.op, (left, right), lo, hi)

    def lower_windowaggregate(self, e: syntax.WindowAggregate, scope: _Scope) -> ir.Node:
        if e.op not in ir.WINDOW_OPS:
            raise RuleNameError(f"`{e.op}(... over {e.direction} ...)` is not a window aggregate; use one of "
                                f"{', '.join(ir.WINDOW_OPS)}", e.span)
        operand = self.lower(e.body, scope)
        ty = self.expect_float(operand, e.body.span, f"`{e.op}` over a window")
        self.follows_one_object(operand, scope, e.span, e.op)
        future = e.direction == "next"
        lo, hi = self.interval(e.interval, scope, future, f"`{e.op}(... over {e.direction} ...)`")
        return ir.WindowAggregate(ty, e.op, operand, lo, hi, future)

    def lower_interval(self, e: syntax.Interval, scope: _Scope) -> ir.Node:
        raise RuleTypeError("an interval `[a, b]` belongs to a temporal operator, as in `once[0, 3 [s]](phi)`",
                            e.span)

    def interval(self, e: syntax.Interval, scope: _Scope, future: bool, what: str) -> tuple[ir.Node, ir.Node]:
        """The bounds of `[lo, hi]`: durations (dimension time, or 0 / inf), constants or parameters, with
        0 <= lo <= hi and (future) hi finite. Values are the parameters' defaults here; the backends
        check them again with the parameters they run with."""
        bounds, values = [], []
        for side, bound in (("start", e.lo), ("end", e.hi)):
            node = self.lower(bound, scope)
            ty = self.expect_float(node, bound.span, f"the {side} of {what}'s interval")
            if ty.dim is not None and ty.dim != TIME:
                raise UnitError(f"the {side} of {what}'s interval must be a duration [s], got [{ty.dim}]"
                                + (" (write `3 [s]`, not `3`)" if ty.dim.dimensionless else ""), bound.span)
            if isinstance(node, ir.Const):
                value = float(node.value)
            elif isinstance(node, ir.Param):
                value = float(self.param_default(node.name))
            else:
                raise RuleTypeError(f"the {side} of {what}'s interval must be a duration or a parameter, not an "
                                    "expression of the state", bound.span)
            if value < 0 or math.isnan(value):
                raise RuleTypeError(f"the {side} of {what}'s interval is {value:g} s: a window looks back or "
                                    "ahead by a non-negative duration", bound.span)
            bounds.append(node)
            values.append(value)
        if values[0] > values[1]:
            raise RuleTypeError(f"{what}'s interval [{values[0]:g} s, {values[1]:g} s] is empty (start > end)",
                                e.span)
        if math.isinf(values[0]):
            raise RuleTypeError(f"{what}'s interval starts at inf", e.lo.span)
        if future and math.isinf(values[1]):
            raise RuleTypeError(f"{what} over an unbounded future [{values[0]:g} s, inf]: a future window must "
                                "be bounded (an online monitor could never decide it)", e.hi.span)
        return bounds[0], bounds[1]

    def param_default(self, name: str) -> float:
        p = self.params[name]
        scale = resolve_unit(p.unit)[0] if p.unit is not None else 1.0
        return p.default * scale

    def follows_one_object(self, operand: ir.Node, scope: _Scope, span: Span, fn: str) -> None:
        """A temporal operator follows at most one bound object through time (by `obj.id`)."""
        free = sorted(ir.free_object_vars(operand))
        if len(free) > 1:
            written = {unique: name for name, unique in scope.vars.items()}
            names = ", ".join(f"`{written.get(v, v)}`" for v in free)
            raise RuleTypeError(f"`{fn}` reads the objects {names}: a temporal operator follows one object "
                                "through time (by `obj.id`); compute the pair's condition per object first",
                                span)

    def robustness_dim(self, phi: ir.Node, span: Span) -> Dim:
        """The dimension of robustness(phi): that of its comparisons, which must all agree."""
        dim: Dim | None = None
        stack = [phi]
        while stack:
            n = stack.pop()
            if isinstance(n, ir.Binary) and n.op in ("and", "or"):
                stack.extend((n.left, n.right))
            elif isinstance(n, ir.Unary) and n.op == "not":
                stack.append(n.operand)
            elif isinstance(n, ir.Temporal):
                stack.extend(n.args)
            elif isinstance(n, ir.Binary) and n.op in ("lt", "le", "gt", "ge"):
                for side in (n.left, n.right):
                    d = side.ty.dim if isinstance(side.ty, ir.FloatT) else None
                    dim = self.unify_dims(dim, d, span, "robustness(...) compares quantities with dimensions")
            else:
                what = f"`{_SYMBOL[n.op]}`" if isinstance(n, ir.Binary) and n.op in _SYMBOL else (
                    "a condition that is not a comparison")
                raise RuleTypeError(f"robustness(...) is defined for comparisons `<`, `<=`, `>`, `>=` combined by "
                                    f"and/or/not and temporal operators; {what} has no signed distance", span)
        return DIMENSIONLESS if dim is None else dim

    # ------------------------------------------------------------ declarations
    def program(self) -> ir.Program:
        params = []
        for p in self.params.values():
            scale = resolve_unit(p.unit)[0] if p.unit else 1.0
            constraint = None
            if p.constraint is not None:
                constraint = self.lower(p.constraint, _Scope({}))
                self.expect_bool(constraint, p.constraint.span, "a parameter constraint")
                for node in ir.walk(constraint):
                    if not isinstance(node, ir.Const | ir.Param | ir.Unary | ir.Binary | ir.Call):
                        raise RuleTypeError(
                            "a parameter constraint can refer only to parameters and numbers", p.constraint.span
                        )
            params.append(
                ir.ParamInfo(p.name, p.default * scale, self.param_dim(p.name), p.doc, _unit_text(p.unit),
                             constraint, p.span)
            )
        ego = tuple(self.field_info(f) for f in self.ego.values())
        objects = tuple(self.field_info(f) for f in self.objects.values())
        for name, d in self.state_defs.items():
            self.lower_def(name, d.span)
        for name, d in self.object_defs.items():  # check bodies once even if never called
            if (name, "o1", 1, False) not in self.lowered_calls:
                assert d.param is not None  # object_defs holds only the definitions that take an object
                self.in_progress.append(name)
                self.lowered_calls[(name, "o1", 1, False)] = self.lower(d.body, _Scope({d.param: "o1"}, 1))
                self.in_progress.pop()
        for name in self.sets:
            self.set_conditions(name, "o1", self.sets[name].span, 1)
        rules = []
        for r in self.rules.values():
            body = self.lower(r.body, _Scope({}))
            self.expect_float(body, r.body.span, f"rule `{r.name}`")
            rules.append(ir.RuleIR(r.name, r.doc, r.over, body, r.span, r.unproved))
        controllers = []
        for c in self.controllers.values():
            body = self.lower(c.body, _Scope({}))
            t = self.expect_float(body, c.body.span, f"controller `{c.name}`")
            self.unify_dims(t.dim, ACCELERATION, c.body.span, "a controller commands an acceleration; got")
            controllers.append(ir.ControllerIR(c.name, c.doc, body, c.span))
        lemmas = self.lemmas(controllers)
        return ir.Program(
            tuple(params), ego, objects, tuple((n, self.lowered_defs[n]) for n in self.def_order),
            tuple(rules), tuple(controllers), self.priority(), self.source, lemmas,
        )

    def lemmas(self, controllers: list[ir.ControllerIR]) -> tuple[ir.LemmaIR, ...]:
        out: list[ir.LemmaIR] = []
        self.lemma_mode = True
        for d in self.lemma_decls:
            for name, span in d.cites:
                if name not in [x.name for x in out]:
                    raise RuleNameError(
                        f"a lemma can cite only earlier lemmas; `{name}` is not one"
                        f"{did_you_mean(name, [x.name for x in out])}", span)
            using = d.using
            if using is None:  # the first controller declared (the rule file's, when a proof file adds more)
                if not controllers:
                    raise RuleNameError(f"{d.kind} `{d.name}` needs a controller; none is declared", d.span)
                using = controllers[0].name
            elif using not in self.controllers:
                raise RuleNameError(f"unknown controller `{using}`{did_you_mean(using, self.controllers)}", d.span)
            scope, member = _Scope({}), ()
            if d.for_var is not None:
                assert d.for_set is not None  # the grammar's `for o in SET` gives both or neither
                member = self.set_conditions(d.for_set, "o1", d.span, 1)
                scope = _Scope({d.for_var: "o1"}, 1)
            assumptions = []
            for i, (label, expr) in enumerate(d.assumptions):
                node = self.lower(expr, scope)
                self.expect_bool(node, expr.span, "an assumption")
                assumptions.append((label or f"a{i + 1}", node))
            show = init = None
            if d.show is not None:
                show = self.lower(d.show, scope)
                self.expect_bool(show, d.show.span, "`show`")
            if d.init is not None:
                init = self.lower(d.init, scope)
                self.expect_bool(init, d.init.span, "`init`")
            if d.kind == "lemma" and show is None:
                raise RuleTypeError(f"lemma `{d.name}` has no `show`", d.span)
            if d.kind == "invariant" and (show is None or init is None):
                raise RuleTypeError(f"invariant `{d.name}` needs `init` (about x_0) and `show` (the invariant)",
                                    d.span)
            for name in self.rules:  # every invariant's last step speaks of every rule
                self.rule_ref(name)
            self.controller_ref(using)
            out.append(ir.LemmaIR(d.kind, d.name, d.doc, d.expect or ("proved", ()), d.for_var, d.for_set, member,
                                  tuple(n for n, _ in d.cites), tuple(assumptions), show, init, using, d.span,
                                  tuple(s for _, s in d.cites)))
        self.lemma_mode = False
        return tuple(out)

    def _root_rulebook(self) -> syntax.RulebookDecl:
        """The program's rulebook: the root file's, else the only one its includes declare."""
        if len(self.rulebooks) == 1:
            return self.rulebooks[0]
        root = [r for r in self.rulebooks if r.span.file == self.source]
        if not root:
            raise PriorityError(
                "the included files declare several rulebooks ("
                + ", ".join(f"`{r.name}` at {r.span}" for r in self.rulebooks)
                + f"); declare the one to use in {self.source}",
                self.rulebooks[-1].span,
            )
        return root[0]

    def priority(self) -> ir.Priority:
        if not self.rulebooks:
            return ir.Priority(None, {r: frozenset() for r in self.rules}, ())
        rb = self._root_rulebook()
        edges: dict[str, set[str]] = {r: set() for r in self.rules}  # rule -> rules directly above it
        spans: dict[str, Span] = {}
        levels = []
        chains = tuple(tuple(tuple(n for n, _ in group) for group in chain) for chain in rb.chains)
        for chain in rb.chains:
            for group in chain:
                for name, span in group:
                    if name not in self.rules:
                        raise PriorityError(
                            f"the rulebook names `{name}`, which is not a rule{did_you_mean(name, self.rules)}",
                            span,
                        )
                    spans.setdefault(name, span)
                levels.append(tuple(n for n, _ in group))
            for higher, lower in zip(chain, chain[1:]):
                for lo, _ in lower:
                    edges[lo].update(h for h, _ in higher)
        left_out = [r for r in self.rules if r not in spans]
        if left_out:  # it would be incomparable with every rule: silently, the comparison would ignore it
            raise PriorityError(
                f"the rulebook{'' if rb.name is None else f' `{rb.name}`'} leaves out rule(s) "
                + ", ".join(f"`{r}`" for r in left_out)
                + "; rank every rule (a group `a, b` puts rules on one level)", rb.span)
        above: dict[str, frozenset[str]] = {}
        for r in self.rules:
            seen: set[str] = set()
            stack = list(edges[r])
            while stack:
                x = stack.pop()
                if x not in seen:
                    seen.add(x)
                    stack.extend(edges[x])
            if r in seen:
                raise PriorityError(f"priority cycle: `{r}` ends up above itself", spans.get(r, rb.span))
            above[r] = frozenset(seen)
        return ir.Priority(rb.name, above, tuple(levels), chains)


_SYMBOL = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "^", "lt": "<", "le": "<=", "gt": ">",
           "ge": ">=", "eq": "==", "ne": "!="}


def _constant_value(e: syntax.Expr) -> float | None:
    if isinstance(e, syntax.Number) and e.unit is None:
        return e.value
    if isinstance(e, syntax.Unary) and e.op == "neg":
        v = _constant_value(e.operand)
        return None if v is None else -v
    if isinstance(e, syntax.Binary) and e.op == "div":
        a, b = _constant_value(e.left), _constant_value(e.right)
        return None if a is None or b in (None, 0) else a / b
    return None


def check_program(decls: list[syntax.Decl], source: str) -> ir.Program:
    """Type-check declarations and lower them to IR; raises a positioned RulebookError on any problem."""
    return _Checker(decls, source).program()
