"""Temporal semantics: the timeline layout, the window kernels and the vectorized STL evaluator,
each checked against a brute-force oracle (and small hand-checked tables)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from rulebook.errors import WorldError
from rulebook.temporal import stl, windows, windows_torch
from rulebook.temporal.stl import (
    Aggregate,
    Always,
    And,
    Compare,
    Const,
    Eventually,
    Historically,
    Interval,
    Next,
    Not,
    Once,
    Prev,
    PrevValue,
    Since,
    Until,
    Var,
)
from rulebook.temporal.timeline import Timeline, timeline_of
from tests.profiles import examples
from tests.rulebook.temporal_strategies import batches, formulas

X = Var("x")


def gt(e, c):
    return Compare(e, ">", Const(c))


def lt(e, c):
    return Compare(e, "<", Const(c))


# ------------------------------------------------------------------------------------------ timeline
def test_timeline_from_world_makes_ragged_offsets():
    """Rows sorted by (episode, t) become offsets; the step is read from the stamps."""
    world = {"time.t": np.array([0.0, 0.1, 0.2, 5.0, 5.1]), "time.episode": np.array([3, 3, 3, 7, 7])}
    tl = timeline_of(world)
    assert tl.offsets.tolist() == [0, 3, 5]
    assert tl.dt == pytest.approx(0.1)
    assert tl.position().tolist() == [0, 1, 2, 0, 1]


@pytest.mark.parametrize("t, episode, words", [
    ([0.0, 0.2, 0.1], None, ["`time.t` is not sorted", "row 2"]),
    ([0.0, 0.1, 0.1], None, ["`time.t` has a duplicate time stamp at row 2"]),
    ([0.0, 0.1, 0.3, 0.4], None, ["`time.t` has a non-uniform step at row 2", "missing"]),
    ([0.0, np.nan, 0.2], None, ["`time.t` holds NaN", "row 1"]),
    ([0.0, 0.1, 0.0, 0.1], [1, 1, 0, 0], ["`time.episode` is not sorted", "row 2"]),
    ([0.0, 0.1, 0.0, 0.2], [0, 0, 1, 1], ["non-uniform step at row 3"]),  # episodes share one dt
    ([0.0, 0.1], [0.5, 0.5], ["`time.episode` must hold ints"]),
    ([[0.0, 0.1]], None, ["`time.t` must have shape (N,)"]),
])
def test_timeline_refuses_bad_time_fields(t, episode, words):
    """Unsorted, duplicate, gapped, NaN or mistyped time fields are errors naming the field and row."""
    world = {"time.t": np.array(t)}
    if episode is not None:
        world["time.episode"] = np.array(episode)
    with pytest.raises(WorldError) as err:
        timeline_of(world)
    for w in words:
        assert w in str(err.value)


def test_a_known_step_is_checked_and_kept():
    """timeline_of(..., dt=): stamps must follow it; one-state episodes then still have a step."""
    assert timeline_of({"time.t": np.array([0.0, 3.0]), "time.episode": np.array([0, 1])}, dt=0.1).dt == 0.1
    with pytest.raises(WorldError, match="non-uniform step at row 1"):
        timeline_of({"time.t": np.array([0.0, 0.2])}, dt=0.1)
    with pytest.raises(WorldError, match="positive number of seconds"):
        timeline_of({"time.t": np.array([0.0])}, dt=0.0)


def test_chunks_are_whole_episodes_and_give_the_batch_values():
    tl = Timeline.from_lengths([3, 4, 1, 6, 2], 0.5)
    parts = list(tl.chunks(5))
    assert [(a, b) for a, b, _ in parts] == [(0, 3), (3, 8), (8, 14), (14, 16)]
    x = np.random.default_rng(0).normal(size=tl.n_states)
    phi = Since(gt(X, -1), Once(lt(X, 0), Interval(0.5, 1.0)), Interval(0, 1.5))
    whole = stl.robustness(phi, {"x": x}, tl)
    pieces = np.concatenate([stl.robustness(phi, {"x": x[a:b]}, sub) for a, b, sub in parts])
    assert np.array_equal(whole, pieces)


def test_episode_without_time_is_refused():
    with pytest.raises(WorldError, match="`time.episode` but no `time.t`"):
        timeline_of({"time.episode": np.array([0, 0])})


def test_untimed_world_is_one_state_realizations():
    """No time fields: each state is its own realization; prev/next see no neighbour, durations are refused."""
    tl = timeline_of({"ego.v": np.zeros(3)}, n_states=3)
    assert tl.lengths.tolist() == [1, 1, 1] and tl.dt is None
    x = np.array([1.0, -2.0, 3.0])
    assert stl.robustness(Prev(gt(X, 0)), {"x": x}, tl).tolist() == [math.inf] * 3
    assert stl.robustness(Once(gt(X, 0), Interval(0, 0)), {"x": x}, tl).tolist() == [1.0, -2.0, 3.0]
    with pytest.raises(WorldError, match="`time.t`"):
        stl.robustness(Once(gt(X, 0), Interval(0, 1)), {"x": x}, tl)


def test_interval_conversion_and_its_errors():
    tl = Timeline.from_lengths([4], 0.1)
    assert tl.samples(0.0, 0.3) == (0, 3)
    assert tl.samples(0.05, 0.25) == (1, 2)  # the multiples of dt inside [a, b]
    assert tl.samples(0.1, math.inf) == (1, None)
    with pytest.raises(WorldError, match="holds no multiple of the step"):
        tl.samples(0.02, 0.08)
    with pytest.raises(WorldError, match="0 <= a <= b"):
        tl.samples(0.3, 0.1)
    with pytest.raises(WorldError, match="future window must be bounded"):
        stl.robustness(Eventually(gt(X, 0), Interval(0, math.inf)), {"x": np.zeros(4)}, tl)


# ------------------------------------------------------------------------------------------- kernels
def brute_window(v, offsets, lo, hi, op, future):
    out = np.empty_like(v)
    identity = {"max": -math.inf, "min": math.inf, "sum": 0.0}[op]
    for e in range(len(offsets) - 1):
        s, f = int(offsets[e]), int(offsets[e + 1])
        for i in range(s, f):
            if future:
                js = range(i + lo, min(f - 1 if hi is None else i + hi, f - 1) + 1)
            else:
                js = range(max(s if hi is None else i - hi, s), i - lo + 1)
            vals = [v[j] for j in js]
            if not vals:
                out[i] = identity
            elif op == "sum":
                out[i] = math.fsum(vals)
            else:
                out[i] = max(vals) if op == "max" else min(vals)
    return out


@st.composite
def ragged(draw, max_length=40):
    lengths = draw(st.lists(st.integers(1, max_length), min_size=1, max_size=5))
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return offsets, rng.normal(size=int(offsets[-1]))


@settings(max_examples=examples(2))
@given(ragged(), st.integers(0, 12), st.one_of(st.none(), st.integers(0, 50)),
       st.sampled_from(["max", "min", "sum"]), st.booleans())
def test_window_kernels_match_brute_force(batch, lo, span, op, future):
    """Every window kernel equals the per-row definition, windows clipped to each episode."""
    offsets, v = batch
    hi = None if span is None else lo + span
    got = getattr(windows, "window_" + op)(v, offsets, lo, hi, future=future)
    want = brute_window(v, offsets, lo, hi, op, future)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@given(ragged(), st.integers(0, 5), st.integers(0, 12), st.booleans(), st.integers(0, 30))
def test_window_sums_on_a_run_suffix_round_as_offline(batch, lo, span, future, cut):
    """Evaluating the suffix of a run with `phase` = its start gives the offline sums bit for bit
    wherever the window lies inside the suffix (what the monitor relies on)."""
    offsets, v = batch
    v = v * 1e3 + 0.1
    length = int(offsets[1])  # the first episode is the run
    cut = min(cut, length - 1)
    whole = windows.window_sum(v[:length], offsets[:2], lo, lo + span, future=future)
    part = windows.window_sum(v[cut:length], np.array([0, length - cut]), lo, lo + span, future=future,
                              phase=np.array([cut]))
    rows = np.arange(cut, length)
    inside = (rows + lo + span < length) if future else (rows - lo - span >= cut)
    inside &= length - cut >= span + 1
    np.testing.assert_array_equal(part[inside[:]] if inside.any() else part[:0], whole[rows[inside]])


def test_window_kernels_follow_trailing_axes():
    """(N, M) values: each slot is windowed on its own."""
    rng = np.random.default_rng(1)
    offsets = np.array([0, 7, 20])
    v = rng.normal(size=(20, 3))
    got = windows.window_max(v, offsets, 1, 4, future=True)
    for m in range(3):
        np.testing.assert_array_equal(got[:, m], brute_window(v[:, m], offsets, 1, 4, "max", True))


def test_window_sum_error_bound_is_local():
    """Block-local sums keep the documented bound gamma_w * sum|v| even after a huge running total
    (a global cumsum difference loses everything here)."""
    rng = np.random.default_rng(2)
    v = np.concatenate([np.full(1000, 1e12), rng.normal(size=1000)])
    offsets = np.array([0, 2000])
    w = 10
    got = windows.window_sum(v, offsets, 0, w - 1)
    u = 2.0**-53
    gamma = w * u / (1 - w * u)
    for i in range(1010, 2000):
        window = v[i - w + 1:i + 1]
        assert abs(got[i] - math.fsum(window)) <= gamma * np.abs(window).sum()
    naive = np.cumsum(v)
    naive_sum = naive[1999] - naive[1989]
    assert abs(naive_sum - math.fsum(v[1990:2000])) > 1e-6  # the failure the layout avoids


def test_shift_states_its_fill():
    offsets = np.array([0, 3, 5])
    v = np.array([1.0, 2, 3, 4, 5])
    assert windows.shift(v, offsets, 1, -9.0).tolist() == [-9, 1, 2, -9, 4]
    assert windows.shift(v, offsets, -1, 7.0).tolist() == [2, 3, 7, 5, 7]
    assert windows.shift(v, offsets, 1, v).tolist() == [1, 1, 2, 4, 4]  # hold: the row's own value


# ------------------------------------------------------------------------------------ worked tables
TABLE_X = np.array([1.0, 2.0, 0.0, -1.0, 3.0])  # one episode, dt = 1 s


@pytest.mark.parametrize("phi, expected", [
    (gt(X, 0), [1, 2, 0, -1, 3]),
    (Prev(gt(X, 0)), [math.inf, 1, 2, 0, -1]),
    (Next(gt(X, 0)), [2, 0, -1, 3, math.inf]),
    (Once(gt(X, 0), Interval(1, 2)), [-math.inf, 1, 2, 2, 0]),
    (Historically(gt(X, 0), Interval(0, 1)), [1, 1, 0, -1, -1]),
    (Eventually(gt(X, 0), Interval(1, 2)), [2, 0, 3, 3, -math.inf]),
    (Always(gt(X, 0), Interval(0, 2)), [0, -1, -1, -1, 3]),
    (Until(gt(X, 0), lt(X, 0), Interval(0, 2)), [0, 0, 0, 1, -3]),
    (Since(gt(X, 0), lt(X, 0), Interval(1, 3)), [-math.inf, -1, -1, -1, 1]),
    (Compare(PrevValue(X), "<", X), [0, 1, -2, -1, 4]),
    (Compare(PrevValue(X, 0.0), "<", X), [1, 1, -2, -1, 4]),
    (Compare(Aggregate("sum", X, Interval(0, 1)), ">", Const(0)), [1, 3, 2, -1, 2]),
    (Compare(Aggregate("max", X, Interval(0, 2), future=True), ">", Const(0)), [2, 2, 3, 3, 3]),
])
def test_worked_tables(phi, expected):
    """The tables of docs/temporal.md, by hand."""
    tl = Timeline.from_lengths([5], 1.0)
    got = stl.robustness(phi, {"x": TABLE_X}, tl)
    assert got.tolist() == [float(e) for e in expected]
    assert stl.reference_robustness(phi, {"x": TABLE_X}, tl).tolist() == [float(e) for e in expected]


def test_strictness_lives_in_the_boolean_semantics():
    """x < 0 at x = 0: robustness 0 for both `<` and `<=`; the Boolean value tells them apart."""
    tl = Timeline.from_lengths([1], 1.0)
    x = {"x": np.array([0.0])}
    assert stl.robustness(lt(X, 0), x, tl).tolist() == [0.0]
    assert stl.satisfied(lt(X, 0), x, tl).tolist() == [False]
    assert stl.satisfied(Compare(X, "<=", Const(0)), x, tl).tolist() == [True]


def test_windows_do_not_cross_episodes():
    tl = Timeline.from_lengths([2, 2], 1.0)
    x = {"x": np.array([5.0, 5.0, -1.0, -1.0])}
    assert stl.robustness(Once(gt(X, 0), Interval(0, 10)), x, tl).tolist() == [5, 5, -1, -1]
    assert stl.robustness(Eventually(gt(X, 0), Interval(0, 10)), x, tl).tolist() == [5, 5, -1, -1]


def test_bad_signals_are_refused_by_name():
    tl = Timeline.from_lengths([3], 1.0)
    with pytest.raises(WorldError, match="signal `x`"):
        stl.robustness(gt(X, 0), {"y": np.zeros(3)}, tl)
    with pytest.raises(WorldError, match=r"`x` holds NaN or inf \(first at row 1\)"):
        stl.robustness(gt(X, 0), {"x": np.array([0.0, np.nan, 0.0])}, tl)
    with pytest.raises(WorldError, match=r"`x` must have shape \(3,\)"):
        stl.robustness(gt(X, 0), {"x": np.zeros(4)}, tl)


# --------------------------------------------------------------------------- evaluator vs reference
def _present_rows(present, shape):
    return np.ones(shape, dtype=bool) if present is None else np.broadcast_to(present, shape)


@settings(max_examples=examples(3))
@given(formulas(), batches())
def test_vectorized_robustness_equals_reference(phi, batch):
    """The vectorized evaluator equals the per-sample oracle on random formulas x ragged batches."""
    timeline, signals, present = batch
    got = stl.robustness(phi, signals, timeline, present)
    want = stl.reference_robustness(phi, signals, timeline, present)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@settings(max_examples=examples(2))
@given(formulas(), batches(objects=True))
def test_vectorized_equals_reference_with_absent_objects(phi, batch):
    """Objects that come and go: at every sample where the object is present both evaluators agree
    (absent samples are skipped by every window, prev and next)."""
    timeline, signals, present = batch
    got = stl.robustness(phi, signals, timeline, present)
    want = stl.reference_robustness(phi, signals, timeline, present)
    got = np.broadcast_to(got, want.shape)
    mask = _present_rows(present, want.shape)
    np.testing.assert_allclose(got[mask], want[mask], rtol=0, atol=1e-12)
    sat = np.broadcast_to(stl.satisfied(phi, signals, timeline, present), want.shape)
    assert np.array_equal(sat[mask], stl.reference_satisfied(phi, signals, timeline, present)[mask])


@settings(max_examples=examples(2))
@given(formulas(), batches())
def test_boolean_semantics_equals_reference_and_robustness_is_sound(phi, batch):
    """satisfied == the oracle's, exactly; and rho > 0 => satisfied, rho < 0 => violated."""
    timeline, signals, _ = batch
    sat = stl.satisfied(phi, signals, timeline)
    assert np.array_equal(sat, stl.reference_satisfied(phi, signals, timeline))
    rho = stl.robustness(phi, signals, timeline)
    assert sat[rho > 0].all()
    assert not sat[rho < 0].any()
    assert np.array_equal(stl.violated(phi, signals, timeline), ~sat)


