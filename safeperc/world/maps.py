"""Maps: straight multi-lane roads, their colours and roadside clutter, as plain data.

Data flow: scene.py builds a map's static PyBullet bodies from a `MapSpec` and `clutter_layout`;
scenarios.py and frames.py place actors in its lanes with `lane_center`.

World frame (metres): x along the road (the ego drives towards +x), y to the left, z up, the road
surface at z = 0. Lanes 0..n_forward-1 carry traffic in +x and lie right of the centre line (y < 0),
lane 0 outermost; lanes n_forward.. carry oncoming traffic (-x). The paper evaluates on a different
map than it trains on: "train" and "eval" differ in lane count and width, length, colours, clutter
and traffic density.

`random_map(seed)` (also reachable as `get_map("random-<seed>")`) draws a procedural map: lane counts,
widths, colours, clutter kinds and densities all random. The detector pretrains on many of them (domain
randomization, our stand-in for the paper's COCO pretraining), never on "eval".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeperc.world.actors import RGB, Part


@dataclass(frozen=True)
class MapSpec:
    """A straight road and its surroundings."""

    name: str
    n_forward: int  # lanes driving towards +x (the ego's direction)
    n_oncoming: int  # lanes driving towards -x
    lane_width: float  # m
    length: float  # drivable length (m), from x = 0
    sidewalk_width: float  # m, on both sides
    road_color: RGB
    marking_color: RGB
    sidewalk_color: RGB
    ground_color: RGB
    sky_color: RGB  # colour of background pixels (seg = -1)
    clutter_per_100m: float  # roadside objects per 100 m per side
    clutter_kinds: tuple[str, ...]  # drawn from: "tree", "pole", "building", "bush", "cone"
    traffic_per_100m: float  # distractor vehicles per 100 m per non-ego lane
    layout_seed: int  # fixes the clutter: the same map always looks the same

    @property
    def n_lanes(self) -> int:
        return self.n_forward + self.n_oncoming

    @property
    def road_right(self) -> float:
        """y of the road's right edge (the forward side)."""
        return -self.n_forward * self.lane_width

    @property
    def road_left(self) -> float:
        return self.n_oncoming * self.lane_width


MAPS: dict[str, MapSpec] = {
    "train": MapSpec(
        name="train", n_forward=2, n_oncoming=1, lane_width=3.5, length=420.0, sidewalk_width=2.5,
        road_color=(0.33, 0.33, 0.35), marking_color=(0.95, 0.95, 0.95), sidewalk_color=(0.62, 0.6, 0.57),
        ground_color=(0.3, 0.5, 0.22), sky_color=(0.62, 0.75, 0.9), clutter_per_100m=6.0,
        clutter_kinds=("tree", "pole", "bush"), traffic_per_100m=1.5, layout_seed=11,
    ),
    "eval": MapSpec(
        name="eval", n_forward=3, n_oncoming=2, lane_width=3.25, length=360.0, sidewalk_width=3.0,
        road_color=(0.22, 0.22, 0.24), marking_color=(0.95, 0.85, 0.35), sidewalk_color=(0.7, 0.66, 0.6),
        ground_color=(0.66, 0.6, 0.45), sky_color=(0.78, 0.8, 0.84), clutter_per_100m=9.0,
        clutter_kinds=("building", "pole", "cone", "tree"), traffic_per_100m=2.5, layout_seed=23,
    ),
}


RANDOM_PREFIX = "random-"
_CLUTTER_KINDS = ("tree", "pole", "building", "bush", "cone")


def _random_color(rng: np.random.Generator, value: tuple[float, float], saturation: float) -> RGB:
    """A colour of brightness in `value` whose channels differ by up to `saturation` (a tint)."""
    base = rng.uniform(*value)
    tint = rng.uniform(-saturation, saturation, size=3)
    r, g, b = np.clip(base + tint, 0.0, 1.0)
    return (float(r), float(g), float(b))


def random_map(seed: int) -> MapSpec:
    """A procedural map named `random-<seed>`: the same seed, the same map.

    The ranges cover the hand-made maps and more (1-4 lanes each way, dark to light asphalt, white or
    yellow markings, any ground from grass to sand to concrete, every clutter kind), so a detector
    trained on many such maps has seen no single map's look often enough to rely on it.
    """
    if seed < 0:
        raise ValueError(f"a random map's seed must be >= 0, got {seed}")
    rng = np.random.default_rng([0x6D6170, seed])  # a stream of its own: not the frames' or layouts'
    marking = (0.95, 0.95, 0.95) if rng.random() < 0.6 else _random_color(rng, (0.8, 0.9), 0.12)
    kinds = tuple(str(k) for k in rng.choice(_CLUTTER_KINDS, size=int(rng.integers(2, 6)), replace=False))
    return MapSpec(
        name=f"{RANDOM_PREFIX}{seed}", n_forward=int(rng.integers(1, 5)), n_oncoming=int(rng.integers(0, 4)),
        lane_width=float(rng.uniform(2.9, 3.9)), length=float(rng.uniform(320.0, 480.0)),
        sidewalk_width=float(rng.uniform(1.5, 4.0)),
        road_color=_random_color(rng, (0.12, 0.5), 0.03), marking_color=marking,
        sidewalk_color=_random_color(rng, (0.45, 0.8), 0.06),
        ground_color=_random_color(rng, (0.25, 0.7), 0.18), sky_color=_random_color(rng, (0.6, 0.92), 0.12),
        clutter_per_100m=float(rng.uniform(2.0, 12.0)), clutter_kinds=kinds,
        traffic_per_100m=float(rng.uniform(0.5, 3.0)), layout_seed=int(rng.integers(2**31)),
    )


