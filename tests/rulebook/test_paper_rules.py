"""rules/paper.rb against states computed by hand from the paper's formulas (section IV-C, IV-D).

Defaults: a_brake 3, a_min 6, a_max 2, tau 1, eps 0, r 0.5, v_lim 15, dt 0.1. Each case is one state:
ego (v, a) and objects (d, v, a_brake, vehicle, in_path, valid).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import rulebook

BOOK = rulebook.load("rules/paper.rb")
LEAD = (20.0, 10.0, 3.0, True, True, True)  # vehicle 20 m ahead at the ego's speed

# (name, ego v, ego a, objects, expected [r1, r2, r3, r4], expected CTRL)
CASES = [
    # c = max(0, 100/6 - 100/6) = 0; far: 20 > 0 + 10 + 1.5; v_max = sqrt(6 (20 + 100/6)) = sqrt(220);
    # a_target = min(2, (sqrt(220) - 0.3 - 10) / 0.1) = 2; r4 = 0.5 - 0/2
    ("cruising behind a lead", 10.0, 0.0, [LEAD], [0, 0, 0, 0.5], 2.0),
    ("braking for nothing", 10.0, -1.0, [LEAD], [0, 0, 1.0, 1.0], 2.0),
    # pedestrian 5 m ahead: c = 100/6; r2 = 100/6 - 5; not far -> r3 = r4 = 0;
    # CTRL = min(2, (sqrt(30) - 0.3 - 10) / 0.1) = -48.2 -> clipped to -6
    ("pedestrian close ahead", 10.0, -6.0, [(5.0, 0.0, 3.0, False, True, True)], [0, 100 / 6 - 5, 0, 0], -6.0),
    # d < eps = 0: r1 = v^2 = 16; c = 16/6; r2 = 16/6 + 0.5
    ("collision", 4.0, -6.0, [(-0.5, 0.0, 3.0, True, True, True)], [16.0, 16 / 6 + 0.5, 0, 0], -6.0),
    # empty road: a_target = min(2, (15 - 14.9) / 0.1) = 1; r4 = 0.5 - 0.2 / 1
    ("empty road, weak acceleration", 14.9, 0.2, [], [0, 0, 0, 0.3], 1.0),
    # an adjacent-lane object is not in O: braking is unnecessary (r3 = 2), r4 = 0.5 + 2/2
    ("distractor in the next lane", 10.0, -2.0, [(1.0, 0.0, 3.0, False, False, True)], [0, 0, 2.0, 1.5], 2.0),
    # a padded (invalid) slot is ignored entirely
    ("padding is ignored", 14.9, 0.2, [(-5.0, 0.0, 3.0, True, True, False)], [0, 0, 0, 0.3], 1.0),
    # over the limit with an object ahead: CTRL = -a_min
    ("over the limit", 16.0, -6.0, [(200.0, 16.0, 3.0, True, True, True)], [0, 0, 6.0, None], -6.0),
]


def _world(v, a, objects):
    m = max(1, len(objects))
    cols = list(zip(*objects)) if objects else [(0.0,), (0.0,), (1.0,), (False,), (False,), (False,)]
    keys = ["obj.d", "obj.v", "obj.a_brake", "obj.vehicle", "obj.in_path", "obj.valid"]
    world = {"ego.v": np.array([v]), "ego.a": np.array([a])}
    for key, col in zip(keys, cols):
        dtype = bool if key in ("obj.vehicle", "obj.in_path", "obj.valid") else float
        world[key] = np.array([col], dtype=dtype).reshape(1, m)
    return world


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
@pytest.mark.parametrize("name, v, a, objects, expected, ctrl", CASES, ids=[c[0] for c in CASES])
def test_paper_rules_by_hand(name, v, a, objects, expected, ctrl, backend):
    world = _world(v, a, objects)
    scores = BOOK.score(world, backend=backend)
    scores = scores.numpy() if hasattr(scores, "numpy") else scores
    for k, e in enumerate(expected):
        if e is not None:
            assert scores[0, k] == pytest.approx(e, abs=1e-9), BOOK.rule_names[k]
    command = BOOK.control(world, backend=backend)
    assert float(command[0]) == pytest.approx(ctrl, abs=1e-9)


def test_over_the_limit_progress_uses_a_target():
    """v = 16 > v_lim with a far lead: a_target = min(2, (v_max - 0.3 - 16) / 0.1) > 0, r4 = 0.5 + 6/a_target."""
    world = _world(16.0, -6.0, [(200.0, 16.0, 3.0, True, True, True)])
    v_max = math.sqrt(6 * (200 + 256 / 6))
    a_target = min(2.0, (v_max - 0.3 - 16) / 0.1)
    assert BOOK.score(world)[0, 3] == pytest.approx(max(0.5 + 6 / a_target, 0))


def test_realization_total_sums_states():
    world = {k: np.concatenate([v, v]) for k, v in _world(10.0, -1.0, [LEAD]).items()}
    assert BOOK.total(world).tolist() == pytest.approx([0, 0, 2.0, 2.0])
