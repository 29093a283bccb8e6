"""perception/tracker.py: confirmation, coasting, deletion, gating on odometry, and the cautious speed."""

import numpy as np
import pytest

from safeperc.perception.fusion import Measurements
from safeperc.perception.tracker import Tracker, TrackerSpec


def meas(gaps, lateral=None, speed=None, cls=None, sigma=0.1):
    gaps = np.asarray(gaps, dtype=np.float64)
    k = len(gaps)
    lat = np.zeros(k) if lateral is None else np.asarray(lateral, dtype=np.float64)
    spd = np.full(k, np.nan) if speed is None else np.asarray(speed, dtype=np.float64)
    sig = np.tile([sigma, sigma, 0.1], (k, 1))
    sig[~np.isfinite(spd), 2] = np.inf
    return Measurements(gaps, lat, spd, sig, np.zeros(k, np.int64) if cls is None else np.asarray(cls),
                        np.ones(k), np.full(k, -1))


def test_confirmed_after_two_hits_and_not_before():
    tr = Tracker(TrackerSpec())
    assert tr.update(meas([20.0]), 0.0) == []
    views = tr.update(meas([20.0]), 0.0)
    assert len(views) == 1 and views[0].gap == pytest.approx(20.0, abs=0.05)


def test_a_single_false_detection_never_becomes_a_track():
    tr = Tracker(TrackerSpec())
    tr.update(meas([8.0]), 0.0)
    for _ in range(5):
        assert tr.update(meas([]), 0.0) == []
    assert len(tr) == 0


def test_ego_odometry_keeps_a_standing_object_in_the_gate():
    """The ego drives at 15 m/s towards a standing car: gaps shrink 1.5 m per frame, yet it stays one
    track, its speed estimate converges to 0 and its position to the measured gap."""
    tr = Tracker(TrackerSpec())
    ids = set()
    for t in range(30):
        odo = 1.5 * t
        views = tr.update(meas([60.0 - odo]), odo)
        ids |= {v.track_id for v in views}
    assert ids == {0} and len(tr) == 1
    assert views[0].gap == pytest.approx(60.0 - 1.5 * 29, abs=0.05)
    assert abs(views[0].speed_estimate) < 0.2 and views[0].speed == 0.0


def test_coasting_through_misses_then_deletion():
    spec = TrackerSpec(max_coast=5)
    tr = Tracker(spec)
    for t in range(5):  # an object moving at 10 m/s (radar speed), ego standing
        tr.update(meas([10.0 + 1.0 * t], speed=[10.0]), 0.0)
    gaps = []
    for _ in range(5):
        (v,) = tr.update(meas([]), 0.0)
        gaps.append(v.gap)
        assert v.misses > 0
    assert np.allclose(np.diff(gaps), 1.0, atol=0.05)  # predicted with its velocity
    assert tr.update(meas([]), 0.0) == [] and len(tr) == 0


def test_gate_opens_a_second_track_for_a_far_measurement():
    tr = Tracker(TrackerSpec())
    tr.update(meas([20.0]), 0.0)
    tr.update(meas([20.0]), 0.0)
    views = tr.update(meas([20.0, 35.0]), 0.0)
    assert len(tr) == 2 and len(views) == 1  # the new one is tentative


def test_speed_without_radar_is_cautious():
    """A track born without a radar speed reports a speed shrunk towards 0 (the cautious c_i)."""
    tr = Tracker(TrackerSpec())
    for t in range(4):
        views = tr.update(meas([30.0 + 1.0 * t]), 0.0)  # moving away at 10 m/s, camera only
    assert 0.0 <= views[0].speed < views[0].speed_estimate


def test_same_input_same_tracks_and_reset():
    def run(tr):
        out = []
        for t in range(10):
            out.append([(v.track_id, v.gap, v.speed) for v in tr.update(meas([40.0 - t, 12.0], lateral=[0.0, 3.5]),
                                                                          0.0)])
        return out
    tr = Tracker()
    first = run(tr)
    tr.reset()
    assert run(tr) == first


def test_bad_specs_are_refused():
    with pytest.raises(ValueError, match="confirm_hits"):
        TrackerSpec(confirm_hits=4, confirm_window=3)