def test_held_prev_reads_the_current_sample_at_the_start():
    """prev(x) with no initial value is x(i) at the first sample: its horizon is x's, not one less
    (found by the property below: a held prev of a future max)."""
    tl = Timeline.from_lengths([3], 1.0)
    ahead = Aggregate("max", X, Interval(0, 1), future=True)
    assert stl.future_horizon(PrevValue(ahead), tl) == 1
    assert stl.future_horizon(PrevValue(ahead, 0.0), tl) == 0


@settings(max_examples=examples(3))
@given(formulas(), batches())
def test_horizons_bound_what_a_sample_reads(phi, batch):
    """Changing samples after i + future_horizon or before i - past_depth never changes the value at i
    (where the horizon is inside the episode): the online monitor's delay and memory are enough."""
    timeline, signals, _ = batch
    h = stl.future_horizon(phi, timeline)
    p = stl.past_depth(phi, timeline)
    base = stl.robustness(phi, signals, timeline)
    pos = timeline.position()
    lengths = np.repeat(timeline.lengths, timeline.lengths)
    rng = np.random.default_rng(0)
    for i in range(0, timeline.n_states, 3):
        changed = {k: v.copy() for k, v in signals.items()}
        rows = np.arange(timeline.n_states)
        same_episode = timeline.episode_of_row() == timeline.episode_of_row()[i]
        outside = same_episode & ((rows > i + h) | ((rows < i - p) if p is not None else False))
        for v in changed.values():
            v[outside] = rng.normal(size=int(outside.sum()))
        if pos[i] + h < lengths[i]:
            assert stl.robustness(phi, changed, timeline)[i] == base[i]
    dec = stl.decided(phi, timeline)
    assert np.array_equal(dec, pos + h < lengths)


