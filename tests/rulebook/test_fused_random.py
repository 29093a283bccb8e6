"""The fused backend equals the reference interpreter on randomly generated rule programs.

A hypothesis strategy writes well-typed rule files over one schema (every operator, sets with
filters, nested aggregates, piecewise chains, state and object definitions, enums); each program is
compiled once and scored on several random worlds. Values come from a small set of dyadic numbers so
that sums are exact in either summation order (the reference uses math.fsum, the kernel adds left to
right); infinities and NaN arise from divisions, empty sets and powers as they would in a real file.
RULEBOOK_FUSED_PROGRAMS raises the number of programs (default 25 in CI).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rulebook
from rulebook.backends import fused
from rulebook.backends.reference import states_from_world

pytest.importorskip("numba")

PROGRAMS = int(os.environ.get("RULEBOOK_FUSED_PROGRAMS", "25"))
CACHE = tempfile.mkdtemp(prefix="rulebook-fused-test-")  # generated kernels do not litter ~/.cache
SCHEMA = """
param p = 1.5
param q = 0.5
world {
  ego { x: float 1  y: float 1  flag: bool  mode: enum(a, b, c) }
  object { d: float 1  v: float 1  near: bool  kind: enum(car, walker) }
}
set C = objects where o.kind == "car"
set N = n in C where n.near and n.d > q
"""
SETS = ("objects", "C", "N")
NUMBERS = ("0", "1", "2", "0.5", "3", "inf")
OBJ_FLOATS = ("d", "v")


@st.composite
def float_expr(draw, vars: tuple[str, ...], depth: int, defs: tuple[str, ...], odefs: tuple[str, ...]) -> str:
    leaves = [st.sampled_from(NUMBERS), st.sampled_from(("p", "q", "ego.x", "ego.y"))]
    if vars:
        leaves.append(st.builds(lambda v, f: f"{v}.{f}", st.sampled_from(vars), st.sampled_from(OBJ_FLOATS)))
        if odefs:
            leaves.append(st.builds(lambda v, f: f"{f}({v})", st.sampled_from(vars), st.sampled_from(odefs)))
    if defs:
        leaves.append(st.sampled_from(defs))
    if depth <= 0:
        return draw(st.one_of(leaves))
    sub = float_expr(vars, depth - 1, defs, odefs)
    kind = draw(st.sampled_from(("leaf", "bin", "bin", "neg", "pow", "call", "if", "agg")))
    if kind == "leaf":
        return draw(st.one_of(leaves))
    if kind == "bin":
        return f"({draw(sub)} {draw(st.sampled_from('+-*/'))} {draw(sub)})"
    if kind == "neg":
        return f"(-{draw(sub)})"
    if kind == "pow":
        return f"({draw(sub)}) ^ {draw(st.sampled_from(('2', '3', '0.5', '(0 - 1)', '0')))}"
    if kind == "call":
        fn = draw(st.sampled_from(("sqrt", "abs", "min", "max", "clip", "min3")))
        if fn in ("sqrt", "abs"):
            return f"{fn}({draw(sub)})"
        if fn == "clip":
            return f"clip({draw(sub)}, {draw(sub)}, {draw(sub)})"
        if fn == "min3":
            return f"min({draw(sub)}, {draw(sub)}, {draw(sub)})"
        return f"{fn}({draw(sub)}, {draw(sub)})"
    if kind == "if":
        cond = bool_expr(vars, depth - 1, defs, odefs)
        elifs = draw(st.integers(0, 2))
        text = f"(if {draw(cond)} then {draw(sub)}"
        for _ in range(elifs):
            text += f" elif {draw(cond)} then {draw(sub)}"
        return text + f" else {draw(sub)})"
    var = f"o{len(vars) + 1}"
    if len(vars) >= 2:
        return draw(st.one_of(leaves))
    inner = float_expr((*vars, var), depth - 1, defs, odefs)
    op = draw(st.sampled_from(("sum", "min", "max", "count")))
    s = draw(st.sampled_from(SETS))
    if op == "count":
        return f"count({s})"
    filt = draw(st.one_of(st.just(""), bool_expr((*vars, var), depth - 1, defs, odefs).map(lambda c: f" if {c}")))
    return f"{op}({draw(inner)} for {var} in {s}{filt})"


@st.composite
def bool_expr(draw, vars: tuple[str, ...], depth: int, defs: tuple[str, ...], odefs: tuple[str, ...]) -> str:
    sub = float_expr(vars, max(depth - 1, 0), defs, odefs)
    leaves = [st.sampled_from(("true", "false", "ego.flag", 'ego.mode == "b"', 'ego.mode != "c"'))]
    if vars:
        leaves.append(st.builds(lambda v: f"{v}.near", st.sampled_from(vars)))
        leaves.append(st.builds(lambda v: f'{v}.kind == "walker"', st.sampled_from(vars)))
    if depth <= 0:
        return draw(st.one_of(leaves))
    kind = draw(st.sampled_from(("leaf", "cmp", "cmp", "logic", "not", "agg", "empty")))
    if kind == "leaf":
        return draw(st.one_of(leaves))
    if kind == "cmp":
        return f"({draw(sub)} {draw(st.sampled_from(('<', '<=', '>', '>=', '==', '!=')))} {draw(sub)})"
    b = bool_expr(vars, depth - 1, defs, odefs)
    if kind == "logic":
        return f"({draw(b)} {draw(st.sampled_from(('and', 'or')))} {draw(b)})"
    if kind == "not":
        return f"(not {draw(b)})"
    if kind == "empty":
        return f"empty({draw(st.sampled_from(SETS))})"
    if len(vars) >= 2:
        return draw(st.one_of(leaves))
    var = f"o{len(vars) + 1}"
    op = draw(st.sampled_from(("all", "any")))
    return f"{op}({draw(bool_expr((*vars, var), depth - 1, defs, odefs))} for {var} in {draw(st.sampled_from(SETS))})"


@st.composite
def programs(draw) -> str:
    lines = [SCHEMA]
    odef = draw(float_expr(("o",), 2, (), ()))
    lines.append(f"def g(o) = {odef}")
    defs: tuple[str, ...] = ()
    for k in range(draw(st.integers(0, 2))):
        lines.append(f"def s{k} = {draw(float_expr((), 3, defs, ('g',)))}")
        defs = (*defs, f"s{k}")
    for k in range(draw(st.integers(1, 4))):
        lines.append(f"rule r{k} = {draw(float_expr((), 3, defs, ('g',)))}")
    return "\n".join(lines) + "\n"


VALUES = st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0, -1.0, -0.5, -2.0])


@st.composite
def edge_worlds(draw, n_max: int = 4, m_max: int = 3) -> dict:
    n, m = draw(st.integers(1, n_max)), draw(st.integers(0, m_max))

    def floats(shape):
        size = int(np.prod(shape))
        return np.array(draw(st.lists(VALUES, min_size=size, max_size=size)), dtype=float).reshape(shape)

    def flags(shape):
        size = int(np.prod(shape))
        return np.array(draw(st.lists(st.booleans(), min_size=size, max_size=size)), dtype=bool).reshape(shape)

    def codes(shape, k):
        size = int(np.prod(shape))
        return np.array(draw(st.lists(st.integers(0, k - 1), min_size=size, max_size=size)),
                        dtype=np.int64).reshape(shape)

    return {"ego.x": floats((n,)), "ego.y": floats((n,)), "ego.flag": flags((n,)), "ego.mode": codes((n,), 3),
            "obj.d": floats((n, m)), "obj.v": floats((n, m)), "obj.near": flags((n, m)),
            "obj.kind": codes((n, m), 2), "obj.valid": flags((n, m))}


def _reference_scores(book, world) -> np.ndarray | None:
    """The oracle's (N, K), NaN included; None where math.fsum raises (inf - inf, overflow)."""
    try:
        return np.array([book._reference.rule_scores(s) for s in states_from_world(world, book.program)],
                        dtype=float).reshape(len(world["obj.valid"]), len(book.rule_names))
    except (ValueError, OverflowError):
        return None