def get_map(name: str) -> MapSpec:
    """The map called `name` (a key of MAPS or `random-<seed>`), or a ValueError naming the maps."""
    if name.startswith(RANDOM_PREFIX) and name[len(RANDOM_PREFIX):].isdigit():
        return random_map(int(name[len(RANDOM_PREFIX):]))
    try:
        return MAPS[name]
    except KeyError:
        raise ValueError(f"unknown map {name!r}; maps are: {', '.join(MAPS)}, or random-<seed>") from None


def lane_center(spec: MapSpec, lane: int) -> float:
    """y of the centre of lane `lane` (see the module docstring for the numbering)."""
    if not 0 <= lane < spec.n_lanes:
        raise ValueError(f"map {spec.name!r} has lanes 0..{spec.n_lanes - 1}, not {lane}")
    return (lane + 0.5 - spec.n_forward) * spec.lane_width


def lane_direction(spec: MapSpec, lane: int) -> int:
    """+1 for lanes driving towards +x, -1 for oncoming lanes."""
    return 1 if lane < spec.n_forward else -1


def sidewalk_center(spec: MapSpec, side: int) -> float:
    """y of the middle of the right (side=-1) or left (side=+1) sidewalk."""
    edge = spec.road_right if side < 0 else spec.road_left
    return edge + side * spec.sidewalk_width / 2


@dataclass(frozen=True)
class ClutterItem:
    """A static roadside object that is not a detector class (it can still occlude and distract)."""

    kind: str
    x: float
    y: float
    color: RGB
    parts: tuple[Part, ...]


def _clutter_parts(kind: str, rng: np.random.Generator) -> tuple[Part, ...]:
    if kind == "tree":
        h = rng.uniform(4.0, 7.0)
        r = rng.uniform(1.2, 2.2)
        return (
            Part((0.0, 0.0, h * 0.3), (0.18, 0.18, h * 0.3), False, (0.35, 0.22, 0.1)),
            Part((0.0, 0.0, h * 0.6 + r * 0.6), (r, r, r * 0.8), True),
        )
    if kind == "pole":
        h = rng.uniform(5.0, 8.0)
        return (Part((0.0, 0.0, h / 2), (0.1, 0.1, h / 2), True),)
    if kind == "building":
        w, d, h = rng.uniform(6.0, 14.0), rng.uniform(5.0, 9.0), rng.uniform(6.0, 15.0)
        return (Part((0.0, 0.0, h / 2), (w / 2, d / 2, h / 2), True),)
    if kind == "bush":
        s = rng.uniform(0.5, 1.0)
        return (Part((0.0, 0.0, s * 0.7), (s * 1.3, s, s * 0.7), True),)
    if kind == "cone":
        return (Part((0.0, 0.0, 0.35), (0.15, 0.15, 0.35), True),)
    raise ValueError(f"unknown clutter kind {kind!r}")


_CLUTTER_COLORS: dict[str, tuple[RGB, ...]] = {
    "tree": ((0.15, 0.42, 0.15), (0.25, 0.5, 0.12), (0.1, 0.33, 0.2)),
    "pole": ((0.5, 0.5, 0.52), (0.3, 0.3, 0.32)),
    "building": ((0.7, 0.55, 0.45), (0.55, 0.55, 0.6), (0.8, 0.75, 0.65), (0.45, 0.35, 0.3)),
    "bush": ((0.2, 0.45, 0.15), (0.3, 0.4, 0.1)),
    "cone": ((1.0, 0.45, 0.0),),
}


def clutter_layout(spec: MapSpec) -> tuple[ClutterItem, ...]:
    """The map's roadside objects, fixed by `spec.layout_seed` (the road extends 60 m behind x = 0)."""
    rng = np.random.default_rng(spec.layout_seed)
    items: list[ClutterItem] = []
    x_lo, x_hi = -60.0, spec.length + 60.0
    for side in (-1, 1):
        edge = (spec.road_right if side < 0 else spec.road_left) + side * spec.sidewalk_width
        n = rng.poisson(spec.clutter_per_100m * (x_hi - x_lo) / 100.0)
        for x in np.sort(rng.uniform(x_lo, x_hi, size=n)):
            kind = str(rng.choice(spec.clutter_kinds))
            # poles and cones stand on the sidewalk's outer half; the rest stand back from it
            setback = rng.uniform(0.2, 0.8) if kind in ("pole", "cone") else rng.uniform(2.0, 9.0)
            if kind in ("pole", "cone"):
                y = edge - side * setback
            else:
                y = edge + side * setback
            parts = _clutter_parts(kind, rng)
            if kind == "building":
                # keep the whole building off the sidewalk
                y += side * parts[0].half_extents[1]
            palette = _CLUTTER_COLORS[kind]
            color = palette[int(rng.integers(len(palette)))]
            items.append(ClutterItem(kind, float(x), float(y), color, parts))
    return tuple(items)
