"""Hypothesis strategies for random well-typed rule files over random schemas (the agreement tests).

A program has a random schema (ego and object fields of several units, km/h and km among them, a
bool and an enum), parameters with constraints, sets with filters (one defined on another), per-object
functions, state definitions, rules and controllers built from every operator, `if`/`elif`,
aggregates with filters, nested aggregates and per-object calls. Every value is made dimensionless
by dividing by its declared unit (`ego.v / 1 [km/h]`), so any two can be combined; comparisons with
a unit (`o.d > 2 [km]`) are drawn too. Rules are wrapped so that they score >= 0 where they are
finite (`max(0, e)`, `abs(e)`); controllers carry the raw expression (`e * 1 [m/s^2]`), so negative,
infinite and NaN values are compared as well.

Example counts come from a hypothesis profile: the suite's (tests/profiles.py: `dev`, or `ci` where CI is
set) at ten times its per-test count, unless `RULEBOOK_PROGRAMS=dev|ci|full` chooses one for these alone.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from tests import profiles

FLOAT_UNITS = ("m", "m/s", "s", "1", "km/h", "km", "m/s^2", "min")
# examples per agreement test: ten times the suite's per-test count (the array backends' test alone runs
# 1,000 programs under `ci`, 100 under `dev`, 10,000 under `full`)
PROGRAMS_PER_EXAMPLE = 10
_common = dict(deadline=None, suppress_health_check=list(HealthCheck), print_blob=True)
# `ci` draws a fixed sample (derandomized), so a CI run is reproducible; dev and full explore anew each
# run. Known open difference they can find: the functions min/max of 0.0 and -0.0 break the tie differently in the
# reference (first), numpy (second) and torch, which shows through 1/min(0, -0) (docs/language.md).
for _name, _count in profiles.EXAMPLES.items():
    settings.register_profile(f"programs-{_name}", max_examples=PROGRAMS_PER_EXAMPLE * _count,
                              derandomize=_name == "ci", **_common)
PROFILE = os.environ.get("RULEBOOK_PROGRAMS") or profiles.PROFILE
if PROFILE not in profiles.EXAMPLES:
    raise ValueError(f"RULEBOOK_PROGRAMS must be one of {', '.join(profiles.EXAMPLES)}, got {PROFILE!r}")


def program_settings(share: float = 1.0) -> settings:
    """The profile's settings with `share` of its examples (the slow symbolic backends take fewer)."""
    base = settings.get_profile(f"programs-{PROFILE}")
    return settings(base, max_examples=max(1, int(base.max_examples * share)))


@dataclass
class _Ctx:
    """What an expression may name at a point: fields, parameters, definitions, sets, bound objects."""

    ego_floats: list[tuple[str, str]]
    ego_bools: list[str]
    obj_floats: list[tuple[str, str]]
    obj_bools: list[str]
    enum_members: tuple[str, ...]
    params: list[tuple[str, str]]
    state_defs: list[str]
    object_defs: list[str]
    sets: list[str]
    bound: tuple[str, ...] = ()
    fresh: int = 0
    temporal: bool = False  # draw temporal operators too (rule_files(temporal=True))

    def bind(self, var: str) -> _Ctx:
        return _Ctx(**{**self.__dict__, "bound": (*self.bound, var)})


NUMBERS = st.sampled_from(["0", "1", "2", "0.5", "3", "10", "0.25", "7"])


# Intervals on the grid of a world sampled every 0.5 s (tests/rulebook/test_temporal_language.py), one off
# the grid, and a parameter-free unbounded past (`once(phi)`).
PAST_INTERVALS = ["[0, 0]", "[0, 1 [s]]", "[0.5 [s], 1.5 [s]]", "[0.2 [s], 1.1 [s]]", "[1 [s], inf]", "[0, 2 [s]]"]
FUTURE_INTERVALS = ["[0, 0]", "[0, 1 [s]]", "[0.5 [s], 1.5 [s]]", "[0.2 [s], 1.1 [s]]", "[0, 2 [s]]"]


