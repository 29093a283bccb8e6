"""Objects through time: temporal operators follow an object by `obj.id`, not by slot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rulebook.errors import WorldError
from rulebook.temporal import stl
from rulebook.temporal.objects import evaluate_on_world, track_objects
from rulebook.temporal.stl import Compare, Const, Interval, Once, Prev, PrevValue, Var
from rulebook.temporal.timeline import Timeline

D = Var("obj.d")


def swapping_world():
    """Two cars that swap slots every state; car 7 closes in (d: 5, 4, 3), car 9 stays at 20."""
    return {
        "time.t": np.array([0.0, 0.1, 0.2]),
        "obj.id": np.array([[7, 9], [9, 7], [7, 9]]),
        "obj.valid": np.ones((3, 2), dtype=bool),
        "obj.d": np.array([[5.0, 20.0], [20.0, 4.0], [3.0, 20.0]]),
    }


def test_prev_follows_the_object_not_the_slot():
    """d - prev(d) per object is -1 for car 7 and 0 for car 9, in whatever slot they are."""
    world = swapping_world()
    phi = Compare(PrevValue(D), ">", D)  # robustness prev(d) - d: how much the gap shrank
    out = evaluate_on_world(phi, world)["values"]
    assert out.tolist() == [[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]


def test_absent_objects_are_skipped():
    """Car 7 leaves at state 1 and comes back at state 2: prev at state 2 sees no previous sample of car 7
    (first-state value), `once` over the last 0.2 s sees states 0 and 2 only."""
    world = {
        "time.t": np.array([0.0, 0.1, 0.2]),
        "obj.id": np.array([[7, 9], [9, 0], [7, 9]]),
        "obj.valid": np.array([[True, True], [True, False], [True, True]]),
        "obj.d": np.array([[5.0, 20.0], [20.0, -99.0], [3.0, 20.0]]),
    }
    prev_gap = evaluate_on_world(Compare(PrevValue(D, initial=100.0), ">", Const(0)), world)["values"]
    assert prev_gap[2].tolist() == [100.0, 20.0]  # car 7 was absent at state 1
    near = evaluate_on_world(Once(Compare(D, "<", Const(4.5)), Interval(0, 0.2)), world)["values"]
    assert near[2].tolist() == [1.5, -15.5]
    weak = evaluate_on_world(Prev(Compare(D, "<", Const(4.5))), world)["values"]
    assert weak[2, 0] == np.inf  # weak previous: no previous sample of car 7


def test_missing_ids_are_an_error_naming_obj_id():
    world = swapping_world()
    del world["obj.id"]
    with pytest.raises(WorldError, match="needs `obj.id`"):
        evaluate_on_world(Once(Compare(D, "<", Const(4)), Interval(0, 0.1)), world)
    # a formula of the current state alone needs no ids
    assert evaluate_on_world(Compare(D, "<", Const(4)), world)["values"].shape == (3, 2)


def test_duplicate_ids_at_one_state_are_refused():
    world = swapping_world()
    world["obj.id"] = np.array([[7, 7], [9, 7], [7, 9]])
    with pytest.raises(WorldError, match=r"`obj.id` holds id 7 twice at row 0"):
        track_objects(world, Timeline.from_lengths([3], 0.1))


def test_ids_are_per_episode():
    """The same id in two episodes is two objects: nothing flows between realizations."""
    world = {
        "time.t": np.array([0.0, 0.1, 0.0, 0.1]), "time.episode": np.array([0, 0, 1, 1]),
        "obj.id": np.array([[1], [1], [1], [1]]), "obj.valid": np.ones((4, 1), dtype=bool),
        "obj.d": np.array([[1.0], [2.0], [3.0], [4.0]]),
    }
    out = evaluate_on_world(Compare(PrevValue(D, initial=0.0), ">", Const(0)), world)["values"]
    assert out[:, 0].tolist() == [0.0, 1.0, 0.0, 3.0]


@given(st.integers(0, 2**32 - 1), st.integers(1, 3), st.integers(1, 4))
def test_tracking_equals_evaluating_each_object_alone(seed, episodes, slots):
    """Shuffled slots + tracking == evaluating each object's own trace (its present samples) alone."""
    rng = np.random.default_rng(seed)
    lengths = rng.integers(1, 8, size=episodes)
    timeline = Timeline.from_lengths(lengths, 0.5)
    n = timeline.n_states
    universe = 5
    d_by_id = rng.normal(size=(n, universe))
    here = rng.random((n, universe)) < 0.6
    ids = np.zeros((n, slots), dtype=np.int64)
    valid = np.zeros((n, slots), dtype=bool)
    d = np.zeros((n, slots))
    for r in range(n):  # the test builds its world with loops; the code under test does not
        chosen = rng.permutation(np.flatnonzero(here[r]))[:slots]
        ids[r, :len(chosen)] = chosen
        valid[r, :len(chosen)] = True
        d[r, :len(chosen)] = d_by_id[r, chosen]
    world = {"time.t": timeline.t, "time.episode": timeline.episode_of_row(), "obj.id": ids, "obj.valid": valid,
             "obj.d": d}
    phi = stl.Since(Compare(D, ">", Const(-1.0)), Compare(PrevValue(D), "<", D), Interval(0, 1.0))
    got = evaluate_on_world(phi, world, dt=0.5)["values"]
    shown = np.zeros((n, universe), dtype=bool)
    shown[np.nonzero(valid)[0], ids[valid]] = True
    alone = stl.reference_robustness(phi, {"obj.d": d_by_id}, timeline, shown)
    rows, cols = np.nonzero(valid)
    np.testing.assert_allclose(got[rows, cols], alone[rows, ids[rows, cols]], rtol=0, atol=1e-12)
