"""perception/radar.py: what the radar reports — range = gap straight ahead, field of view, occlusion,
range-rate sign, noise of the documented size, and the same scan for the same seed."""

import numpy as np
import pytest

from safeperc.perception.radar import RadarSpec, scan
from safeperc.world.schema import Box3D

CAR = (4.5, 1.8, 1.5)
EXACT = RadarSpec(sigma_range=0.0, range_noise_per_m=0.0, sigma_range_rate=0.0, sigma_azimuth_deg=0.0,
                  p_detect_vehicle=1.0, p_detect_pedestrian=1.0)


def car(x_gap: float, y: float = 0.0, v: float = 0.0) -> Box3D:
    return Box3D((x_gap + CAR[0] / 2, y, 0.75), CAR, v, 0)


def test_range_of_an_object_straight_ahead_is_its_gap_and_rate_is_relative_speed():
    s = scan(EXACT, [car(20.0, v=5.0)], np.zeros(1), ego_v=12.0, rng=np.random.default_rng(0))
    assert s.range.tolist() == [20.0] and s.azimuth.tolist() == [0.0]
    assert s.range_rate[0] == pytest.approx(5.0 - 12.0)


def test_field_of_view_and_range_limits():
    boxes = [car(120.0), car(120.0, y=30.0), car(40.0, y=20.0), car(-10.0), car(200.0)]
    s = scan(EXACT, boxes, np.zeros(5), 10.0, np.random.default_rng(0))
    # 120 m straight ahead: long zone; 120 m at 14 deg: outside both; 40 m at ~26 deg: mid zone;
    # behind the bumper and beyond 160 m: nothing
    assert sorted(s.actor.tolist()) == [0, 2]


def test_a_pedestrian_behind_a_van_gives_no_return():
    van = Box3D((12.0 + 2.6, -2.0, 1.1), (5.2, 2.0, 2.2), 0.0, 1)
    hidden = Box3D((15.0 + 0.2, -2.0, 0.85), (0.4, 0.5, 1.7), 0.0, 4)
    visible = Box3D((15.0 + 0.2, 1.5, 0.85), (0.4, 0.5, 1.7), 0.0, 4)
    s = scan(EXACT, [van, hidden, visible], np.zeros(3), 10.0, np.random.default_rng(0))
    assert sorted(s.actor.tolist()) == [0, 2]


def test_noise_has_the_documented_size_and_the_seed_fixes_it():
    spec = RadarSpec(p_detect_vehicle=1.0)
    boxes = [car(30.0)]
    rng = np.random.default_rng(7)
    samples = [scan(spec, boxes, np.zeros(1), 10.0, rng) for _ in range(2000)]
    r = np.array([s.range[0] for s in samples])
    rate = np.array([s.range_rate[0] for s in samples])
    assert abs(r.mean() - 30.0) < 0.01 and r.std() == pytest.approx(0.05 + 0.001 * 30, rel=0.1)
    assert rate.std() == pytest.approx(0.1, rel=0.1)
    a = scan(spec, boxes, np.zeros(1), 10.0, np.random.default_rng(3))
    b = scan(spec, boxes, np.zeros(1), 10.0, np.random.default_rng(3))
    assert a.range.tolist() == b.range.tolist()


def test_detection_probability_drops_returns():
    spec = RadarSpec(p_detect_pedestrian=0.5)
    ped = Box3D((10.2, 0.0, 0.85), (0.4, 0.5, 1.7), 0.0, 4)
    rng = np.random.default_rng(1)
    seen = np.mean([len(scan(spec, [ped], np.zeros(1), 5.0, rng)) for _ in range(2000)])
    assert seen == pytest.approx(0.5, abs=0.04)


def test_bad_specs_are_refused():
    with pytest.raises(ValueError, match="min_range"):
        RadarSpec(min_range=0.0)
    with pytest.raises(ValueError, match="probabilities"):
        RadarSpec(p_detect_vehicle=1.5)
