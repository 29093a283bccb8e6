"""Random static scenes for building a detector data set: `sample_frames`.

Data flow: a seed -> random layouts (vehicles in every lane at random distances, in-path and not,
in-path vehicles and pedestrians also in the near field at 0-3 m where they fill the frame,
pedestrians on the kerb, the sidewalk and in the road) -> bodies moved with
resetBasePositionAndOrientation in one `Scene` (no simulation steps) -> camera.make_frame -> `Frame`s
with exact 2D boxes, classes, d, v, in_path and 3D boxes. The map's own clutter (trees, poles,
buildings, cones) varies because the ego stands at a random place along the road.

Bodies come from a fixed pool per actor type, repainted per frame, so the cost per frame is one
render plus a few dozen pose resets.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from safeperc.world.actors import PEDESTRIAN_TYPES, VEHICLE_TYPES, ActorType, class_index
from safeperc.world.camera import CameraSpec, Frame, VisibleTruth, make_frame
from safeperc.world.maps import MapSpec, get_map, lane_center, lane_direction, random_map
from safeperc.world.scenarios import EGO_LENGTH
from safeperc.world.scene import Scene
from safeperc.world.schema import Box3D, LaneFrame, in_path

RANDOM_MAPS = "random"  # the map name that means "a fresh procedural map every FRAMES_PER_RANDOM_MAP frames"
FRAMES_PER_RANDOM_MAP = 50
POOL_PER_TYPE = 6  # bodies of each actor type available to one frame
_VEHICLE_WEIGHTS = np.array([0.5, 0.2, 0.18, 0.12])
MAX_SPEED = 16.0  # m/s, radar speeds of sampled vehicles lie in [0, MAX_SPEED] (sign by direction)
NEAR_FIELD = (0.0, 3.0)  # m: gaps of the "near field" in-path objects, down to frame-filling ones
NEAR_FIELD_SHARE = 0.2  # of in-path vehicles and in-road pedestrians placed in NEAR_FIELD


class _Pool:
    """Hidden bodies of every actor type; `take` hands out the next free body of a type."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.types: list[ActorType] = [*VEHICLE_TYPES, *PEDESTRIAN_TYPES]
        self.bodies = [[scene.add_actor(t, t.colors[0]) for _ in range(POOL_PER_TYPE)] for t in self.types]
        self.used = [0] * len(self.types)

    def free_all(self) -> None:
        for k, bodies in enumerate(self.bodies):
            for body in bodies[: self.used[k]]:
                self.scene.hide(body)
        self.used = [0] * len(self.types)

    def take(self, kind: ActorType) -> int | None:
        k = self.types.index(kind)
        if self.used[k] >= POOL_PER_TYPE:
            return None
        self.used[k] += 1
        return self.bodies[k][self.used[k] - 1]


Placement = tuple[ActorType, float, float, int, float]  # type, x ahead of the bumper, world y, heading, speed


def _overlaps(placed: list[Placement], kind: ActorType, x: float, y: float) -> bool:
    # one metre of air between bodies: interpenetrating actors would teach the detector nonsense boxes
    return any(abs(x - px) < (kind.length + pk.length) / 2 + 1.0
               and abs(y - py) < (kind.width + pk.width) / 2 + 0.3
               for pk, px, py, _, _ in placed)


