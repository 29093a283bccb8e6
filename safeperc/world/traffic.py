"""Other road users in motion: spawn records, the autopilot, and their ground-truth 3D boxes.

Data flow: scenarios.py writes a tuple of `Spawn`s; `Traffic` owns their state through an episode,
moves them each step (vehicles: IDM car-following in their lane plus scripted braking events;
pedestrians: standing, walking along a sidewalk, or crossing the road), places their bodies in the
`Scene`, and reports `Box3D`s in the ego frame for schema.py and camera.py.

Guarantees the rules' lemmas rely on (docs/world.md): a vehicle's deceleration never exceeds its
type's a_brake, nobody reverses (kinematics.advance), vehicles never change lanes, and a crossing
pedestrian only moves sideways (its speed along the lane is 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeperc.world.actors import RGB, ActorType, class_index
from safeperc.world.kinematics import advance, idm_acceleration
from safeperc.world.scene import Scene
from safeperc.world.schema import Box3D

BEHAVIOURS = ("drive", "parked", "stand", "walk", "cross")


@dataclass(frozen=True)
class BrakeEvent:
    """A scripted hard stop: from `start` (s) brake at `decel` until stopped, stay `hold` s, resume IDM."""

    start: float
    decel: float  # m/s^2, clipped to the vehicle's a_brake
    hold: float = float("inf")


@dataclass(frozen=True)
class LaneChange:
    """A scripted lane change (a cut-in): from `start` (s) move sideways at `speed` until y = `to_y`."""

    start: float
    to_y: float  # world y of the target lane's centre
    speed: float  # m/s, > 0

    def __post_init__(self) -> None:
        if self.speed <= 0:
            raise ValueError(f"a lane change needs a positive lateral speed, got {self.speed}")


@dataclass(frozen=True)
class Spawn:
    """One actor of a scenario at t = 0."""

    actor_type: ActorType
    color: RGB
    x: float  # ground centre, world frame (m)
    y: float
    speed: float  # >= 0, along `heading` (m/s); pedestrians: walking speed
    heading: int  # +1 faces/moves +x, -1 faces/moves -x
    behaviour: str  # one of BEHAVIOURS
    lane: int = -1  # vehicles: their lane (maps.py numbering); -1 for pedestrians
    v_desired: float = 0.0  # IDM desired speed (m/s)
    brake: BrakeEvent | None = None
    cross_start: float = 0.0  # "cross": when it steps off the kerb (s)
    cross_to_y: float = 0.0  # "cross": y where it stops walking (the far sidewalk)
    lane_change: LaneChange | None = None  # "drive": a scripted cut-in into another lane

    def __post_init__(self) -> None:
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"unknown behaviour {self.behaviour!r}; one of {', '.join(BEHAVIOURS)}")
        if self.speed < 0:
            raise ValueError(f"spawn speed must be >= 0, got {self.speed}")


class Traffic:
    """The mutable state of a scenario's actors during one episode."""

    def __init__(self, spawns: tuple[Spawn, ...], scene: Scene) -> None:
        self.spawns = spawns
        self.scene = scene
        self.body_ids = [scene.add_actor(s.actor_type, s.color) for s in spawns]
        n = len(spawns)
        self.x = np.array([s.x for s in spawns], dtype=np.float64)
        self.y = np.array([s.y for s in spawns], dtype=np.float64)
        self.speed = np.array([s.speed if s.behaviour != "cross" else 0.0 for s in spawns], dtype=np.float64)
        self.heading = np.array([s.heading for s in spawns], dtype=np.float64)
        self.accel = np.zeros(n)
        self.lateral = np.zeros(n)  # m/s sideways during the last step (crossers, lane changers)
        self.t = 0.0
        self._driving = np.array([s.behaviour == "drive" for s in spawns], dtype=bool)
        self._lane = np.array([s.lane for s in spawns], dtype=np.int64)
        self._a_brake = np.array([s.actor_type.a_brake for s in spawns], dtype=np.float64)
        self._a_max = np.array([s.actor_type.a_max for s in spawns], dtype=np.float64)
        self._v_desired = np.array([s.v_desired for s in spawns], dtype=np.float64)
        self._length = np.array([s.actor_type.length for s in spawns], dtype=np.float64)
        self._width = np.array([s.actor_type.width for s in spawns], dtype=np.float64)
        # per vehicle: time it came to rest inside its brake event (nan: not yet)
        self._stopped_at = np.full(n, np.nan)
        # the few actors with a scripted event, so that a step visits only them (a scene has up to ~30 actors)
        self._with_brake = [(i, s) for i, s in enumerate(spawns) if s.brake is not None]
        self._scripted_motion = [(i, s) for i, s in enumerate(spawns)
                                 if s.behaviour in ("walk", "cross") or s.lane_change is not None]
        # what `boxes` reads of each spawn's type, once: (half height, size, class index)
        self._box_shape = [(s.actor_type.height / 2, (s.actor_type.length, s.actor_type.width, s.actor_type.height),
                            class_index(s.actor_type)) for s in spawns]
        self._place_all()

    def _place_all(self) -> None:
        for body, x, y, h in zip(self.body_ids, self.x, self.y, self.heading):
            self.scene.place(body, x, y, int(h))

    def _place_moved(self, x_before: np.ndarray, y_before: np.ndarray) -> None:
        """Move the bodies whose pose changed this step. The others stand where the last placement put
        them: Traffic is the only mover of its bodies (a caller that moves one puts it back, as
        benchmarks/bench_world.py's replay does), and a scene of parked cars and standing pedestrians
        then costs no PyBullet call per step for them."""
        for i in np.flatnonzero((self.x != x_before) | (self.y != y_before)):
            self.scene.place(self.body_ids[i], self.x[i], self.y[i], int(self.heading[i]))

    def _gaps_to_leaders(self, lane_half_width: float) -> tuple[np.ndarray, np.ndarray]:
        """Bumper gap and speed of each driver's nearest obstacle ahead in its lane (inf/0 when none)."""
        n = len(self.spawns)
        gap = np.full(n, np.inf)
        lead_v = np.zeros(n)
        if n == 0:
            return gap, lead_v
        along = (self.x[None, :] - self.x[:, None]) * self.heading[:, None]  # [i, j]: j ahead of i
        clear = along - (self._length[:, None] + self._length[None, :]) / 2
        same_lane = np.abs(self.y[None, :] - self.y[:, None]) < lane_half_width + self._width[None, :] / 2
        ahead = (along > 0) & same_lane & ~np.eye(n, dtype=bool)
        # only obstacles moving its way (or standing) count: oncoming traffic lives in other lanes
        signed_v = self.speed * self.heading
        cand = np.where(ahead, clear, np.inf)
        j = np.argmin(cand, axis=1)
        gap = cand[np.arange(n), j]
        lead_v = np.where(np.isfinite(gap), np.maximum(signed_v[j] * self.heading, 0.0), 0.0)
        return gap, lead_v

    def step(self, dt: float, lane_half_width: float) -> None:
        """Advance every actor by dt and move its body."""
        gap, lead_v = self._gaps_to_leaders(lane_half_width)
        a = idm_acceleration(self.speed, self._v_desired, gap, lead_v, self._a_max, 0.5 * self._a_brake)
        for i, s in self._with_brake:
            assert s.brake is not None
            if not self._driving[i] or self.t < s.brake.start:
                continue
            resting = np.isfinite(self._stopped_at[i])
            if resting and self.t >= self._stopped_at[i] + s.brake.hold:
                continue  # the event is over: back to IDM
            a[i] = 0.0 if resting else -s.brake.decel
        a = np.minimum(np.maximum(a, -self._a_brake), self._a_max)  # np.clip's values, at less call cost
        a = np.where(self._driving, a, 0.0)
        self.accel = a
        distance, new_speed = advance(self.speed, a, dt)
        for i, s in self._with_brake:
            assert s.brake is not None
            braking = self._driving[i] and self.t >= s.brake.start
            if braking and new_speed[i] == 0.0 and not np.isfinite(self._stopped_at[i]):
                self._stopped_at[i] = self.t + dt
        x_before = self.x.copy()
        self.x += np.where(self._driving, distance * self.heading, 0.0)
        self.speed = np.where(self._driving, new_speed, self.speed)
        y_before = self.y.copy()
        for i, s in self._scripted_motion:
            if s.behaviour == "walk":
                self.x[i] += s.speed * s.heading * dt
            elif s.behaviour == "cross" and self.t + dt > s.cross_start:
                walked = s.speed * (self.t + dt - max(self.t, s.cross_start))
                remaining = s.cross_to_y - self.y[i]
                self.y[i] += np.sign(remaining) * min(walked, abs(remaining))
            elif s.lane_change is not None and self._driving[i] and self.t + dt > s.lane_change.start:
                moved = s.lane_change.speed * (self.t + dt - max(self.t, s.lane_change.start))
                remaining = s.lane_change.to_y - self.y[i]
                self.y[i] += np.sign(remaining) * min(moved, abs(remaining))
        self.lateral = (self.y - y_before) / dt
        self.t += dt
        self._place_moved(x_before, y_before)

    def along_lane_speed(self) -> np.ndarray:
        """Signed speed of each actor along +x (what the radar reads; crossers move only sideways)."""
        v = self.speed * self.heading
        for i, s in enumerate(self.spawns):
            if s.behaviour == "walk":
                v[i] = s.speed * s.heading
            elif s.behaviour in ("cross", "stand", "parked"):
                v[i] = 0.0
        return v

    def boxes(self, ego_front_x: float, ego_y: float) -> list[Box3D]:
        """Ground-truth boxes of all actors in the ego frame (schema.py), in spawn order."""
        # one subtraction and one conversion to Python floats per array (the same values as per actor)
        xs, ys = (self.x - ego_front_x).tolist(), (self.y - ego_y).tolist()
        speeds = self.along_lane_speed().tolist()
        return [Box3D((x, y, half_height), size, v, cls)
                for x, y, v, (half_height, size, cls) in zip(xs, ys, speeds, self._box_shape)]
