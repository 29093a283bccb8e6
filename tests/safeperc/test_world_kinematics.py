"""kinematics.py: the exact one-step model and IDM."""

import numpy as np
import pytest

from rulebook.check.models import model
from safeperc.world.kinematics import advance, idm_acceleration
from tests.rulebook.test_check_models import z3_values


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


def test_advance_is_the_checkers_exact_model_on_random_states():
    """The simulator's step is `rulebook check --model exact`'s: on random states advance() equals the
    closed form of docs/world.md written out here (to the bit) and the checker's z3 terms (1e-12)."""
    rng = np.random.default_rng(3)
    v = np.concatenate([[0.0, 0.3, 12.0], rng.uniform(0, 30, 2000)])
    a = np.concatenate([[-6.0, -6.0, 0.0], rng.uniform(-8, 3, 2000)])
    dt = 0.1
    d, v_next = advance(v, a, dt)
    stops = v + a * dt < 0
    assert stops.sum() > 10 and (~stops).sum() > 10
    by_hand_d = np.where(stops, v * v / (2.0 * -np.where(stops, a, -1.0)), v * dt + 0.5 * a * dt * dt)
    assert np.array_equal(d, by_hand_d) and np.array_equal(v_next, np.where(stops, 0.0, v + a * dt))
    exact = model("exact")
    for k in range(0, 2003, 97):
        assert (float(v_next[k]), float(d[k])) == pytest.approx(z3_values(exact, float(v[k]), float(a[k]), dt),
                                                               rel=1e-12, abs=1e-12)