# ------------------------------------------------------------------------------------------- torch
@given(formulas(), batches(objects=True))
def test_torch_equals_numpy(phi, batch):
    """windows_torch gives the numpy values, objects and absences included."""
    timeline, signals, present = batch
    want = stl.robustness(phi, signals, timeline, present)
    got = stl.robustness(phi, {k: torch.tensor(v) for k, v in signals.items()}, timeline,
                         None if present is None else torch.tensor(present), backend="torch")
    np.testing.assert_allclose(got.numpy(), want, rtol=0, atol=1e-12)


def _brute_torch_window(x, offsets, lo, hi, op, future):
    """A window max/min/sum from torch.amax/amin/sum over the rows of each window (the subgradient oracle)."""
    rows = []
    n = x.shape[0]
    for e in range(len(offsets) - 1):
        s, f = int(offsets[e]), int(offsets[e + 1])
        for i in range(s, f):
            js = (list(range(i + lo, min(i + hi, f - 1) + 1)) if future
                  else list(range(max(i - hi, s), i - lo + 1)))
            idx = torch.tensor(js, dtype=torch.long)
            if op == "sum":
                rows.append(x[idx].sum() if js else x.new_zeros(()))
            elif not js:
                rows.append(x.new_tensor(-math.inf if op == "max" else math.inf))
            else:
                rows.append(x[idx].amax() if op == "max" else x[idx].amin())
    assert len(rows) == n
    return torch.stack(rows)