def _layout(rng: np.random.Generator, spec: MapSpec, ego_lane: int) -> list[Placement]:
    """(type, x ahead of the ego's bumper, world y, heading, signed speed) of every actor."""
    ego_y = lane_center(spec, ego_lane)
    candidates: list[Placement] = []
    # the ego's lane: often one or two vehicles, near enough to matter; a share of them in the near
    # field (0-3 m, where the closed loop stops d_0 = 1 m short of a standing vehicle, and where they
    # fill the frame)
    for _ in range(int(rng.choice([0, 1, 1, 2]))):
        kind = VEHICLE_TYPES[int(rng.choice(len(VEHICLE_TYPES), p=_VEHICLE_WEIGHTS))]
        near = rng.random() < NEAR_FIELD_SHARE
        x = float(rng.uniform(*NEAR_FIELD)) if near else float(rng.uniform(3.0, 70.0))
        candidates.append((kind, x + kind.length / 2, ego_y + float(rng.normal(0, 0.2)), 1,
                           float(rng.uniform(0, MAX_SPEED))))
    # the other lanes
    for lane in range(spec.n_lanes):
        if lane == ego_lane:
            continue
        heading = lane_direction(spec, lane)
        for _ in range(int(rng.integers(0, 3))):
            kind = VEHICLE_TYPES[int(rng.choice(len(VEHICLE_TYPES), p=_VEHICLE_WEIGHTS))]
            candidates.append((kind, float(rng.uniform(-5.0, 90.0)),
                               lane_center(spec, lane) + float(rng.normal(0, 0.2)), heading,
                               heading * float(rng.uniform(0, MAX_SPEED))))
    # pedestrians: on the kerb or sidewalk (common), in the road (sometimes, in or out of the ego lane)
    for _ in range(int(rng.integers(0, 5))):
        kind = PEDESTRIAN_TYPES[int(rng.integers(len(PEDESTRIAN_TYPES)))]
        x = float(rng.uniform(3.0, 50.0))
        if rng.random() < 0.3:
            if rng.random() < NEAR_FIELD_SHARE:  # in the ego's lane, in the near field
                x = float(rng.uniform(*NEAR_FIELD)) + kind.length / 2
                y = ego_y + float(rng.uniform(-0.8, 0.8))
            else:
                y = float(rng.uniform(spec.road_right + 0.3, spec.road_left - 0.3))
            speed = 0.0  # crossing: no speed along the lane
        else:
            side = int(rng.choice([-1, 1]))
            edge = spec.road_right if side < 0 else spec.road_left
            y = edge + side * float(rng.uniform(0.3, spec.sidewalk_width - 0.3))
            speed = float(rng.choice([0.0, -1.4, 1.4]))
        candidates.append((kind, x, y, int(rng.choice([-1, 1])), speed))
    placed: list[Placement] = []
    for cand in candidates:
        if not _overlaps(placed, cand[0], cand[1], cand[2]):
            placed.append(cand)
    return placed


def sample_frames(map_name: str, n: int, seed: int, fog: float = 0.0, resolution: int = 96,
                  camera: CameraSpec | None = None) -> Iterator[Frame]:
    """`n` random scenes of map `map_name` as Frames, reproducible from `seed` (same seed, same frames).

    `camera` overrides the default CameraSpec(resolution=resolution). Each frame has several objects:
    vehicles in and out of the ego's lane (both directions), pedestrians on the kerb, sidewalk and
    road, and the map's roadside clutter. Frames may have no visible object at all (about 1 in 20).
    `map_name="random"` draws the frames from a new `maps.random_map` every FRAMES_PER_RANDOM_MAP frames.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    cam = camera or CameraSpec(resolution=resolution)
    if map_name == RANDOM_MAPS:
        yield from _randomized_frames(n, seed, fog, cam)
    else:
        yield from _frames_of(get_map(map_name), n, seed, fog, cam)


def _frames_of(spec: MapSpec, n: int, seed: int, fog: float, cam: CameraSpec) -> Iterator[Frame]:
    """`n` random scenes of one map (see sample_frames)."""
    lane = LaneFrame(spec.lane_width, EGO_LENGTH)
    rng = np.random.default_rng(seed)
    with Scene(spec) as scene:
        pool = _Pool(scene)
        for _ in range(n):
            pool.free_all()
            ego_lane = int(rng.integers(spec.n_forward))
            ego_x = float(rng.uniform(0.0, spec.length - 100.0))
            ego_y = lane_center(spec, ego_lane)
            truths: list[VisibleTruth] = []
            for kind, x, y, heading, speed in _layout(rng, spec, ego_lane):
                body = pool.take(kind)
                if body is None:
                    continue
                color = kind.colors[int(rng.integers(len(kind.colors)))]
                scene.repaint(body, kind, color)
                scene.place(body, ego_x + x, y, heading)
                box = Box3D((x, y - ego_y, kind.height / 2), (kind.length, kind.width, kind.height), speed,
                            class_index(kind))
                truths.append(VisibleTruth(body, box, in_path(box, lane)))
            rgb, depth, seg = scene.render(cam, ego_x, ego_y)
            yield make_frame(rgb, depth, seg, truths, cam, fog, spec.sky_color)


def _randomized_frames(n: int, seed: int, fog: float, cam: CameraSpec) -> Iterator[Frame]:
    """Frames of many procedural maps, FRAMES_PER_RANDOM_MAP each; maps and scenes both from `seed`."""
    n_maps = -(-n // FRAMES_PER_RANDOM_MAP)
    rng = np.random.default_rng([seed, 0x52414E44])
    map_seeds = rng.integers(2**31, size=n_maps)
    frame_seeds = rng.integers(2**31, size=n_maps)
    for k in range(n_maps):
        count = min(FRAMES_PER_RANDOM_MAP, n - k * FRAMES_PER_RANDOM_MAP)
        yield from _frames_of(random_map(int(map_seeds[k])), count, int(frame_seeds[k]), fog, cam)
