"""rules/examples/: each example rule against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

import rulebook


def test_speed_limit():
    book = rulebook.load("rules/examples/speed_limit.rb")
    v_lim = 50 / 3.6
    world = {"ego.v": np.array([10.0, v_lim + 3.0, v_lim + 0.5]), "ego.a": np.zeros(3),
             "obj.d": np.zeros((3, 0)), "obj.valid": np.zeros((3, 0), bool)}
    assert book.score(world)[:, 0] == pytest.approx([0.0, 2.0, 0.0])
    assert book.total(world) == pytest.approx([2.0, 3.0])  # overspeed summed, peak_overspeed a max


def test_headway():
    book = rulebook.load("rules/examples/headway.rb")
    # ego 10 m/s: gap needed 2 + 2 * 10 = 22 m. Leads at 12 m (missing 10 m) and 30 m; a car in the
    # next lane at 5 m does not count.
    world = {"ego.v": np.array([10.0]), "ego.a": np.zeros(1), "obj.d": np.array([[12.0, 30.0, 5.0]]),
             "obj.v": np.array([[8.0, 10.0, 0.0]]), "obj.vehicle": np.array([[True, True, True]]),
             "obj.in_path": np.array([[True, True, False]]), "obj.valid": np.ones((1, 3), bool)}
    assert book.score(world)[0].tolist() == pytest.approx([10.0, 2.0])  # closing at 10 - 8


def test_pedestrian_clearance():
    book = rulebook.load("rules/examples/pedestrian_clearance.rb")
    # ego 8 m/s, v_walk 3: excess 5, squared 25. A pedestrian on the path centre (weight 2), one at
    # lateral 2 m (weight 1), one beyond the zone (25 m) and a car: 2*25 + 25.
    world = {"ego.v": np.array([8.0]), "ego.a": np.zeros(1), "obj.d": np.array([[10.0, 5.0, 25.0, 3.0]]),
             "obj.lateral": np.array([[0.2, -2.0, 0.0, 0.0]]), "obj.kind": np.array([["pedestrian", "pedestrian",
                                                                                   "pedestrian", "car"]]),
             "obj.valid": np.ones((1, 4), bool)}
    assert book.score(world)[0].tolist() == pytest.approx([75.0, 2.0])
    assert book.compare([0.0, 5.0], [1.0, 0.0]).value == "better"
