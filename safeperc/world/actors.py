"""Actor types: what can stand on the road, how big it is, how hard it can brake, and its class index.

Data flow: scenarios.py and frames.py pick types from here to spawn actors; scene.py turns a type's
`parts` into PyBullet visual shapes; schema.py reads `a_brake` and `is_vehicle` from a class index,
so a perceived box of class "truck" carries the same braking limit as a real truck.

`CLASSES` is the detector's label set and the order of class indices everywhere (Frame.classes,
Box3D.cls). It is part of the public contract: append, never reorder.
"""

from __future__ import annotations

from dataclasses import dataclass

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Part:
    """One box of an actor's body, in the actor frame (x forward, origin on the ground at the centre)."""

    offset: tuple[float, float, float]  # centre of the part relative to the actor's ground centre (m)
    half_extents: tuple[float, float, float]
    paint: bool  # True: takes the actor's body colour; False: keeps `fixed_color` (windows, tyres)
    fixed_color: RGB = (0.08, 0.08, 0.1)


@dataclass(frozen=True)
class ActorType:
    """A kind of road user. Sizes are the full extents of its 3D box (m)."""

    name: str
    is_vehicle: bool
    length: float  # along the lane
    width: float
    height: float
    a_brake: float  # maximum braking (m/s^2); the paper's a_brake,i, >= the ego's a_brake
    a_max: float  # maximum acceleration of its autopilot (m/s^2)
    colors: tuple[RGB, ...]  # body colours an actor of this type may be painted with
    parts: tuple[Part, ...]


def _car_parts(length: float, width: float, height: float) -> tuple[Part, ...]:
    # A lower body and a darker, shorter cabin: enough shape for a detector to tell a car from a van.
    body_h = 0.55 * height
    return (
        Part((0.0, 0.0, 0.15 + body_h / 2), (length / 2, width / 2, body_h / 2), True),
        Part((-0.1 * length, 0.0, 0.15 + body_h + 0.2 * height), (0.27 * length, 0.45 * width, 0.2 * height),
             False),
    )


def _van_parts(length: float, width: float, height: float) -> tuple[Part, ...]:
    return (
        Part((0.0, 0.0, 0.2 + (height - 0.2) / 2), (length / 2, width / 2, (height - 0.2) / 2), True),
        Part((0.42 * length, 0.0, 0.7 * height), (0.09 * length, 0.46 * width, 0.15 * height), False),
    )


def _truck_parts(length: float, width: float, height: float) -> tuple[Part, ...]:
    cab = 0.22 * length
    return (
        # cargo box, body-coloured
        Part((-cab / 2, 0.0, 0.35 + (height - 0.35) / 2),
             ((length - cab) / 2, width / 2, (height - 0.35) / 2), True),
        # cab in front, lower and dark
        Part((length / 2 - cab / 2, 0.0, 0.35 + 0.35 * height), (cab / 2, 0.48 * width, 0.35 * height), False,
             (0.15, 0.15, 0.18)),
    )


def _motorbike_parts(length: float, width: float, height: float) -> tuple[Part, ...]:
    return (
        Part((0.0, 0.0, 0.45), (length / 2, width / 4, 0.2), True),
        Part((-0.1, 0.0, 0.45 + (height - 0.45) / 2 + 0.1), (0.2, width / 2, (height - 0.45) / 2), False,
             (0.1, 0.1, 0.1)),
    )


def _pedestrian_parts(width: float, height: float) -> tuple[Part, ...]:
    legs = 0.47 * height
    head = 0.13 * height
    return (
        Part((0.0, 0.0, legs / 2), (0.4 * width / 2, 0.8 * width / 2, legs / 2), False, (0.12, 0.12, 0.2)),
        Part((0.0, 0.0, legs + (height - legs - head) / 2),
             (width / 2 * 0.6, width / 2, (height - legs - head) / 2), True),
        Part((0.0, 0.0, height - head / 2), (head / 2 * 0.8, head / 2 * 0.8, head / 2), False,
             (0.85, 0.68, 0.55)),
    )


