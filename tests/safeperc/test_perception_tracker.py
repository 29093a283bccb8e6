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


def returns(gaps, lateral=None, speed=None):
    from safeperc.perception.fusion import RadarReturns

    gaps = np.asarray(gaps, dtype=np.float64)
    k = len(gaps)
    lat = np.zeros(k) if lateral is None else np.asarray(lateral, dtype=np.float64)
    spd = np.full(k, np.nan) if speed is None else np.asarray(speed, dtype=np.float64)
    sig = np.tile([0.06, 0.2, 0.15], (k, 1))
    sig[~np.isfinite(spd), 2] = np.inf
    return RadarReturns(gaps, lat, spd, sig)


def with_returns(m, free):
    from dataclasses import replace

    return replace(m, unpaired=free)


def test_the_radar_keeps_a_braking_lead_tracked_through_camera_misses():
    """A lead 20 m ahead brakes at 6 m/s^2 (ego standing) and the camera stops seeing it: without the
    radar its track coasts at the old speed and is deleted; with the radar's returns (which no box took)
    it stays one track, measured, within 10 cm of the true gap and 0.5 m/s of the true speed."""
    truth = [(20.0 + 10.0 * 0.1 * t, 10.0) for t in range(10)]
    g, v = truth[-1]
    for _ in range(40):
        v = max(v - 0.6, 0.0)
        g += v * 0.1
        truth.append((g, v))
    for radar, expect in ((True, "kept"), (False, "lost")):
        tr = Tracker(TrackerSpec(radar_updates=radar, max_coast=8))
        for t, (g, v) in enumerate(truth):
            camera = meas([g], speed=[v]) if t < 10 else meas([])
            views = tr.update(with_returns(camera, returns([g], speed=[v]) if t >= 10 else None), 0.0)
        if expect == "kept":
            (view,) = views
            assert view.track_id == 0 and view.misses == 0
            assert abs(view.gap - truth[-1][0]) < 0.1 and abs(view.speed_estimate - truth[-1][1]) < 0.5
        else:
            assert views == []


def test_a_radar_return_never_opens_a_track_nor_updates_one_beside_it():
    tr = Tracker(TrackerSpec())
    for _ in range(5):  # returns only: nothing is tracked
        assert tr.update(with_returns(meas([]), returns([15.0], speed=[0.0])), 0.0) == []
    assert len(tr) == 0
    for _ in range(3):  # a car tracked at 15 m in the ego's lane
        tr.update(meas([15.0], lateral=[0.0]), 0.0)
    # a return at the same range 3.5 m to the side (a car in the next lane) does not measure it: it coasts
    (view,) = tr.update(with_returns(meas([]), returns([15.0], lateral=[3.5])), 0.0)
    assert view.misses == 1
    # a return at the car's range and bearing does
    (view,) = tr.update(with_returns(meas([]), returns([15.0], lateral=[0.3])), 0.0)
    assert view.misses == 0
    # nor does a return outside the range gate
    (view,) = tr.update(with_returns(meas([]), returns([19.0], lateral=[0.0])), 0.0)
    assert view.misses == 1


def test_a_return_off_the_centre_line_moves_the_track_to_the_object_it_measures():
    """A car parked beside the lane (centre 3.5 m left, 1.8 m wide: its nearest point 2.6 m left) that the
    camera placed at 1.5 m (in the lane) and then missed: its returns move the track out to 3.5 m; a
    return on the centre line (an object straddling it) says nothing of the lateral offset."""
    tr = Tracker(TrackerSpec())
    for _ in range(3):
        tr.update(meas([20.0], lateral=[1.5]), 0.0)
    for _ in range(10):
        (view,) = tr.update(with_returns(meas([]), returns([20.0], lateral=[2.6], speed=[0.0])), 0.0)
    assert view.misses == 0 and abs(view.lateral - 3.5) < 0.3
    tr = Tracker(TrackerSpec())
    for _ in range(3):
        tr.update(meas([20.0], lateral=[0.4]), 0.0)
    for _ in range(10):
        (view,) = tr.update(with_returns(meas([]), returns([20.0], lateral=[0.0], speed=[0.0])), 0.0)
    assert view.misses == 0 and abs(view.lateral - 0.4) < 0.05