@settings(max_examples=examples(0.6))
@given(ragged(max_length=15), st.integers(0, 4), st.integers(0, 8), st.sampled_from(["max", "min", "sum"]),
       st.booleans())
def test_torch_window_gradients_match_brute_force(batch, lo, span, op, future):
    """Gradients of the torch kernels equal those of torch.amax/amin/sum over each window (no ties)."""
    offsets, v = batch
    weights = torch.tensor(np.random.default_rng(4).normal(size=len(v)))
    grads = []
    for fn in (lambda x: getattr(windows_torch, "window_" + op)(x, offsets, lo, lo + span, future=future),
               lambda x: _brute_torch_window(x, offsets, lo, lo + span, op, future)):
        x = torch.tensor(v, requires_grad=True)
        out = fn(x)
        finite = torch.isfinite(out)
        ((out[finite] * weights[finite]).sum() + 0 * x.sum()).backward()
        grads.append(x.grad.numpy())
    np.testing.assert_allclose(grads[0], grads[1], rtol=0, atol=1e-12)


def test_torch_since_until_gradients_flow_to_the_deciding_sample():
    """d rho / d x is the indicator of the one sample that decides the robustness (subgradient)."""
    tl = Timeline.from_lengths([6], 1.0)
    x = torch.tensor([0.3, 0.9, -0.2, 0.5, -0.7, 0.1], dtype=torch.float64, requires_grad=True)
    phi = Until(gt(X, -1), lt(X, -0.5), Interval(1, 4))  # at 0: min(x[0..3] + 1, 0.5 - x[4]) ... ->
    rho = stl.robustness(phi, {"x": x}, tl, backend="torch")
    rho[0].backward()
    ref = stl.reference_robustness(phi, {"x": x.detach().numpy()}, tl)
    assert rho[0].item() == pytest.approx(ref[0])
    grad = x.grad.numpy()
    assert np.count_nonzero(grad) == 1 and abs(grad).sum() == 1.0
    # the deciding sample: perturbing it moves rho[0] by the gradient, others do not move it
    k = int(np.flatnonzero(grad)[0])
    bumped = x.detach().numpy().copy()
    bumped[k] += 1e-6
    moved = stl.reference_robustness(phi, {"x": bumped}, tl)[0] - ref[0]
    assert moved == pytest.approx(grad[k] * 1e-6, abs=1e-12)