def _one_object(ctx: _Ctx, draw) -> _Ctx:
    """The context of a temporal operand: it may read one bound object (followed by `obj.id`), not two."""
    if not ctx.bound:
        return ctx
    keep = draw(st.sampled_from([(), (ctx.bound[-1],)]))
    return _Ctx(**{**ctx.__dict__, "bound": keep})


def _temporal_num(draw, ctx: _Ctx, depth: int) -> str:
    inner = _one_object(ctx, draw)
    kind = draw(st.sampled_from(["prev", "prev_init", "window", "robustness"]))
    if kind == "prev":
        return f"prev({_num(draw, inner, depth)})"
    if kind == "prev_init":
        return f"prev({_num(draw, inner, depth)}, {draw(NUMBERS)})"
    if kind == "window":
        direction = draw(st.sampled_from(["last", "next"]))
        interval = draw(st.sampled_from(PAST_INTERVALS if direction == "last" else FUTURE_INTERVALS))
        window = interval if draw(st.booleans()) or interval == "[0, 0]" else interval.split(",")[1][:-1].strip()
        if window in ("0]", "inf"):
            window = interval
        op = draw(st.sampled_from(["max", "min", "sum"]))
        return f"{op}({_num(draw, inner, depth)} over {direction} {window})"
    return f"robustness({_robust(draw, inner, depth)})"


def _robust(draw, ctx: _Ctx, depth: int) -> str:
    """A condition robustness(...) accepts: comparisons < <= > >=, and/or/not, temporal operators."""
    kind = draw(st.sampled_from(["cmp", "cmp", *(["and", "or", "not", "temporal"] if depth > 0 else [])]))
    sub = max(depth - 1, 0)
    if kind == "cmp":
        op = draw(st.sampled_from(["<", "<=", ">", ">="]))
        return f"({_num(draw, ctx, sub)} {op} {_num(draw, ctx, sub)})"
    if kind in ("and", "or"):
        return f"({_robust(draw, ctx, sub)} {kind} {_robust(draw, ctx, sub)})"
    if kind == "not":
        return f"(not {_robust(draw, ctx, sub)})"
    return _temporal_bool(draw, ctx, sub, operand=_robust)


def _temporal_bool(draw, ctx: _Ctx, depth: int, operand=None) -> str:
    operand = operand or _bool
    inner = _one_object(ctx, draw)
    op = draw(st.sampled_from(["prev", "next", "once", "once_all", "historically", "eventually", "always",
                               "since", "until", "since_all"]))
    if op in ("prev", "next"):
        return f"{op}({operand(draw, inner, depth)})"
    if op == "once_all":
        return f"once({operand(draw, inner, depth)})"
    if op == "since_all":
        return f"({operand(draw, inner, depth)} since {operand(draw, inner, depth)})"
    intervals = PAST_INTERVALS if op in ("once", "historically", "since") else FUTURE_INTERVALS
    interval = draw(st.sampled_from(intervals))
    if op in ("since", "until"):
        return f"({operand(draw, inner, depth)} {op}{interval} {operand(draw, inner, depth)})"
    return f"{op}{interval}({operand(draw, inner, depth)})"


