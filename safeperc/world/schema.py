"""3D boxes -> the rulebook world schema. The one place where "an object" becomes rule inputs.

Data flow: the closed loop (loop.py) calls `boxes_to_state` twice per step with the same function:
on the ground-truth boxes (what the rules judge) and on the perceived boxes (what the controller
sees). A detector's 3D fusion (2D box + depth + radar speed -> `Box3D`, see
`camera.box_from_detection`) feeds the same function, so perception errors reach the controller
exactly the way real objects reach the rules. `stack_states` turns per-step states into the
(N,)/(N, M) dict that `book.score` and `book.control` take.

Ego frame of a `Box3D`: origin on the road surface at the middle of the ego's front bumper, x forward
along the lane, y to the left, z up. The ego always drives on its lane's centre line, so its lane is
|y| <= lane_width / 2 in this frame.

Schema (rules/paper.rb): for each of M object slots
  obj.d        gap from the ego's front bumper to the object's rear along the lane (m) = cx - length/2
  obj.v        the object's signed speed along the lane (m/s; < 0 means oncoming)
  obj.a_brake  its maximum braking (m/s^2), taken from its class (actors.class_type)
  obj.vehicle  its class is a vehicle type
  obj.in_path  its lateral extent overlaps the ego's lane AND its centre is ahead of the ego's centre
               (so an object the ego has driven into, d < 0, still counts until the ego passes it)
  obj.valid    the slot holds an object
Padding slots (valid = False) hold finite sentinels, never NaN/inf: d = PAD_D, v = 0, a_brake = 10,
vehicle = in_path = False.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safeperc.world.actors import CLASSES, class_type

PAD_D: float = 1.0e6  # "nothing there": far beyond any clearance, yet finite so masked sums stay finite
PAD_A_BRAKE: float = 10.0
# The schema's one key list: each object field with the value of an empty (padding) slot
OBJECT_PADDING: dict[str, float | bool] = {"obj.d": PAD_D, "obj.v": 0.0, "obj.a_brake": PAD_A_BRAKE,
                                           "obj.vehicle": False, "obj.in_path": False, "obj.valid": False}
OBJECT_KEYS: tuple[str, ...] = tuple(OBJECT_PADDING)
EGO_KEYS: tuple[str, ...] = ("ego.v", "ego.a")


@dataclass(frozen=True)
class Box3D:
    """An object as a 3D box in the ego frame (module docstring), ground truth or perceived.

    A detector builds one from a 2D box, the depth under it and a radar speed
    (`camera.box_from_detection`); the simulator builds them from actor states.
    """

    center: tuple[float, float, float]  # (x forward, y left, z up) of the box centre (m)
    size: tuple[float, float, float]  # (length along x, width along y, height) (m)
    speed: float  # signed speed along the lane (m/s)
    cls: int  # index into CLASSES
    score: float = 1.0  # detector confidence (the paper's p_i); 1 for ground truth

    def __post_init__(self) -> None:
        if not 0 <= self.cls < len(CLASSES):
            names = ", ".join(CLASSES)
            raise ValueError(f"Box3D class {self.cls} is outside 0..{len(CLASSES) - 1} ({names})")
        if min(self.size) <= 0:
            raise ValueError(f"Box3D size must be positive, got {self.size}")

    @property
    def class_name(self) -> str:
        return CLASSES[self.cls]

    @property
    def gap(self) -> float:
        """obj.d: distance from the ego's front bumper to this box's rear face along the lane (m)."""
        return self.center[0] - self.size[0] / 2


@dataclass(frozen=True)
class LaneFrame:
    """What the schema needs to know about the ego and its lane."""

    lane_width: float  # m
    ego_length: float  # m; "ahead" means ahead of the ego's centre, -ego_length/2 in the ego frame


def in_path(box: Box3D, lane: LaneFrame) -> bool:
    """obj.in_path of one box (module docstring)."""
    overlaps_lane = abs(box.center[1]) - box.size[1] / 2 < lane.lane_width / 2
    return bool(overlaps_lane and box.center[0] > -lane.ego_length / 2)


def slot_order(boxes: Sequence[Box3D], lane: LaneFrame, max_objects: int) -> list[int]:
    """Which box fills each slot of `boxes_to_state`: indices into `boxes`, in-path boxes first, then
    nearest `obj.d` first (a stable sort: ties keep their order), at most max_objects of them."""
    return sorted(range(len(boxes)), key=lambda i: (not in_path(boxes[i], lane), boxes[i].gap))[:max_objects]


def padded_objects(shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Object arrays of `shape` ((M,) one state, (N, M) a realization) holding only padding slots."""
    return {key: np.full(shape, pad) for key, pad in OBJECT_PADDING.items()}


def boxes_to_state(boxes: Sequence[Box3D], lane: LaneFrame, max_objects: int,
                   slots: Sequence[int] | None = None) -> dict[str, np.ndarray]:
    """One state's object arrays, each of shape (max_objects,).

    Slots are filled in `slot_order`: in-path objects first, then nearest `obj.d` first; when there are
    more boxes than slots, the farthest out-of-path boxes are the ones dropped (they cannot affect any rule).
    `slots`: `slot_order(boxes, lane, max_objects)` when the caller has it already (the loop records it).
    """
    if max_objects < 1:
        raise ValueError(f"max_objects must be >= 1, got {max_objects}")
    ordered = [boxes[i] for i in (slot_order(boxes, lane, max_objects) if slots is None else slots)]
    state = padded_objects((max_objects,))
    n = len(ordered)
    kinds = [class_type(box.cls) for box in ordered]
    # one slice assignment per field (the loop builds two states per step; per-slot writes cost more)
    state["obj.d"][:n] = [box.gap for box in ordered]
    state["obj.v"][:n] = [box.speed for box in ordered]
    state["obj.a_brake"][:n] = [kind.a_brake for kind in kinds]
    state["obj.vehicle"][:n] = [kind.is_vehicle for kind in kinds]
    state["obj.in_path"][:n] = [in_path(box, lane) for box in ordered]
    state["obj.valid"][:n] = True
    return state


def world_state(ego_v: float, ego_a: float, boxes: Sequence[Box3D], lane: LaneFrame,
                max_objects: int, slots: Sequence[int] | None = None) -> dict[str, np.ndarray]:
    """A full world state: `boxes_to_state` plus "ego.v", "ego.a" as 0-d arrays."""
    state = boxes_to_state(boxes, lane, max_objects, slots)
    state["ego.v"] = np.asarray(float(ego_v))
    state["ego.a"] = np.asarray(float(ego_a))
    return state


def stack_states(states: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack N per-step states into the rulebook's world dict: "ego.*" (N,), "obj.*" (N, M)."""
    if not states:
        raise ValueError("stack_states needs at least one state")
    keys = [k for k in (*EGO_KEYS, *OBJECT_KEYS) if k in states[0]]
    if len(states) == 1:  # the loop's controller call, every step: a copy with a new axis (np.stack is slower)
        return {k: np.array(states[0][k])[None] for k in keys}
    return {k: np.stack([np.asarray(s[k]) for s in states]) for k in keys}


def empty_world(n: int, max_objects: int) -> dict[str, np.ndarray]:
    """A world dict of n states with no objects and a standing ego (for shapes and tests)."""
    return {**{key: np.zeros(n) for key in EGO_KEYS}, **padded_objects((n, max_objects))}
