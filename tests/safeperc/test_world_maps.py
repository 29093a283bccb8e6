"""maps.py: procedural maps are reproducible, cover the hand-made maps' ranges, and build and render."""

import numpy as np
import pytest

from safeperc.world import sample_frames
from safeperc.world.frames import FRAMES_PER_RANDOM_MAP
from safeperc.world.maps import MAPS, get_map, random_map


def test_random_maps_are_reproducible_and_named_by_their_seed():
    assert random_map(5) == random_map(5) == get_map("random-5")
    assert random_map(5).name == "random-5"
    assert random_map(5) != random_map(6)
    with pytest.raises(ValueError, match="random-<seed>"):
        get_map("random-x")
    with pytest.raises(ValueError, match=">= 0"):
        random_map(-1)


def test_random_maps_vary_everything_the_hand_made_maps_differ_in():
    maps = [random_map(s) for s in range(200)]
    lanes = {(m.n_forward, m.n_oncoming) for m in maps}
    assert {(MAPS["train"].n_forward, MAPS["train"].n_oncoming),
            (MAPS["eval"].n_forward, MAPS["eval"].n_oncoming)} <= lanes
    kinds = set().union(*(m.clutter_kinds for m in maps))
    assert kinds == {"tree", "pole", "building", "bush", "cone"}
    roads = np.array([m.road_color for m in maps])
    for hand in MAPS.values():  # both hand-made asphalt shades lie inside the random range
        assert roads.min(0).max() <= min(hand.road_color) and max(hand.road_color) <= roads.max(0).min()
    assert len({m.marking_color for m in maps}) > 50  # white and many yellows
    for m in maps:
        assert 1 <= m.n_forward <= 4 and 0 <= m.n_oncoming <= 3 and 2.9 <= m.lane_width <= 3.9
        assert all(0.0 <= c <= 1.0 for color in (m.road_color, m.ground_color, m.sky_color) for c in color)


def test_random_frames_come_from_several_maps_and_repeat_under_a_seed():
    n = FRAMES_PER_RANDOM_MAP + 3  # two maps
    a = list(sample_frames("random", n, seed=4))
    b = list(sample_frames("random", n, seed=4))
    assert len(a) == n and all(np.array_equal(x.rgb, y.rgb) and np.array_equal(x.boxes, y.boxes)
                               for x, y in zip(a, b))
    sky = [tuple(f.rgb[0, 0]) for f in a]  # the top-left pixel is sky: one colour per map
    assert sky[0] == sky[FRAMES_PER_RANDOM_MAP - 1] != sky[FRAMES_PER_RANDOM_MAP]
    assert sum(len(f.boxes) for f in a) >= n