def _num(draw, ctx: _Ctx, depth: int) -> str:
    """A dimensionless number expression."""
    if ctx.temporal and depth > 0 and draw(st.integers(0, 4)) == 0:
        return _temporal_num(draw, ctx, depth - 1)
    leaf = depth <= 0 or draw(st.integers(0, 3)) == 0
    if leaf:
        options = ["number", "ego"]
        if ctx.params:
            options.append("param")
        if ctx.state_defs:
            options.append("def")
        if ctx.bound:
            options += ["obj", "obj"]
            if ctx.object_defs:
                options.append("call")
        kind = draw(st.sampled_from(options))
        if kind == "number":
            return draw(NUMBERS)
        if kind == "ego":
            name, unit = draw(st.sampled_from(ctx.ego_floats))
            return f"(ego.{name} / 1 [{unit}])"
        if kind == "param":
            name, unit = draw(st.sampled_from(ctx.params))
            return f"({name} / 1 [{unit}])"
        if kind == "def":
            return draw(st.sampled_from(ctx.state_defs))
        var = draw(st.sampled_from(ctx.bound))
        if kind == "call":
            return f"{draw(st.sampled_from(ctx.object_defs))}({var})"
        name, unit = draw(st.sampled_from(ctx.obj_floats))
        return f"({var}.{name} / 1 [{unit}])"
    kind = draw(st.sampled_from(["add", "sub", "mul", "div", "pow", "neg", "min", "max", "abs", "sqrt", "clip",
                                 "if", "agg", "agg", "count"]))
    sub = depth - 1
    if kind in ("add", "sub", "mul", "div"):
        op = {"add": "+", "sub": "-", "mul": "*", "div": "/"}[kind]
        return f"({_num(draw, ctx, sub)} {op} {_num(draw, ctx, sub)})"
    if kind == "pow":
        exponent = draw(st.sampled_from(["2", "3", "0.5", "-1", "2 ^ 1", "1.5"]))
        return f"({_num(draw, ctx, sub)} ^ {exponent})"
    if kind == "neg":
        return f"(-{_num(draw, ctx, sub)})"
    if kind in ("min", "max"):
        k = draw(st.integers(2, 3))
        return f"{kind}({', '.join(_num(draw, ctx, sub) for _ in range(k))})"
    if kind in ("abs", "sqrt"):
        return f"{kind}({_num(draw, ctx, sub)})"
    if kind == "clip":
        hi = draw(st.sampled_from(["inf", "5", _num(draw, ctx, 0)]))
        return f"clip({_num(draw, ctx, sub)}, {_num(draw, ctx, 0)}, {hi})"
    if kind == "if":
        n = draw(st.integers(1, 2))
        parts = [f"if {_bool(draw, ctx, sub)} then {_num(draw, ctx, sub)}"]
        parts += [f"elif {_bool(draw, ctx, sub)} then {_num(draw, ctx, sub)}" for _ in range(n - 1)]
        return f"({' '.join(parts)} else {_num(draw, ctx, sub)})"
    if kind == "count":
        if draw(st.booleans()):
            return f"count({draw(st.sampled_from(ctx.sets))})"
        var, inner = _binder(draw, ctx)
        return f"count({_bool(draw, inner, sub)} for {var} in {draw(st.sampled_from(ctx.sets))})"
    op = draw(st.sampled_from(["sum", "min", "max"]))
    var, inner = _binder(draw, ctx)
    cond = f" if {_bool(draw, inner, sub)}" if draw(st.booleans()) else ""
    return f"{op}({_num(draw, inner, sub)} for {var} in {draw(st.sampled_from(ctx.sets))}{cond})"


def _binder(draw, ctx: _Ctx) -> tuple[str, _Ctx]:
    """A new object variable (sometimes shadowing an enclosing one, which the language allows)."""
    if ctx.bound and draw(st.integers(0, 5)) == 0:
        var = draw(st.sampled_from(ctx.bound))
        return var, _Ctx(**{**ctx.__dict__, "bound": tuple(v for v in ctx.bound if v != var) + (var,)})
    var = ["o", "p", "q", "w"][len(ctx.bound) % 4] if len(ctx.bound) < 4 else f"x{len(ctx.bound)}"
    return var, ctx.bind(var)


def _bool(draw, ctx: _Ctx, depth: int) -> str:
    if ctx.temporal and depth > 0 and draw(st.integers(0, 3)) == 0:
        return _temporal_bool(draw, ctx, depth - 1)
    options = ["cmp", "cmp"]
    if ctx.ego_bools:
        options.append("ego")
    if ctx.bound:
        options += ["obj", "enum", "unit_cmp"]
    if depth > 0:
        options += ["and", "or", "not", "all", "any", "empty"]
    kind = draw(st.sampled_from(options))
    sub = depth - 1
    if kind == "cmp":
        op = draw(st.sampled_from(["<", "<=", ">", ">=", "==", "!="]))
        return f"({_num(draw, ctx, max(sub, 0))} {op} {_num(draw, ctx, max(sub, 0))})"
    if kind == "ego":
        return f"ego.{draw(st.sampled_from(ctx.ego_bools))}"
    var = draw(st.sampled_from(ctx.bound)) if ctx.bound else None
    if kind == "obj":
        return f"{var}.{draw(st.sampled_from(ctx.obj_bools))}"
    if kind == "enum":
        op = draw(st.sampled_from(["==", "!="]))
        return f'({var}.kind {op} "{draw(st.sampled_from(ctx.enum_members))}")'
    if kind == "unit_cmp":
        name, unit = draw(st.sampled_from(ctx.obj_floats))
        return f"({var}.{name} > {draw(NUMBERS)} [{unit}])"
    if kind in ("and", "or"):
        return f"({_bool(draw, ctx, sub)} {kind} {_bool(draw, ctx, sub)})"
    if kind == "not":
        return f"(not {_bool(draw, ctx, sub)})"
    if kind == "empty":
        return f"empty({draw(st.sampled_from(ctx.sets))})"
    var, inner = _binder(draw, ctx)
    return f"{kind}({_bool(draw, inner, sub)} for {var} in {draw(st.sampled_from(ctx.sets))})"


