"""perception/stack.py + drive.py in the closed loop: perfect 2D boxes through radar + fusion + tracker
keep the ego out of contact, track the critical object to centimetres, never jump or lose it near d_0;
the stack is deterministic; a box on empty road is no object."""

import numpy as np
import pytest

import rulebook
from safeperc.perception.drive import GROUND_TRUTH, PERFECT_BOXES, drive
from safeperc.perception.fusion import FusionSpec, camera_measurements
from safeperc.perception.metrics import gap_errors, gap_jumps, lost_steps, nearest_in_path
from safeperc.perception.stack import TrackedPerception, perfect_boxes
from safeperc.world.loop import Episode, run_episode
from safeperc.world.rules import DEFAULT_RULES
from safeperc.world.scenarios import make_scenario


@pytest.fixture(scope="module")
def book():
    return rulebook.load(DEFAULT_RULES)


@pytest.mark.parametrize("family", ["stopped_vehicle", "ped_behind_parked", "cut_in"])
def test_perfect_boxes_through_the_stack_stop_short_and_track_tightly(book, family):
    scenarios = [make_scenario(family, "eval", s, book.params) for s in range(2)]
    for r in drive(book, scenarios, PERFECT_BOXES, steps=100):
        assert r.collision is None, (family, r.scenario.seed)
        assert nearest_in_path(r.realization).min() > 0.5
        g, err = gap_errors(r.realization, r.perceived_realization)
        assert len(err) > 20 and np.median(err) <= 0.2
        assert gap_jumps(r.realization, r.perceived_realization).max() <= 1.0
        assert lost_steps(r.realization, r.perceived_realization, horizon=20.0) <= 3


def test_a_standing_vehicle_at_the_standstill_gap_stays_tracked(book):
    """Behind a standing vehicle the ego stops d_0 short; for the last 30 steps the track is there
    every step, within 0.2 m of the true gap."""
    sc = make_scenario("stopped_vehicle", "eval", 1, book.params)
    (r,) = drive(book, [sc], PERFECT_BOXES, steps=200)
    g = nearest_in_path(r.realization)[-30:]
    p = nearest_in_path(r.perceived_realization)[-30:]
    assert np.allclose(g, book.params["d_0"], atol=0.3)
    assert np.abs(p - g).max() <= 0.2


def test_run_episode_with_tracked_perception_equals_drive(book):
    sc = make_scenario("lead_brake", "eval", 2, book.params)
    a = run_episode(book, sc, TrackedPerception(perfect_boxes), steps=40)
    (b,) = drive(book, [sc], PERFECT_BOXES, steps=40)
    assert all(np.array_equal(a.realization[k], b.realization[k]) for k in b.realization)
    again = run_episode(book, sc, TrackedPerception(perfect_boxes), steps=40)
    assert np.array_equal(a.perceived_realization["obj.d"], again.perceived_realization["obj.d"])


def test_ground_truth_drive_renders_nothing_and_scores_zero(book):
    (r,) = drive(book, [make_scenario("cut_in", "train", 0, book.params)], GROUND_TRUTH)
    assert r.violations.max() == 0.0 and r.tracks == ()


def test_a_box_on_empty_road_is_no_object(book):
    with Episode(book, make_scenario("empty_road", "eval", 0, book.params)) as ep:
        frame = ep.observe()
    n = frame.camera.resolution
    road_box = np.array([[n * 0.4, n * 0.6, n * 0.85, n * 0.98]])
    _, _, ok, _, _ = camera_measurements(frame, road_box, np.array([0]), FusionSpec())
    assert not ok[0]


def _frame_at(book, family, seed, t):
    """The frame of step t of a perfect-boxes episode (the stack drives it there)."""
    from safeperc.perception.stack import PerceptionStack
    from safeperc.perception.tracker import TrackerSpec
    from safeperc.world.loop import step_lockstep

    ep = Episode(book, make_scenario(family, "eval", seed, book.params))
    stack = PerceptionStack(tracker_spec=TrackerSpec(dt=float(book.params["dt"])))
    try:
        for _ in range(t):
            frame = ep.observe()
            step_lockstep([ep], [stack.update(frame, *perfect_boxes(frame))])
        return ep.observe()
    finally:
        ep.close()


def test_a_partly_hidden_object_takes_its_own_depth_and_a_loose_lateral(book):
    """lead_brake 70038 at 5.2 s: a parked car 22 m ahead in the second lane on the left is half hidden
    by an oncoming car at 13 m. Measured from all its box's pixels it took the oncoming car's depth
    (13.4 m) and became a phantom beside the lead; from its pixels outside the other boxes it gets its
    own, and its inner edge, under the nearer car's box, is flagged hidden (so is a far car's whose box
    begins where the lead truck's ends; the two nearest objects' are in view)."""
    frame = _frame_at(book, "lead_brake", 70038, 52)
    gap, lateral, ok, _, hidden = camera_measurements(frame, frame.boxes, frame.classes, FusionSpec())
    lateral_true = np.array([b.center[1] for b in frame.boxes3d])
    parked = int(np.argmin(np.abs(lateral_true - 6.5) + np.abs(frame.d - 22.4)))
    assert abs(frame.d[parked] - 22.4) < 0.5 and ok[parked]
    assert abs(gap[parked] - frame.d[parked]) < 0.3, (gap, frame.d)
    assert hidden[parked] and not hidden[frame.d < 15].any()
    seen = ok & ~hidden
    assert np.all(np.abs(gap[seen] - frame.d[seen]) < 0.3)
    assert np.all(np.abs(lateral[seen] - lateral_true[seen]) < 0.5)
    # the old reading (every pixel of the box) does take the occluder's depth: the case is a real one
    everything = FusionSpec(exclusive_fraction=np.inf)
    assert camera_measurements(frame, frame.boxes, frame.classes, everything)[0][parked] < 15.0


@pytest.mark.parametrize("seed", [70038, 70046])
def test_objects_beside_the_ego_are_not_placed_in_its_lane(book, seed):
    """The two lead_brake episodes (of 50) whose perceived gap jumped by more than 1 m: a vehicle beside
    the lead, partly behind it, was placed in the lane (docs/world.md). Now no jump, no phantom brake."""
    from safeperc.perception.metrics import jump_steps

    (r,) = drive(book, [make_scenario("lead_brake", "eval", seed, book.params)], PERFECT_BOXES, steps=100)
    _, jumps = jump_steps(r.realization, r.perceived_realization)
    assert r.collision is None and jumps.max() <= 1.0
    assert r.violations[:, 2:].sum() == 0.0  # r3, r4: nothing braked for
