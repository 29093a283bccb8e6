"""rtamt (v0.4.10, discrete-time offline) as an external oracle for our STL robustness.

Random formulas (past and bounded-future operators, timed intervals, and/or/not/implies, prev/next,
comparisons of signals) are printed in rtamt's specification language and evaluated by
`StlDiscreteTimeSpecification().evaluate`, one episode at a time; our vectorized robustness over the
whole ragged batch must agree to 1e-9. The places where the two differ by design are tested below,
each explicitly (docs/temporal.md, "rtamt").
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
import rtamt  # the dev extra pins it; a missing oracle must fail, not skip
from hypothesis import given, settings
from hypothesis import strategies as st

from rulebook.errors import WorldError
from rulebook.temporal import stl
from rulebook.temporal.stl import Always, Compare, Const, Eventually, Interval, Once, Until, Var
from rulebook.temporal.timeline import Timeline, timeline_of
from tests.profiles import examples

logging.getLogger().setLevel(logging.ERROR)  # rtamt warns about implicitly declared outputs

X, Y = Var("x"), Var("y")


# ------------------------------------------------------------------------------- our AST -> rtamt
def to_rtamt(node) -> str:
    """Our formula in rtamt's spec language (dt = 1 s, so interval bounds are sample counts)."""
    if isinstance(node, Var):
        return node.name
    if isinstance(node, Const):
        return repr(float(node.value))
    if isinstance(node, Compare):
        return f"({to_rtamt(node.lhs)} {node.op} {to_rtamt(node.rhs)})"
    if isinstance(node, stl.Not):
        return f"(not {to_rtamt(node.phi)})"
    binary = {stl.And: "and", stl.Or: "or", stl.Implies: "->"}
    if type(node) in binary:
        return f"({to_rtamt(node.lhs)} {binary[type(node)]} {to_rtamt(node.rhs)})"
    if isinstance(node, stl.Prev):
        return f"(prev {to_rtamt(node.phi)})"
    if isinstance(node, stl.Next):
        return f"(next {to_rtamt(node.phi)})"
    names = {stl.Once: "once", stl.Historically: "historically", stl.Eventually: "eventually",
             stl.Always: "always", stl.Since: "since", stl.Until: "until"}
    name = names[type(node)]
    w = node.window
    bounds = "" if math.isinf(w.hi) and w.lo == 0 else f"[{int(w.lo)},{int(w.hi)}]"
    if isinstance(node, (stl.Since, stl.Until)):
        return f"({to_rtamt(node.lhs)} {name}{bounds} {to_rtamt(node.rhs)})"
    return f"({name}{bounds} {to_rtamt(node.phi)})"


def rtamt_robustness(formula: str, x, y, period_ms: int | None = None) -> list[float]:
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("y", "float")
    spec.declare_var("out", "float")
    if period_ms is not None:
        spec.set_sampling_period(period_ms, "ms", 0.1)
    spec.spec = f"out = {formula}"
    spec.parse()
    step = 1.0 if period_ms is None else period_ms / 1000
    data = {"time": [k * step for k in range(len(x))], "x": [float(v) for v in x], "y": [float(v) for v in y]}
    return [float(v) for _, v in spec.evaluate(data)]


# ------------------------------------------------------------------------------ random formulas
def _past():
    return st.one_of(
        st.tuples(st.integers(0, 3), st.integers(0, 3)).map(lambda t: Interval(t[0], t[0] + t[1])),
        st.just(Interval(0, math.inf)),  # rtamt's untimed once / historically / since
    )


def _future():
    return st.tuples(st.integers(0, 3), st.integers(0, 3)).map(lambda t: Interval(t[0], t[0] + t[1]))


ATOMS = st.builds(Compare, st.sampled_from([X, Y]), st.sampled_from(stl.COMPARISONS),
                  st.one_of(st.sampled_from([X, Y]), st.sampled_from([-0.5, 0.0, 0.5]).map(Const)))

FORMULAS = st.recursive(ATOMS, lambda f: st.one_of(
    st.builds(stl.Not, f), st.builds(stl.And, f, f), st.builds(stl.Or, f, f), st.builds(stl.Implies, f, f),
    st.builds(stl.Prev, f), st.builds(stl.Next, f),
    st.builds(stl.Once, f, _past()), st.builds(stl.Historically, f, _past()), st.builds(stl.Since, f, f, _past()),
    st.builds(stl.Eventually, f, _future()), st.builds(stl.Always, f, _future()),
    st.builds(stl.Until, f, f, _future()),
), max_leaves=5)


