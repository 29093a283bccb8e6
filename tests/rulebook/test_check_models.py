"""check/models.py: each one-step model has two forms, z3 terms (what a proof reasons about) and numpy
(what a counterexample is replayed with, and what the simulator steps with: safeperc's
kinematics.advance runs "exact"). Two forms must exist, since z3 terms cannot be evaluated on arrays
and numpy cannot be reasoned about; so they are checked against each other on random states."""

import numpy as np
import pytest
import z3

from rulebook.check.models import MODELS, model


def z3_values(step, v: float, a: float, dt: float) -> tuple[float, float]:
    """(next speed, distance) of `step`'s z3 terms at one concrete state, solved with its side conditions."""
    names = iter(range(10**6))
    side: list = []
    v_next, s = step.z3_step(z3.RealVal(v), z3.RealVal(a), z3.RealVal(dt),
                             lambda tag: z3.Real(f"{tag}_{next(names)}"), side)
    out_v, out_s = z3.Real("v_next"), z3.Real("s")
    solver = z3.Solver()
    solver.add(*side, out_v == v_next, out_s == s)
    assert solver.check() == z3.sat
    m = solver.model()
    # the terms are determined by the state: no second value satisfies them
    solver.add(z3.Or(out_v != m[out_v], out_s != m[out_s]))
    assert solver.check() == z3.unsat
    return tuple(float(m[x].as_fraction()) for x in (out_v, out_s))


def random_states(n: int, seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    v = np.round(rng.uniform(-5, 30, n), 3)  # some oncoming (v < 0): they integrate without the stop
    a = np.round(rng.uniform(-8, 3, n), 3)
    dt = rng.choice([0.05, 0.1, 0.25, 1.0], n)
    v[:4], a[:4] = [0.0, 0.3, 5.0, 0.0], [-6.0, -6.0, 0.0, 0.0]  # standing, stopping inside the step, cruising
    return list(zip(v.tolist(), a.tolist(), dt.tolist()))


@pytest.mark.parametrize("name", MODELS)
def test_z3_terms_and_numpy_agree_on_random_states(name):
    """For every model, the z3 step evaluated at a state equals the numpy step at that state (1e-12)."""
    step = model(name)
    states = random_states(60, 7)
    v, a = (np.array([s[i] for s in states]) for i in (0, 1))
    for k, (vk, ak, dtk) in enumerate(states):
        np_v, np_s = step.np_step(np.array([vk]), np.array([ak]), dtk)
        zv, zs = z3_values(step, vk, ak, dtk)
        assert (float(np_v[0]), float(np_s[0])) == pytest.approx((zv, zs), rel=1e-12, abs=1e-12), (name, k)
    stops = (v >= 0) & (v + a * np.array([s[2] for s in states]) < 0)
    assert stops.any() and (~stops).any() and (v < 0).any()  # the cases the models differ on are drawn


def test_the_models_differ_where_a_body_stops_inside_the_step():
    """0.3 m/s braking at 6 m/s^2 for 0.1 s stops after 0.05 s: exact 0.0075 m, semi-implicit 0, euler 0.03."""
    by_hand = {"exact": 0.3**2 / 12, "semi-implicit": 0.0, "euler": 0.03}
    for name, s in by_hand.items():
        v_next, dist = model(name).np_step(np.array([0.3]), np.array([-6.0]), 0.1)
        assert v_next[0] == 0.0 and dist[0] == pytest.approx(s, abs=1e-15)
        assert z3_values(model(name), 0.3, -6.0, 0.1) == pytest.approx((0.0, s), abs=1e-15)


def test_unknown_model_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown model `rk4`"):
        model("rk4")
