"""kinematics.py: the exact one-step model and IDM."""

import numpy as np
import pytest

from safeperc.world.kinematics import advance, idm_acceleration


def test_constant_acceleration_step():
    d, v = advance(10.0, 2.0, 0.1)
    assert d == pytest.approx(10 * 0.1 + 0.5 * 2 * 0.01) and v == pytest.approx(10.2)


def test_stopping_inside_the_step_stays_stopped():
    d, v = advance(np.array([0.3, 0.0]), np.array([-6.0, -6.0]), 0.1)
    assert v.tolist() == [0.0, 0.0]
    assert d[0] == pytest.approx(0.3**2 / 12.0) and d[1] == 0.0


def test_negative_speed_is_refused():
    with pytest.raises(ValueError, match="speeds >= 0"):
        advance(-1.0, 0.0, 0.1)


def test_idm_free_road_and_close_leader():
    free = idm_acceleration(np.array([0.0, 10.0]), np.array([10.0, 10.0]), np.array([np.inf, np.inf]),
                            np.zeros(2), np.full(2, 2.0), np.full(2, 3.0))
    assert free[0] == pytest.approx(2.0) and free[1] == pytest.approx(0.0)
    close = idm_acceleration(np.array([10.0]), np.array([10.0]), np.array([5.0]), np.array([0.0]),
                             np.array([2.0]), np.array([3.0]))
    assert close[0] < -3.0
