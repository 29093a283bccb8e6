"""Online monitoring equals offline evaluation, with memory bounded by the longest window."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rulebook.errors import BackendError, WorldError
from rulebook.temporal import stl
from rulebook.temporal.monitor import Monitor
from rulebook.temporal.objects import OnlineIdTracker, evaluate_on_world
from rulebook.temporal.stl import Always, Compare, Const, Eventually, Interval, Once, Var
from rulebook.temporal.timeline import Timeline
from tests.profiles import examples
from tests.rulebook.temporal_strategies import DT, formulas

X = Var("x")


def run_online(monitor: Monitor, x: np.ndarray, y: np.ndarray, present=None):
    """Feed (L, R[, M]) traces step by step; collect every decided value by (formula, sample)."""
    got: dict[str, dict[int, np.ndarray]] = {name: {} for name in monitor.formulas}
    decided_at: dict[str, dict[int, int]] = {name: {} for name in monitor.formulas}

    def collect(out, step):
        for name, d in out.items():
            for k, sample in enumerate(d.samples):
                assert int(sample) not in got[name], "a sample decided twice"
                got[name][int(sample)] = d.values[k]
                decided_at[name][int(sample)] = step

    for step in range(x.shape[0]):
        collect(monitor.step({"x": x[step], "y": y[step]}, None if present is None else present[step]), step)
        assert monitor.buffered_states() <= monitor.capacity
    collect(monitor.finish(), x.shape[0])
    return got, decided_at


@settings(max_examples=examples(1.5))
@given(formulas(), st.integers(1, 20), st.integers(1, 3), st.booleans(), st.integers(0, 2**32 - 1))
def test_online_equals_offline(phi, length, runs, objects, seed):
    """Every sample of every run is decided exactly once, at step i + horizon (or at finish), with the
    offline value bit for bit (window sums included); R parallel runs are one batch of R episodes."""
    timeline = Timeline.from_lengths([length] * runs, DT)
    assume(stl.past_depth(phi, timeline) is not None)
    rng = np.random.default_rng(seed)
    shape = (length, runs, 2) if objects else (length, runs)
    x = rng.integers(-4, 5, size=shape) / 4 if seed % 2 else rng.normal(size=shape) * 10.0 ** rng.integers(-3, 4)
    y = rng.normal(size=(length, runs))
    present = rng.random(shape) < 0.8 if objects else None
    monitor = Monitor({"phi": phi}, DT, n_runs=runs)
    got, decided_at = run_online(monitor, x, y, present)
    flat = lambda a: np.moveaxis(a, 1, 0).reshape(runs * length, *a.shape[2:])  # noqa: E731
    # presence applies to a formula that reads a per-object (2-D) signal; an ego-only one ignores it
    per_object = objects and "x" in stl.signal_names(phi)
    offline = stl.robustness(phi, {"x": flat(x), "y": flat(y)}, timeline, flat(present) if per_object else None)
    if per_object:
        offline = np.broadcast_to(offline, flat(x).shape)
    h = monitor.horizon["phi"]
    assert sorted(got["phi"]) == list(range(length))
    for i in range(length):
        expected = offline[i::length]
        online = got["phi"][i].reshape(expected.shape) if not per_object else np.broadcast_to(got["phi"][i],
                                                                                              expected.shape)
        mask = present[i] if per_object else np.ones(expected.shape, bool)
        np.testing.assert_array_equal(online[mask], expected[mask])
        assert decided_at["phi"][i] == (i + h if i + h < length else length)


def test_memory_is_bounded_by_the_longest_window():
    """A 3 s past window and a 2 s future window at dt = 0.1 s: the buffer holds 30 + 20 + 1 states
    per run, however long the runs are."""
    phi = Always(Once(Compare(X, ">", Const(0)), Interval(0, 3.0)), Interval(0, 2.0))
    monitor = Monitor({"phi": phi}, 0.1, n_runs=4)
    assert monitor.horizon["phi"] == 20 and monitor.depth["phi"] == 30
    assert monitor.capacity == 51
    rng = np.random.default_rng(0)
    for _ in range(500):
        monitor.step({"x": rng.normal(size=4)})
    assert monitor.buffered_states() == 51
    assert monitor._buffers["x"].shape == (51, 4)


def test_decided_after_the_horizon_only():
    """eventually[0, 1 s] at dt = 0.5 s: sample i is returned at step i + 2; nothing before."""
    monitor = Monitor({"e": Eventually(Compare(X, ">", Const(0)), Interval(0, 1.0))}, 0.5)
    assert monitor.step({"x": [-1.0]}) == {}
    assert monitor.step({"x": [-1.0]}) == {}
    out = monitor.step({"x": [2.0]})
    assert out["e"].samples.tolist() == [0] and out["e"].values.tolist() == [[2.0]]
    rest = monitor.finish()
    assert rest["e"].samples.tolist() == [1, 2] and rest["e"].values[:, 0].tolist() == [2.0, 2.0]


def test_monitor_refuses_what_it_cannot_do():
    with pytest.raises(BackendError, match="unbounded to the left"):
        Monitor({"o": Once(Compare(X, ">", Const(0)), Interval(0, math.inf))}, 0.1)
    monitor = Monitor({"p": Compare(X, ">", Const(0))}, 0.1, n_runs=2)
    with pytest.raises(WorldError, match="no signal `x`"):
        monitor.step({"y": [1.0, 2.0]})
    with pytest.raises(WorldError, match=r"`x` must have shape \(2,\)"):
        monitor.step({"x": [1.0, 2.0, 3.0]})
    with pytest.raises(WorldError, match="NaN or inf at step 0"):
        monitor.step({"x": [1.0, float("nan")]})
    monitor.finish()
    with pytest.raises(BackendError, match="step after finish"):
        monitor.step({"x": [1.0, 2.0]})


def test_boolean_monitor():
    monitor = Monitor({"p": Compare(X, "<", Const(0))}, 0.1, semantics="satisfied")
    assert monitor.step({"x": [0.0]})["p"].values.tolist() == [[False]]


def _shuffled_runs(rng, runs, length, universe, slots, here_p=0.6):
    """Per step and run: a random subset of the universe's ids in random slots, obj.d per id."""
    d_by_id = rng.normal(size=(length, runs, universe))
    ids = np.zeros((length, runs, slots), dtype=np.int64)
    valid = np.zeros((length, runs, slots), dtype=bool)
    d = np.full((length, runs, slots), np.nan)  # invalid slots hold garbage
    for k in range(length):  # the test builds its world with loops; the code under test does not
        for r in range(runs):
            chosen = rng.permutation(np.flatnonzero(rng.random(universe) < here_p))[:slots]
            ids[k, r, :len(chosen)] = chosen + 100
            valid[k, r, :len(chosen)] = True
            d[k, r, :len(chosen)] = d_by_id[k, r, chosen]
    return ids, valid, d