_CAR_COLORS: tuple[RGB, ...] = (
    (0.75, 0.08, 0.08), (0.1, 0.25, 0.7), (0.9, 0.9, 0.9), (0.55, 0.57, 0.6), (0.12, 0.12, 0.12),
    (0.95, 0.8, 0.1), (0.1, 0.5, 0.25),
)

VEHICLE_TYPES: tuple[ActorType, ...] = (
    ActorType("car", True, 4.5, 1.8, 1.5, 8.0, 2.5, _CAR_COLORS, _car_parts(4.5, 1.8, 1.5)),
    ActorType("van", True, 5.2, 2.0, 2.2, 7.0, 2.0, ((0.92, 0.92, 0.92), (0.6, 0.6, 0.65), (0.2, 0.3, 0.55)),
              _van_parts(5.2, 2.0, 2.2)),
    ActorType("truck", True, 9.0, 2.5, 3.4, 6.0, 1.2,
              ((0.9, 0.45, 0.1), (0.15, 0.45, 0.2), (0.25, 0.35, 0.75)),
              _truck_parts(9.0, 2.5, 3.4)),
    ActorType("motorbike", True, 2.1, 0.8, 1.5, 8.0, 3.0, ((0.1, 0.1, 0.1), (0.8, 0.1, 0.1), (0.2, 0.2, 0.8)),
              _motorbike_parts(2.1, 0.8, 1.5)),
)

_CLOTHES: tuple[RGB, ...] = (
    (0.8, 0.2, 0.2), (0.2, 0.6, 0.3), (0.95, 0.75, 0.15), (0.2, 0.3, 0.8), (0.6, 0.3, 0.6), (0.9, 0.5, 0.2),
)

# Several sizes of pedestrian, one class. Their a_brake is not read by the rules (c_i of a pedestrian
# has no braking term) but must be finite: they can stop almost at once.
PEDESTRIAN_TYPES: tuple[ActorType, ...] = (
    ActorType("pedestrian", False, 0.45, 0.6, 1.78, 10.0, 1.0, _CLOTHES, _pedestrian_parts(0.6, 1.78)),
    ActorType("pedestrian", False, 0.4, 0.55, 1.62, 10.0, 1.0, _CLOTHES, _pedestrian_parts(0.55, 1.62)),
    ActorType("pedestrian", False, 0.3, 0.4, 1.15, 10.0, 1.0, _CLOTHES, _pedestrian_parts(0.4, 1.15)),
)

CLASSES: tuple[str, ...] = tuple(t.name for t in VEHICLE_TYPES) + ("pedestrian",)
PEDESTRIAN_CLASS: int = CLASSES.index("pedestrian")


def class_index(actor_type: ActorType) -> int:
    """Index of `actor_type` in CLASSES."""
    return CLASSES.index(actor_type.name)


def class_type(cls: int) -> ActorType:
    """The nominal type of class `cls`: its size, braking limit and vehicle flag (pedestrian: adult)."""
    if not 0 <= cls < len(CLASSES):
        raise ValueError(f"class index {cls} is outside 0..{len(CLASSES) - 1} ({', '.join(CLASSES)})")
    return PEDESTRIAN_TYPES[0] if cls == PEDESTRIAN_CLASS else VEHICLE_TYPES[cls]


def check_braking_limits(ego_a_brake: float) -> None:
    """Refuse an ego a_brake above some vehicle's a_brake,i: the paper's rules assume a_brake,i >= a_brake."""
    weaker = [t.name for t in VEHICLE_TYPES if t.a_brake < ego_a_brake]
    if weaker:
        raise ValueError(
            f"the ego's a_brake = {ego_a_brake:g} m/s^2 exceeds the braking limit of {', '.join(weaker)} "
            f"(min {min(t.a_brake for t in VEHICLE_TYPES):g} m/s^2); the rules assume a_brake,i >= a_brake"
        )