def test_not_and_or_implies_duality():
    """Not(Eventually p) == Always(Not p), also at the trace end (the identities are exact)."""
    tl = Timeline.from_lengths([4, 3], 1.0)
    x = {"x": np.array([0.2, -1.0, 0.5, 2.0, -0.3, 0.0, 1.0])}
    p = gt(X, 0)
    a = stl.robustness(Not(Eventually(p, Interval(0, 2))), x, tl)
    b = stl.robustness(Always(Not(p), Interval(0, 2)), x, tl)
    assert np.array_equal(a, b)
    a = stl.robustness(Not(And(p, lt(X, 1))), x, tl)
    b = stl.robustness(stl.Or(Not(p), Not(lt(X, 1))), x, tl)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("phi", [
    Always(stl.Implies(gt(X, 0.3), Eventually(lt(X, -0.2), Interval(0, 2.0))), Interval(0, 1.5)),
    Since(Compare(Aggregate("sum", X, Interval(0, 1.0)), ">", Var("y")), Once(gt(X, 0.5), Interval(0.5, 1.5)),
          Interval(0, 2.0)),
    Until(Compare(PrevValue(X, 0.0), "<", X), Historically(lt(Var("y"), 1.0), Interval(0, 1.0)), Interval(0.5, 2.5)),
])
def test_torch_gradient_of_robustness_matches_finite_differences(phi):
    """d(sum of robustness)/dx from autograd equals a central finite difference (seeded Gaussian signals:
    no ties, so every max/min is differentiable at the point)."""
    rng = np.random.default_rng(11)
    tl = Timeline.from_lengths([9, 14, 5], 0.5)
    x = rng.normal(size=tl.n_states)
    y = rng.normal(size=tl.n_states)

    def total(xv):
        rho = stl.robustness(phi, {"x": xv, "y": y}, tl)
        return float(np.where(np.isfinite(rho), rho, 0.0).sum())

    xt = torch.tensor(x, requires_grad=True)
    rho = stl.robustness(phi, {"x": xt, "y": torch.tensor(y)}, tl, backend="torch")
    torch.where(torch.isfinite(rho), rho, torch.zeros_like(rho)).sum().backward()
    eps = 1e-7
    fd = np.array([(total(x + eps * np.eye(len(x))[k]) - total(x - eps * np.eye(len(x))[k])) / (2 * eps)
                   for k in range(len(x))])
    np.testing.assert_allclose(xt.grad.numpy(), fd, rtol=0, atol=1e-5)
    assert np.abs(fd).sum() > 0  # the formula does depend on x