@settings(max_examples=examples(0.6))
@given(formulas(names=("obj.d", "y"), max_leaves=5), st.integers(1, 15), st.integers(1, 3), st.integers(0, 2**32 - 1),
       st.booleans())
def test_online_tracking_by_id_equals_offline(phi, length, runs, seed, tight):
    """Slots reshuffled every step, objects coming and going: the monitor, told `obj.id`, gives per slot
    what evaluate_on_world gives offline (each run one episode), bit for bit. `tight`: as few columns
    as the runs need, so columns are reused after an object's absence outlasts the buffer."""
    timeline = Timeline.from_lengths([length] * runs, DT)
    assume(stl.past_depth(phi, timeline) is not None)
    rng = np.random.default_rng(seed)
    universe, slots = 5, 3
    ids, valid, d = _shuffled_runs(rng, runs, length, universe, slots)
    y = rng.normal(size=(length, runs))
    monitor = Monitor({"phi": phi}, DT, n_runs=runs, max_objects=slots if tight else universe)
    got = {}
    try:
        for k in range(length):
            out = monitor.step({"obj.d": d[k], "y": y[k]}, valid[k], ids=ids[k])
            got.update({int(s): v for s, v in zip(out["phi"].samples, out["phi"].values)} if "phi" in out else {})
        out = monitor.finish()
        got.update({int(s): v for s, v in zip(out["phi"].samples, out["phi"].values)} if "phi" in out else {})
    except WorldError as err:  # a tight monitor may run out of columns: that must be said, by name
        assert tight and "max_objects" in str(err)
        return
    flat = lambda a: np.moveaxis(a, 1, 0).reshape(runs * length, *a.shape[2:])  # noqa: E731
    world = {"time.t": timeline.t, "time.episode": timeline.episode_of_row(), "obj.id": flat(ids),
             "obj.valid": flat(valid), "obj.d": np.nan_to_num(flat(d)), "y": flat(y)}
    offline = evaluate_on_world(phi, world, dt=DT)["values"]
    offline = np.broadcast_to(offline[:, None] if offline.ndim == 1 else offline, (runs * length, slots))
    for i in range(length):
        online = np.broadcast_to(got[i] if got[i].ndim == 2 else got[i][:, None], (runs, slots))
        np.testing.assert_array_equal(online[valid[i]], offline[i::length][valid[i]])


def test_tracker_reuses_a_column_only_after_the_buffer_forgot_its_object():
    """Car 1 leaves; car 2 arrives one step later and must not take car 1's column while the buffer
    (3 states) still holds car 1's samples; after 3 steps of absence it may."""
    tracker = OnlineIdTracker(n_runs=1, columns=2, retention=3)
    present = np.array([[True]])
    assert tracker.assign(np.array([[1]]), present, 0).tolist() == [[0]]
    assert tracker.assign(np.array([[2]]), present, 1).tolist() == [[1]]  # column 0 still holds car 1
    assert tracker.assign(np.array([[3]]), present, 3).tolist() == [[0]]  # car 1 gone for 3 steps
    with pytest.raises(WorldError, match="more than max_objects = 2"):
        tracker.assign(np.array([[4, 5]]), np.array([[True, True]]), 4)
    with pytest.raises(WorldError, match=r"`obj.id` holds id 7 twice in run 0 at step 5"):
        tracker.assign(np.array([[7, 7]]), np.array([[True, True]]), 5)


def test_ids_need_max_objects():
    monitor = Monitor({"p": Compare(Var("obj.d"), ">", Const(0))}, 0.1)
    with pytest.raises(WorldError, match="max_objects"):
        monitor.step({"obj.d": np.zeros((1, 2))}, np.ones((1, 2), bool), ids=np.array([[1, 2]]))
