"""schema.py: 3D boxes -> rule inputs, against hand-computed answers, and accepted by the real rule file."""

import numpy as np
import pytest

import rulebook
from safeperc.world.actors import CLASSES, PEDESTRIAN_CLASS, VEHICLE_TYPES
from safeperc.world.schema import PAD_D, Box3D, LaneFrame, boxes_to_state, stack_states, world_state

LANE = LaneFrame(lane_width=3.5, ego_length=4.5)
CAR = CLASSES.index("car")


def car(x_rear, y=0.0, v=0.0):
    return Box3D((x_rear + 2.25, y, 0.75), (4.5, 1.8, 1.5), v, CAR)


def test_a_car_ahead_in_lane():
    s = boxes_to_state([car(10.0, v=5.0)], LANE, 4)
    assert s["obj.d"][0] == pytest.approx(10.0)
    assert s["obj.v"][0] == 5.0
    assert s["obj.a_brake"][0] == VEHICLE_TYPES[CAR].a_brake
    assert s["obj.vehicle"][0] and s["obj.in_path"][0] and s["obj.valid"][0]
    assert not s["obj.valid"][1:].any()


@pytest.mark.parametrize("box, expected", [
    (car(8.0, y=3.5), False),  # next lane: |3.5| - 0.9 = 2.6 >= 1.75
    (car(8.0, y=2.6), True),  # overlaps the lane edge: 2.6 - 0.9 = 1.7 < 1.75
    (car(-10.0), False),  # behind the ego
    (car(-3.0), True),  # overlapping the ego, centre (-0.75) ahead of the ego's centre (-2.25): collision
    (Box3D((12.0, -2.0, 0.9), (0.45, 0.6, 1.8), 0.0, PEDESTRIAN_CLASS), True),  # 2.0 - 0.3 = 1.7 < 1.75
    (Box3D((12.0, -2.1, 0.9), (0.45, 0.6, 1.8), 0.0, PEDESTRIAN_CLASS), False),  # 1.8: on the line, out
])
def test_lane_overlap_and_ahead_decide_in_path(box, expected):
    s = boxes_to_state([box], LANE, 2)
    assert bool(s["obj.in_path"][0]) is expected
    assert s["obj.d"][0] == pytest.approx(box.center[0] - box.size[0] / 2)
    assert bool(s["obj.vehicle"][0]) is (box.cls != PEDESTRIAN_CLASS)


def test_in_path_slots_come_first():
    s = boxes_to_state([car(5.0, y=3.5), car(40.0), car(-10.0), car(20.0)], LANE, 4)
    assert s["obj.in_path"].tolist() == [True, True, False, False]
    assert s["obj.d"].tolist() == [20.0, 40.0, -10.0, 5.0]


def test_padding_is_finite_and_invalid():
    s = boxes_to_state([], LANE, 3)
    assert not s["obj.valid"].any() and not s["obj.in_path"].any()
    assert (s["obj.d"] == PAD_D).all() and np.isfinite(s["obj.a_brake"]).all()


def test_truncation_keeps_in_path_objects():
    many = [car(5.0 + 10 * i, y=3.5) for i in range(5)] + [car(60.0)]
    s = boxes_to_state(many, LANE, 2)
    assert s["obj.in_path"][0] and s["obj.d"][0] == pytest.approx(60.0)
    assert s["obj.d"][1] == pytest.approx(5.0)  # then the nearest out-of-path one


def test_stack_shapes_and_the_rule_file_accepts_it():
    states = [world_state(10.0, -1.0, [car(30.0, v=10.0)], LANE, 4), world_state(9.9, 0.0, [], LANE, 4)]
    world = stack_states(states)
    assert world["ego.v"].shape == (2,) and world["obj.d"].shape == (2, 4)
    book = rulebook.load("rules/paper.rb")
    scores = book.score(world)
    assert scores.shape == (2, len(book.rule_names))
    assert book.control(world).shape == (2,)


def test_bad_boxes_are_refused():
    with pytest.raises(ValueError, match="class"):
        Box3D((1, 0, 0), (1, 1, 1), 0.0, len(CLASSES))
    with pytest.raises(ValueError, match="positive"):
        Box3D((1, 0, 0), (0, 1, 1), 0.0, 0)
    with pytest.raises(ValueError, match="max_objects"):
        boxes_to_state([], LANE, 0)


def test_slot_order_is_the_order_boxes_fill_the_slots():
    """`slot_order`, the one home of the slot key (the loop's collision record, the env's action rows
    and the attribution read it): in-path first, then nearest; equal keys keep their input order."""
    from safeperc.envs import encode_boxes
    from safeperc.world.schema import slot_order

    boxes = [car(5.0, y=3.5), car(40.0), car(-10.0), car(20.0), car(40.0, v=3.0)]
    assert slot_order(boxes, LANE, 5) == [3, 1, 4, 2, 0]  # ties (the two cars at 40 m) keep their order
    assert slot_order(boxes, LANE, 2) == [3, 1] and slot_order([], LANE, 3) == []
    s = boxes_to_state(boxes, LANE, 5)
    assert s["obj.v"].tolist() == [0.0, 0.0, 3.0, 0.0, 0.0]
    rows = encode_boxes(boxes, 3, LANE)
    assert rows[:, 1].tolist() == [boxes[i].center[0] for i in (3, 1, 4)]


def test_an_empty_world_is_all_padding():
    from safeperc.world.schema import EGO_KEYS, OBJECT_KEYS, empty_world

    w = empty_world(2, 3)
    assert tuple(w) == (*EGO_KEYS, *OBJECT_KEYS)
    assert (w["obj.d"] == PAD_D).all() and not w["obj.valid"].any() and w["obj.valid"].dtype == bool
    assert w["ego.v"].shape == (2,) and w["obj.a_brake"].shape == (2, 3) and (w["ego.v"] == 0).all()
    assert all(np.array_equal(w[k][0], v) for k, v in boxes_to_state([], LANE, 3).items())