@st.composite
def rule_files(draw, max_depth: int = 3, temporal: bool = False) -> str:
    """The text of a random well-typed rule file; `temporal`: with temporal operators (docs/language.md
    "Time") in rules, controllers and per-object functions, each reading at most one bound object."""
    n_ego = draw(st.integers(1, 3))
    n_obj = draw(st.integers(1, 3))
    ego_floats = [(f"e{i}", draw(st.sampled_from(FLOAT_UNITS))) for i in range(n_ego)]
    obj_floats = [(f"f{i}", draw(st.sampled_from(FLOAT_UNITS))) for i in range(n_obj)]
    members = tuple(f"k{i}" for i in range(draw(st.integers(1, 3))))
    lines = ["world {",
             "  ego { " + "  ".join(f"{n}: float {u}" for n, u in ego_floats) + "  flag: bool }",
             "  object { " + "  ".join(f"{n}: float {u}" for n, u in obj_floats)
             + f"  b: bool  kind: enum({', '.join(members)}) }}",
             "}"]
    params = []
    for i in range(draw(st.integers(0, 2))):
        unit = draw(st.sampled_from(FLOAT_UNITS))
        value = draw(st.sampled_from(["1", "2.5", "0.5", "10"]))
        lines.append(f"param c{i} = {value} {unit} where c{i} > 0 [{unit}]" if unit != "1" else
                     f"param c{i} = {value} where c{i} > 0")
        params.append((f"c{i}", unit))
    ctx = _Ctx(ego_floats, ["flag"], obj_floats, ["b"], members, params, [], [], ["objects"], temporal=temporal)
    for i in range(draw(st.integers(0, 2))):  # sets, each on `objects` or on an earlier set
        source = draw(st.sampled_from(ctx.sets))
        var = draw(st.sampled_from(["o", "p"]))
        lines.append(f"set S{i} = {var} in {source} where {_bool(draw, ctx.bind(var), 1)}")
        ctx.sets.append(f"S{i}")
    for i in range(draw(st.integers(0, 2))):  # per-object functions, each may call earlier ones
        lines.append(f"def g{i}(o) = {_num(draw, ctx.bind('o'), max_depth - 1)}")
        ctx.object_defs.append(f"g{i}")
    for i in range(draw(st.integers(0, 2))):  # state definitions
        lines.append(f"def h{i} = {_num(draw, ctx, max_depth - 1)}")
        ctx.state_defs.append(f"h{i}")
    rules = []
    for i in range(draw(st.integers(1, 3))):
        wrap = draw(st.sampled_from(["max(0, {})", "abs({})", "({}) ^ 2"]))
        rules.append(f"r{i}")
        over = draw(st.sampled_from(["", " over max"]))
        lines.append(f"rule r{i}{over} unproved = " + wrap.format(_num(draw, ctx, max_depth)))
    for i in range(draw(st.integers(1, 2))):
        lines.append(f"controller u{i} = ({_num(draw, ctx, max_depth)}) * 1 [m/s^2]")
    groups = [", ".join(rules[: len(rules) // 2 or 1]), ", ".join(rules[len(rules) // 2 or 1:])]
    lines.append("rulebook { " + " > ".join(g for g in groups if g) + " }")
    return "\n".join(lines) + "\n"
