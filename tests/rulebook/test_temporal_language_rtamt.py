"""rtamt as an external oracle for the language: random STL formulas (tests/rulebook/test_temporal_rtamt.py's
strategy) are written as rule-file text, compiled by the whole pipeline (grammar -> typecheck -> IR ->
backend), and `robustness(phi)` per sample equals rtamt's discrete-time offline robustness of each
episode (1e-9), in the reference interpreter and the numpy and torch backends."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings

import rulebook
from rulebook.temporal import stl
from tests.profiles import examples
from tests.rulebook.test_temporal_rtamt import FORMULAS, rtamt_robustness, signals, to_rtamt

SCHEMA = "world { ego { x: float m  y: float m } object { d: float m } }\n"


def to_language(node) -> str:
    """An stl.py formula as the rule language writes it (x, y in metres, dt = 1 s)."""
    if isinstance(node, stl.Var):
        return f"ego.{node.name}"
    if isinstance(node, stl.Const):
        return f"{float(node.value)!r} [m]" if node.value >= 0 else f"(-{-float(node.value)!r} [m])"
    if isinstance(node, stl.Compare):
        return f"({to_language(node.lhs)} {node.op} {to_language(node.rhs)})"
    if isinstance(node, stl.Not):
        return f"(not {to_language(node.phi)})"
    if isinstance(node, stl.And | stl.Or):
        return f"({to_language(node.lhs)} {'and' if isinstance(node, stl.And) else 'or'} {to_language(node.rhs)})"
    if isinstance(node, stl.Implies):  # the language has no `->`: p -> q is (not p) or q, the same robustness
        return f"((not {to_language(node.lhs)}) or {to_language(node.rhs)})"
    if isinstance(node, stl.Prev | stl.Next):
        return f"{'prev' if isinstance(node, stl.Prev) else 'next'}({to_language(node.phi)})"
    names = {stl.Once: "once", stl.Historically: "historically", stl.Eventually: "eventually",
             stl.Always: "always", stl.Since: "since", stl.Until: "until"}
    name, w = names[type(node)], node.window
    untimed = math.isinf(w.hi) and w.lo == 0
    bounds = "" if untimed else f"[{w.lo:g} [s], {'inf' if math.isinf(w.hi) else f'{w.hi:g} [s]'}]"
    if isinstance(node, stl.Since | stl.Until):
        return f"({to_language(node.lhs)} {name}{bounds} {to_language(node.rhs)})"
    if untimed:
        return f"{name}({to_language(node.phi)})"
    return f"{name}{bounds}({to_language(node.phi)})"


def _world(timeline, x, y) -> dict:
    n = len(x)
    episode = timeline.episode_of_row()
    return {"ego.x": x, "ego.y": y, "obj.d": np.zeros((n, 0)), "obj.valid": np.zeros((n, 0), bool),
            "time.t": timeline.t + 50.0 * episode, "time.episode": episode}


@settings(max_examples=examples(1.2), deadline=None)
@given(FORMULAS, signals())
def test_language_robustness_equals_rtamt(phi, batch):
    timeline, x, y = batch
    text = to_language(phi)
    book = rulebook.loads(SCHEMA + f"controller c = robustness({text}) / 1 [m] * 1 [m/s^2]\n", verify=False)
    theirs = []
    spec = to_rtamt(phi)
    for s, f in zip(timeline.offsets[:-1], timeline.offsets[1:]):
        theirs += rtamt_robustness(spec, x[s:f], y[s:f])
    world = _world(timeline, x, y)
    for backend in ("reference", "numpy", "torch"):
        ours = np.asarray(book.control(world, "c", backend=backend), dtype=float)
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9, err_msg=f"{backend}: {text}")


@pytest.mark.parametrize("text, spec", [
    ("always[0, 3 [s]]((ego.x > 0.5 [m]) or eventually[0, 2 [s]](ego.x < 0 [m]))",
     "always[0,3]((x > 0.5) or eventually[0,2](x < 0))"),
    ("(ego.x < 0.5 [m]) until[0, 4 [s]] (ego.x < 0 [m])", "(x < 0.5) until[0,4] (x < 0)"),
    ("(ego.x < 0.5 [m]) and (ego.x > (-0.5 [m]))", "(x < 0.5) and (x > -0.5)"),
    ("historically[1 [s], 3 [s]](prev(ego.x <= ego.y))", "historically[1,3](prev(x <= y))"),
])
def test_the_issue_formulas_through_the_language_equal_rtamt(text, spec):
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=60), rng.normal(size=60)
    book = rulebook.loads(SCHEMA + f"controller c = robustness({text}) / 1 [m] * 1 [m/s^2]\n", verify=False)
    world = {"ego.x": x, "ego.y": y, "obj.d": np.zeros((60, 0)), "obj.valid": np.zeros((60, 0), bool),
             "time.t": np.arange(60.0)}
    np.testing.assert_allclose(book.control(world, "c"), rtamt_robustness(spec, x, y), rtol=0, atol=1e-9)