@st.composite
def signals(draw):
    lengths = draw(st.lists(st.integers(2, 10), min_size=1, max_size=3))  # rtamt fails on one sample
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = sum(lengths)
    if draw(st.booleans()):
        x, y = rng.integers(-2, 3, size=n) / 2, rng.integers(-2, 3, size=n) / 2
    else:
        x, y = rng.normal(size=n), rng.normal(size=n)
    return Timeline.from_lengths(lengths, 1.0), x, y


@settings(max_examples=examples(3), deadline=None)
@given(FORMULAS, signals())
def test_robustness_equals_rtamt(phi, batch):
    """Our robustness over a ragged batch equals rtamt's discrete-time offline robustness of each
    episode (trace ends included: both clip windows to the samples that exist)."""
    timeline, x, y = batch
    ours = stl.robustness(phi, {"x": x, "y": y}, timeline)
    theirs = []
    text = to_rtamt(phi)
    for s, f in zip(timeline.offsets[:-1], timeline.offsets[1:]):
        theirs += rtamt_robustness(text, x[s:f], y[s:f])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9, err_msg=text)


def test_the_issue_formulas_equal_rtamt():
    """The benchmark's formulas (short windows) on a random signal, against rtamt."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=200)
    timeline = Timeline.from_lengths([200], 1.0)
    cases = [
        (stl.And(Compare(X, "<", Const(0.5)), Compare(X, ">", Const(-0.5))), "(x < 0.5) and (x > -0.5)"),
        (Always(stl.Implies(Compare(X, ">", Const(0.5)), Eventually(Compare(X, "<", Const(0)), Interval(0, 10))),
                Interval(0, 30)), "always[0,30]((x > 0.5) -> eventually[0,10](x < 0))"),
        (Until(Compare(X, "<", Const(0.5)), Compare(X, "<", Const(0)), Interval(0, 30)),
         "(x < 0.5) until[0,30] (x < 0)"),
    ]
    for phi, text in cases:
        np.testing.assert_allclose(stl.robustness(phi, {"x": x}, timeline), rtamt_robustness(text, x, x),
                                   rtol=0, atol=1e-9, err_msg=text)


def test_sampling_period_in_milliseconds_equals_rtamt():
    """Intervals in seconds on a 100 ms grid: rtamt with set_sampling_period(100, 'ms') agrees."""
    rng = np.random.default_rng(6)
    x = rng.normal(size=30)
    timeline = timeline_of({"time.t": np.arange(30) * 0.1})
    phi = Eventually(Once(Compare(X, ">", Const(0.2)), Interval(0.1, 0.3)), Interval(0.2, 0.5))
    theirs = rtamt_robustness("eventually[0.2s,0.5s](once[0.1s,0.3s](x > 0.2))", x, x, period_ms=100)
    np.testing.assert_allclose(stl.robustness(phi, {"x": x}, timeline), theirs, rtol=0, atol=1e-9)


# -------------------------------------------------------------------------- differences by design
def test_difference_episodes_are_separate_realizations():
    """rtamt sees one trace; on two episodes concatenated its windows cross the boundary. Ours do not:
    ours equals rtamt run per episode, and differs from rtamt on the concatenation."""
    x = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
    timeline = Timeline.from_lengths([3, 3], 1.0)
    phi = Eventually(Compare(X, "<", Const(0)), Interval(0, 2))
    ours = stl.robustness(phi, {"x": x}, timeline)
    per_episode = rtamt_robustness("eventually[0,2](x < 0)", x[:3], x[:3]) + \
        rtamt_robustness("eventually[0,2](x < 0)", x[3:], x[3:])
    concatenated = rtamt_robustness("eventually[0,2](x < 0)", x, x)
    assert ours.tolist() == per_episode
    assert ours.tolist() != concatenated
    assert ours[1] == -1.0 and concatenated[1] == 1.0  # sample 1 "sees" episode 2 in rtamt


def test_difference_irregular_stamps_are_refused():
    """rtamt's discrete-time monitor evaluates by sample index whatever the stamps say (it only counts
    sampling violations); we refuse a non-uniform step, naming `time.t` and the row."""
    t = [0.0, 1.0, 3.0, 4.0]
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("out", "float")
    spec.spec = "out = once[1,1](x > 0)"
    spec.parse()
    out = spec.evaluate({"time": t, "x": [1.0, -1.0, -2.0, 5.0]})
    assert [v for _, v in out] == [-math.inf, 1.0, -1.0, -2.0]  # "one second ago" at t=3 read t=1
    with pytest.raises(WorldError, match=r"`time.t` has a non-uniform step at row 2"):
        timeline_of({"time.t": np.array(t)})


def test_difference_bounds_off_the_grid():
    """rtamt refuses a bound that is not a multiple of the sampling period; we take the samples whose
    offset lies in [a, b] (so [0.5 s, 2.5 s] on a 1 s grid is samples 1..2)."""
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("out", "float")
    spec.spec = "out = once[0.5,2.5](x > 0)"
    with pytest.raises(Exception, match="multiple of the sampling period"):
        spec.parse()
        spec.evaluate({"time": [0.0, 1.0, 2.0], "x": [1.0, 2.0, 3.0]})
    x = np.array([1.0, -2.0, 3.0, 0.5])
    timeline = Timeline.from_lengths([4], 1.0)
    off_grid = stl.robustness(Once(Compare(X, ">", Const(0)), Interval(0.5, 2.5)), {"x": x}, timeline)
    on_grid = stl.robustness(Once(Compare(X, ">", Const(0)), Interval(1, 2)), {"x": x}, timeline)
    assert off_grid.tolist() == on_grid.tolist() == rtamt_robustness("once[1,2](x > 0)", x, x)


def test_difference_unbounded_future_is_refused():
    """rtamt evaluates untimed `always` / `eventually` to the trace's end offline; we refuse an
    unbounded future (no online monitor could ever decide it)."""
    x = np.array([1.0, 2.0, -1.0])
    assert rtamt_robustness("always(x > 0)", x, x) == [-1.0, -1.0, -1.0]
    with pytest.raises(WorldError, match="future window must be bounded"):
        stl.robustness(Always(Compare(X, ">", Const(0)), Interval(0, math.inf)), {"x": x},
                       Timeline.from_lengths([3], 1.0))


def test_same_at_trace_ends_and_strictness():
    """Not a difference, stated because it is easy to get wrong: at the last samples both clip the
    future window (always -> +inf, eventually -> -inf when empty); both give x < 0 and x <= 0 the
    robustness -x (0 at x = 0). Only our Boolean semantics tells `<` from `<=`."""
    x = np.array([0.0, 1.0])
    timeline = Timeline.from_lengths([2], 1.0)
    for text, phi in [("always[2,3](x > 0)", Always(Compare(X, ">", Const(0)), Interval(2, 3))),
                      ("eventually[1,2](x > 0)", Eventually(Compare(X, ">", Const(0)), Interval(1, 2)))]:
        assert stl.robustness(phi, {"x": x}, timeline).tolist() == rtamt_robustness(text, x, x)
    assert rtamt_robustness("x < 0", x, x)[0] == rtamt_robustness("x <= 0", x, x)[0] == 0.0
    assert stl.satisfied(Compare(X, "<", Const(0)), {"x": x}, timeline).tolist() == [False, False]
    assert stl.satisfied(Compare(X, "<=", Const(0)), {"x": x}, timeline).tolist() == [True, False]


def test_difference_one_sample_traces():
    """rtamt 0.4.10's offline discrete-time `evaluate` crashes on a one-sample trace (its sampling
    check reads an unset variable); for us a one-state episode is an ordinary realization."""
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("out", "float")
    spec.spec = "out = x > 0"
    spec.parse()
    with pytest.raises(UnboundLocalError):
        spec.evaluate({"time": [0.0], "x": [1.0]})
    timeline = Timeline.from_lengths([1], 1.0)
    phi = Eventually(Compare(X, ">", Const(0)), Interval(0, 2))
    assert stl.robustness(phi, {"x": np.array([1.0])}, timeline).tolist() == [1.0]


def test_benchmark_json_contract(capsys):
    """benchmarks/bench_temporal.py --json prints exactly the keys outside checks read (tiny sizes)."""
    import json

    from benchmarks import bench_temporal

    assert bench_temporal.main(["--json", "--samples", "300", "--until-samples", "4", "--repeat", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"formulas", "window_sweep"}
    assert [f["name"] for f in out["formulas"]] == [name for name, _ in bench_temporal.FORMULAS]
    assert all(set(f) == {"name", "ours_us", "rtamt_us"} and f["ours_us"] > 0 and f["rtamt_us"] > 0
               for f in out["formulas"])
    assert [s["window"] for s in out["window_sweep"]] == bench_temporal.SWEEP
    assert all(set(s) == {"window", "ours_us"} for s in out["window_sweep"])