def _same(got: np.ndarray, ref: np.ndarray) -> bool:
    both_nan = np.isnan(got) & np.isnan(ref)
    close = np.isclose(got, ref, rtol=1e-9, atol=1e-12) | (got == ref)
    return bool((both_nan | close).all())


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # the reference's inf * 0
@settings(max_examples=PROGRAMS, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.data_too_large])
@given(text=programs(), data=st.data())
def test_fused_equals_reference_on_random_programs(text, data):
    """Every generated program: fused scores (NaN and +-inf included) = the reference's, world by world."""
    book = rulebook.loads(text, verify=False)
    ev = fused.FusedProgram(book.program, cache_dir=CACHE)
    for _ in range(8):
        world = data.draw(edge_worlds())
        ref = _reference_scores(book, world)
        if ref is None:
            continue
        got = ev.evaluate(ev.rules, world, book.params, threads=1)
        assert _same(got, ref), f"\n{text}\nworld={world}\nfused={got}\nreference={ref}"


def test_the_generator_reaches_every_construct():
    """The strategy is not vacuous: over a sample, every operator and construct appears."""
    seen = set()

    # derandomized: a fixed sample, so the assertion is about the strategy, not about one lucky draw
    @settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(programs())
    def collect(text):
        program = rulebook.loads(text, verify=False).program  # every generated file type-checks
        from rulebook import ir

        for node in [b for _, b in program.defs] + [r.body for r in program.rules]:
            for n in ir.walk(node):
                seen.add(getattr(n, "op", None) or getattr(n, "fn", None) or type(n).__name__)

    collect()
    expected = {"add", "sub", "mul", "div", "pow", "neg", "not", "lt", "eq", "and", "or", "sqrt", "abs", "min",
                "max", "clip", "sum", "count", "all", "any", "Piecewise", "DefRef", "ObjField", "Param"}
    assert expected <= seen, expected - seen
