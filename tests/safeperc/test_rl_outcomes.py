"""Episode outcomes on hand-made realizations: rule totals respect `over`, impact speed, distance."""

import numpy as np
import pytest

import rulebook
from safeperc.rl.outcomes import collided, distance_travelled, episode_outcome, impact_speed, rule_totals
from safeperc.world import loop


def _realization(v, a, d, obj_v, in_path=True):
    n = len(v)
    return {"ego.v": np.array(v, float), "ego.a": np.array(a, float), "obj.d": np.array(d, float).reshape(n, 1),
            "obj.v": np.array(obj_v, float).reshape(n, 1), "obj.in_path": np.full((n, 1), in_path),
            "obj.valid": np.ones((n, 1), bool), "obj.a_brake": np.full((n, 1), 6.0),
            "obj.vehicle": np.ones((n, 1), bool)}


def test_totals_follow_each_rules_over():
    """rules/examples/speed_limit.rb: `peak_overspeed` is `over max`; the per-state scores 1, 5, 2 total 5."""
    book = rulebook.load("rules/examples/speed_limit.rb")
    overs = [r.over for r in book.rules]
    assert "max" in overs and "sum" in overs
    scores = np.zeros((3, len(overs)))
    scores[:, :] = np.array([1.0, 5.0, 2.0])[:, None]
    assert rule_totals(scores, overs) == tuple(5.0 if o == "max" else 8.0 for o in overs)
    world = {"ego.v": np.array([10.0, 20.0, 12.0]), "ego.a": np.zeros(3), "obj.d": np.zeros((3, 1)),
             "obj.valid": np.zeros((3, 1), bool)}
    per_state = np.asarray(book.score(world))
    assert rule_totals(per_state, overs) == pytest.approx(tuple(book.total(world)))
    assert rule_totals(np.zeros((0, 2)), ["sum", "max"]) == (0.0, 0.0)


def test_impact_speed_is_the_closing_speed_at_first_contact():
    # gaps 5, 1, -0.5 (first collision at state 2: ego 8 m/s, object 3 m/s -> 5 m/s), -2
    r = _realization([10, 9, 8, 7], [-1, -1, -1, -1], [5, 1, -0.5, -2], [3, 3, 3, 3])
    assert collided(r) and impact_speed(r) == 5.0
    # the loop's one definition (world.loop.contact_states): a gap of exactly 0 is no contact, any
    # gap below it is (no tolerance), and a stopped ego creeping into a stopped object hits it at 0 m/s
    assert collided is loop.collided
    r = _realization([1, 0.5, 0], [-5, -5, 0], [0.2, 0.0, 0.0], [0, 0, 0])
    assert not collided(r) and impact_speed(r) == 0.0
    r = _realization([1, 0.5, 0], [-5, -5, 0], [0.2, 0.0, -0.005], [0, 0, 0])
    assert collided(r) and impact_speed(r) == 0.0
    # the loop's Collision record, when given, is the impact speed's source
    assert impact_speed(r, loop.Collision(2, 4.0, 3.0, 0)) == 3.0
    # an object outside the ego's path never collides
    r = _realization([10, 9], [0, 0], [-1, -2], [0, 0], in_path=False)
    assert not collided(r)


def test_distance_and_mean_speed_by_hand():
    # 10 m/s for 0.1 s: 1 m; then from 10 m/s at -2: 1 - 0.01 = 0.99 m; then stopped within the step:
    # 0.5 m/s at -10 stops after 0.05 s having moved 0.5^2 / 20 = 0.0125 m
    r = _realization([10, 10, 0.5], [0, -2, -10], [50, 49, 48], [0, 0, 0])
    assert distance_travelled(r, 0.1) == pytest.approx(1.0 + 0.99 + 0.0125)
    out = episode_outcome(r, np.zeros((3, 2)), ["sum", "max"], 0.1)
    assert out["mean_speed"] == pytest.approx((1.0 + 0.99 + 0.0125) / 0.3)
    assert out["states"] == 3 and out["totals"] == [0.0, 0.0] and out["collided"] is False
