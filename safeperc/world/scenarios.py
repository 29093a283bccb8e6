"""Scenario families: seeded initial states and scripts that exercise every rule of the rule file.

Data flow: `make_scenario(family, map, seed, params)` -> `Scenario` (the ego's lane and speed and a
tuple of traffic.Spawn) -> loop.Episode builds the scene and runs it. Everything random is drawn
here, from one generator seeded by (seed, family, map): an episode is reproducible from its seed.

Families (docs/world.md has the full list of assumptions):
  lead_brake       a vehicle ahead in the ego's lane brakes hard (<= its a_brake) to a stop
  ped_crossing     a pedestrian crosses the road through the ego's lane
  stopped_vehicle  a vehicle stands still in the ego's lane
  empty_road       nothing in the ego's lane, the ego starts slow (progress, unnecessary braking)
  distractors      dense traffic in the other lanes (some braking hard) and pedestrians at the kerb:
                   nothing that should make the ego brake
Families in which perception at range decides safety (PERCEPTION_FAMILIES):
  fog_stopped_vehicle  the ego at the speed limit, a vehicle standing 80-140 m ahead: in fog it
                       emerges late, and braking becomes necessary ~c_i + d_0 ahead (~39 m at 15 m/s)
  highway_lead_brake   a speed limit of 20, 22.5 or 25 m/s (Scenario.v_lim), the ego at it, a lead
                       ahead beyond its clearance (80-120 m) that brakes hard to a stop
  cut_in               a slower vehicle in the adjacent lane changes into the ego's lane ahead, entering
                       with clearance (+ margin) even for the fastest possible ego
  ped_behind_parked    a pedestrian hidden behind a van parked on the kerb steps out into the ego's
                       (outermost) lane, entering with clearance (+ margin) for the fastest ego

Generation respects the lemmas' assumptions: the ego starts at <= v_lim; every in-path object starts
with zero clearance violation plus a margin; an object that enters O later (a crossing pedestrian,
a cut-in) enters only where even the fastest possible ego (accelerating at a_max towards v_lim since
t = 0) still has clearance plus the margin; nobody reverses or brakes harder than its a_brake
(traffic.py); only the cut_in vehicle changes lanes.

The required clearance c_i is the rule file's: `clearance` evaluates the rule `clearance` (r2 =
sum over O of max(0, c(o) - o.d)) of rules/repaired.rb through rulebook's API on a world whose one
object sits at o.d = 0, so r2 = c(o); no formula of the rules is restated here.
"""

from __future__ import annotations

import functools
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeperc.world.actors import (
    PEDESTRIAN_TYPES,
    VEHICLE_TYPES,
    ActorType,
    check_braking_limits,
)
from safeperc.world.maps import MapSpec, get_map, lane_center, lane_direction
from safeperc.world.rules import DEFAULT_RULES
from safeperc.world.traffic import BrakeEvent, LaneChange, Spawn

PAPER_FAMILIES: tuple[str, ...] = ("lead_brake", "ped_crossing", "stopped_vehicle", "empty_road", "distractors")
PERCEPTION_FAMILIES: tuple[str, ...] = ("fog_stopped_vehicle", "highway_lead_brake", "cut_in", "ped_behind_parked")
FAMILIES: tuple[str, ...] = PAPER_FAMILIES + PERCEPTION_FAMILIES
HIGHWAY_SPEED_LIMITS: tuple[float, ...] = (20.0, 22.5, 25.0)  # m/s, Scenario.v_lim of highway_lead_brake
CLEARANCE_RULE = "clearance"  # the rule whose value at o.d = 0 is c(o)
EGO_LENGTH: float = 4.5  # m; the ego is a car-sized box, its front bumper starts at x = 0
CLEARANCE_MARGIN: float = 3.0  # m beyond the required clearance c_i at any object's first in-path state
_VEHICLE_WEIGHTS = np.array([0.55, 0.2, 0.15, 0.1])  # car, van, truck, motorbike
_REQUIRED_PARAMS = ("a_brake", "a_max", "v_lim", "dt")


@dataclass(frozen=True)
class Scenario:
    """A reproducible episode start: the map, the ego's lane and speed, and every other actor."""

    family: str
    map_name: str
    seed: int
    ego_lane: int
    ego_speed: float  # m/s, <= v_lim
    spawns: tuple[Spawn, ...]
    v_lim: float | None = None  # the scenario's own speed limit (m/s); None: the rule file's


@functools.lru_cache(maxsize=16)
def _clearance_book(params: tuple[tuple[str, float], ...]) -> Any:
    import rulebook  # safeperc uses rulebook's public API only

    book = rulebook.load(DEFAULT_RULES, verify=False)  # only evaluated here; the loop's load verifies
    known = {k: v for k, v in params if k in book.params}
    return book.with_params(known) if known else book


def clearance(params: Mapping[str, float], v_ego: Any, v_obj: Any, a_brake_obj: Any, vehicle: Any) -> np.ndarray:
    """c(o) of the rule file for arrays of (ego speed, object speed, object a_brake, is-a-vehicle).

    Evaluates the rule `clearance` of DEFAULT_RULES (with `params`' values for its parameters) on one
    in-path object at o.d = 0, where it equals c(o) (module docstring).
    """
    book = _clearance_book(tuple(sorted((k, float(v)) for k, v in params.items())))
    v_ego, v_obj, a_obj, veh = np.broadcast_arrays(np.asarray(v_ego, dtype=np.float64),
                                                   np.asarray(v_obj, dtype=np.float64),
                                                   np.asarray(a_brake_obj, dtype=np.float64),
                                                   np.asarray(vehicle, dtype=bool))
    shape = v_ego.shape
    n = max(int(np.prod(shape)), 1)
    world = {
        "ego.v": v_ego.reshape(n), "ego.a": np.zeros(n),
        "obj.d": np.zeros((n, 1)), "obj.v": v_obj.reshape(n, 1), "obj.a_brake": a_obj.reshape(n, 1),
        "obj.vehicle": veh.reshape(n, 1), "obj.in_path": np.ones((n, 1), dtype=bool),
        "obj.valid": np.ones((n, 1), dtype=bool),
    }
    scores = book.score(world)[:, book.rule_names.index(CLEARANCE_RULE)]
    return scores.reshape(shape)


def required_clearance(v_ego: float, v_obj: float, a_brake: float, a_brake_obj: float,
                       vehicle: bool) -> float:
    """The rule file's c_i for one object (ego braking a_brake), used to place objects at safe gaps."""
    return float(clearance({"a_brake": a_brake}, v_ego, v_obj, a_brake_obj, vehicle))


def _rng(seed: int, family: str, map_name: str) -> np.random.Generator:
    # crc32, not hash(): str hashes are salted per process and would break reproducibility
    return np.random.default_rng([int(seed), zlib.crc32(family.encode()), zlib.crc32(map_name.encode())])


def _vehicle_type(rng: np.random.Generator) -> ActorType:
    return VEHICLE_TYPES[int(rng.choice(len(VEHICLE_TYPES), p=_VEHICLE_WEIGHTS))]


def _color(rng: np.random.Generator, kind: ActorType) -> tuple[float, float, float]:
    return kind.colors[int(rng.integers(len(kind.colors)))]


def _fill_lane(rng: np.random.Generator, spec: MapSpec, lane: int, density: float, v_lim: float,
               x_range: tuple[float, float], brake_prob: float) -> list[Spawn]:
    """Vehicles along one lane with exponential gaps (mean 100/density m), some braking hard once."""
    spawns: list[Spawn] = []
    if density <= 0:
        return spawns
    x = x_range[0] + rng.exponential(100.0 / density)
    while x < x_range[1]:
        kind = _vehicle_type(rng)
        v_des = float(rng.uniform(0.6, 1.0) * v_lim)
        brake = None
        if rng.random() < brake_prob:
            brake = BrakeEvent(float(rng.uniform(1.0, 6.0)), float(rng.uniform(0.5, 1.0) * kind.a_brake),
                               float(rng.uniform(1.0, 3.0)))
        spawns.append(Spawn(kind, _color(rng, kind), float(x + kind.length / 2), lane_center(spec, lane),
                            v_des * float(rng.uniform(0.8, 1.0)), lane_direction(spec, lane), "drive",
                            lane=lane, v_desired=v_des, brake=brake))
        x += kind.length + 10.0 + rng.exponential(100.0 / density)
    return spawns


def _other_lanes_traffic(rng: np.random.Generator, spec: MapSpec, ego_lane: int, scale: float,
                         v_lim: float, brake_prob: float) -> list[Spawn]:
    spawns: list[Spawn] = []
    for lane in range(spec.n_lanes):
        if lane == ego_lane:
            continue
        # forward lanes travel with the ego; oncoming traffic must start far enough ahead to meet it
        x_range = (-40.0, 160.0) if lane_direction(spec, lane) > 0 else (20.0, 280.0)
        spawns += _fill_lane(rng, spec, lane, spec.traffic_per_100m * scale, v_lim, x_range, brake_prob)
    return spawns


def _sidewalk_pedestrians(rng: np.random.Generator, spec: MapSpec, n: int, at_kerb: bool) -> list[Spawn]:
    spawns: list[Spawn] = []
    for _ in range(n):
        kind = PEDESTRIAN_TYPES[int(rng.integers(len(PEDESTRIAN_TYPES)))]
        side = int(rng.choice([-1, 1]))
        edge = spec.road_right if side < 0 else spec.road_left
        offset = rng.uniform(0.5, 0.9) if at_kerb else rng.uniform(0.6, spec.sidewalk_width - 0.4)
        walking = rng.random() < 0.5
        spawns.append(Spawn(kind, _color(rng, kind), float(rng.uniform(5.0, 120.0)),
                            float(edge + side * offset),
                            float(rng.uniform(1.0, 1.6)) if walking else 0.0, int(rng.choice([-1, 1])),
                            "walk" if walking else "stand"))
    return spawns


def _fastest_ego(v0: float, a_max: float, v_lim: float, t: float) -> tuple[float, float]:
    """Upper bounds on the ego's front-bumper x and speed at time t (accelerating at a_max to v_lim)."""
    t_cap = max(0.0, (v_lim - v0) / a_max)
    if t <= t_cap:
        return v0 * t + 0.5 * a_max * t * t, v0 + a_max * t
    return v0 * t_cap + 0.5 * a_max * t_cap**2 + v_lim * (t - t_cap), v_lim


def _time_to_reach(x: float, v0: float, a_max: float, v_lim: float) -> float:
    """When the fastest ego's front bumper reaches x (inverse of `_fastest_ego`)."""
    t_cap = max(0.0, (v_lim - v0) / a_max)
    x_cap = v0 * t_cap + 0.5 * a_max * t_cap**2
    if x <= x_cap:
        return (-v0 + np.sqrt(v0 * v0 + 2 * a_max * x)) / a_max
    return t_cap + (x - x_cap) / v_lim


def _crossing_pedestrian(rng: np.random.Generator, spec: MapSpec, ego_lane: int, v0: float,
                         p: Mapping[str, float]) -> Spawn:
    """A pedestrian whose lane occupancy the fastest ego meets mid-crossing, with clearance on entry."""
    lane_y = lane_center(spec, ego_lane)
    half_lane = spec.lane_width / 2
    for _ in range(200):
        kind = PEDESTRIAN_TYPES[int(rng.integers(len(PEDESTRIAN_TYPES)))]
        speed = float(rng.uniform(1.0, 1.7))
        side = int(rng.choice([-1, 1]))  # the side it comes from: -1 right, +1 left
        # in path while |y - lane_y| < half_lane + width/2 (schema.in_path)
        reach = half_lane + kind.width / 2
        # It is already on its way across (maybe in another lane) so that it meets the ego within an
        # episode of 100 steps; it ends on the far sidewalk.
        y0 = lane_y + side * (reach + float(rng.uniform(0.3, 2.5)))
        y1 = (spec.road_left + 0.7) if side < 0 else (spec.road_right - 0.7)
        start = float(rng.uniform(0.3, 2.0))
        t_in = start + (abs(lane_y - y0) - reach) / speed
        t_out = start + (abs(lane_y - y0) + reach) / speed
        t_seen = t_in + p["dt"]  # the first scored state with it in path is at most one step later
        x_seen, v_seen = _fastest_ego(v0, p["a_max"], p["v_lim"], t_seen)
        rear_min = x_seen + float(clearance(p, v_seen, 0.0, kind.a_brake, False)) + CLEARANCE_MARGIN
        rear = rear_min + float(rng.uniform(0.0, 6.0))
        # a blind ego must meet it while it is still in the lane, or the family would not test anything
        if _time_to_reach(rear, v0, p["a_max"], p["v_lim"]) < t_out - 0.4:
            return Spawn(kind, _color(rng, kind), rear + kind.length / 2, y0, speed, 1, "cross",
                         cross_start=start, cross_to_y=y1)
    raise ValueError("could not place a crossing pedestrian that a blind ego would meet; "
                     f"check a_brake={p['a_brake']:g}, a_max={p['a_max']:g}, v_lim={p['v_lim']:g}")


def _cut_in_vehicle(rng: np.random.Generator, spec: MapSpec, ego_lane: int, v0: float,
                    p: Mapping[str, float]) -> tuple[Spawn, int]:
    """A slower vehicle in a forward lane beside the ego's that changes into the ego's lane, entering
    it (schema.in_path) with clearance plus the margin even for the fastest possible ego."""
    lanes = [lane for lane in (ego_lane - 1, ego_lane + 1) if 0 <= lane < spec.n_forward]
    lane = int(lanes[int(rng.integers(len(lanes)))])
    kind = _vehicle_type(rng)
    v_cut = float(rng.uniform(0.3, 0.65) * p["v_lim"])
    start = float(rng.uniform(1.0, 3.0))
    lateral = float(rng.uniform(1.0, 2.0))
    # its centre starts one lane width away; it is in path once |y| < lane_width/2 + width/2
    t_in = start + max(spec.lane_width / 2 - kind.width / 2, 0.0) / lateral
    t_seen = t_in + p["dt"]  # the first scored state with it in path is at most one step later
    x_seen, v_seen = _fastest_ego(v0, p["a_max"], p["v_lim"], t_seen)
    need = float(clearance(p, v_seen, v_cut, kind.a_brake, True)) + CLEARANCE_MARGIN
    rear_at_seen = x_seen + need + float(rng.uniform(0.0, 8.0))
    x0 = rear_at_seen - v_cut * t_seen + kind.length / 2
    spawn = Spawn(kind, _color(rng, kind), float(x0), lane_center(spec, lane), v_cut, 1, "drive", lane=lane,
                  v_desired=v_cut, lane_change=LaneChange(start, lane_center(spec, ego_lane), lateral))
    return spawn, lane


def _pedestrian_behind_parked(rng: np.random.Generator, spec: MapSpec, ego_lane: int, v0: float,
                              p: Mapping[str, float]) -> list[Spawn]:
    """A van parked on the kerb right of the ego's (outermost) lane and a pedestrian hidden behind it
    who steps out across the road, entering the ego's lane with clearance for the fastest ego."""
    van = VEHICLE_TYPES[[t.name for t in VEHICLE_TYPES].index("van")]
    lane_y = lane_center(spec, ego_lane)
    half_lane = spec.lane_width / 2
    car_y = spec.road_right - van.width / 2 - 0.15  # wholly outside the lane: never in path
    for _ in range(200):
        kind = PEDESTRIAN_TYPES[int(rng.integers(len(PEDESTRIAN_TYPES)))]
        speed = float(rng.uniform(1.0, 1.8))
        y0 = car_y + float(rng.uniform(-0.3, 0.3))
        reach = half_lane + kind.width / 2
        start = float(rng.uniform(0.5, 3.0))
        t_in = start + (abs(lane_y - y0) - reach) / speed
        t_out = start + (abs(lane_y - y0) + reach) / speed
        x_seen, v_seen = _fastest_ego(v0, p["a_max"], p["v_lim"], t_in + p["dt"])
        rear = (x_seen + float(clearance(p, v_seen, 0.0, kind.a_brake, False)) + CLEARANCE_MARGIN
                + float(rng.uniform(0.0, 4.0)))
        if _time_to_reach(rear, v0, p["a_max"], p["v_lim"]) < t_out - 0.4:
            van_front = rear - float(rng.uniform(0.3, 0.9))
            return [Spawn(van, _color(rng, van), van_front - van.length / 2, car_y, 0.0, 1, "parked"),
                    Spawn(kind, _color(rng, kind), rear + kind.length / 2, y0, speed, 1, "cross",
                          cross_start=start, cross_to_y=spec.road_left + 0.7)]
    raise ValueError("could not place a pedestrian behind a parked van that a blind ego would meet; "
                     f"check a_brake={p['a_brake']:g}, a_max={p['a_max']:g}, v_lim={p['v_lim']:g}")


def make_scenario(family: str, map_name: str, seed: int, params: Mapping[str, float]) -> Scenario:
    """The scenario `family` on map `map_name` for `seed`, sized by the rule file's parameters."""
    if family not in FAMILIES:
        raise ValueError(f"unknown scenario {family!r}; scenarios are: {', '.join(FAMILIES)}")
    missing = [k for k in _REQUIRED_PARAMS if k not in params]
    if missing:
        raise ValueError(f"scenario generation needs rule parameters {', '.join(missing)}")
    spec = get_map(map_name)
    p = {k: float(params[k]) for k in _REQUIRED_PARAMS}
    check_braking_limits(p["a_brake"])
    rng = _rng(seed, family, map_name)
    scenario_v_lim = None
    if family == "highway_lead_brake":
        scenario_v_lim = float(HIGHWAY_SPEED_LIMITS[int(rng.integers(len(HIGHWAY_SPEED_LIMITS)))])
        p["v_lim"] = scenario_v_lim
    v_lim = p["v_lim"]
    ego_lane = int(rng.integers(spec.n_forward))
    if family == "ped_behind_parked":
        ego_lane = 0  # the outermost lane, beside the kerb the van is parked on
    ego_y = lane_center(spec, ego_lane)
    spawns: list[Spawn] = []

    if family == "fog_stopped_vehicle":
        v0 = v_lim
        kind = _vehicle_type(rng)
        gap = max(float(rng.uniform(80.0, 140.0)),
                  float(clearance(p, v0, 0.0, kind.a_brake, True)) + CLEARANCE_MARGIN + 5.0)
        spawns.append(Spawn(kind, _color(rng, kind), gap + kind.length / 2, ego_y, 0.0, 1, "parked",
                            lane=ego_lane))
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.0)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    elif family == "highway_lead_brake":
        v0 = v_lim
        # no motorbikes: 0.8 m wide, one is under the 96 px camera's 4-pixel box limit beyond ~60 m,
        # short of its clearance at 25 m/s; even perfect 2D boxes would see it too late
        kind = VEHICLE_TYPES[int(rng.choice(3, p=_VEHICLE_WEIGHTS[:3] / _VEHICLE_WEIGHTS[:3].sum()))]
        v_lead = float(rng.uniform(0.6, 0.9) * v_lim)
        gap = float(clearance(p, v0, v_lead, kind.a_brake, True)) + CLEARANCE_MARGIN + float(rng.uniform(5.0, 25.0))
        brake = BrakeEvent(float(rng.uniform(1.0, 3.0)), float(rng.uniform(0.7, 1.0) * kind.a_brake),
                           float(rng.uniform(3.0, 8.0)))
        spawns.append(Spawn(kind, _color(rng, kind), gap + kind.length / 2, ego_y, v_lead, 1, "drive",
                            lane=ego_lane, v_desired=v_lead, brake=brake))
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.0)
    elif family == "cut_in":
        v0 = float(rng.uniform(0.85, 1.0) * v_lim)
        cutter, lane = _cut_in_vehicle(rng, spec, ego_lane, v0, p)
        spawns.append(cutter)
        # no other traffic in the two lanes the cut-in uses: its speed stays constant until it is in
        spawns += [sp for sp in _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.0)
                   if sp.lane != lane]
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    elif family == "ped_behind_parked":
        v0 = float(rng.uniform(0.7, 1.0) * v_lim)
        spawns += _pedestrian_behind_parked(rng, spec, ego_lane, v0, p)
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.0)
    elif family == "empty_road":
        v0 = float(rng.uniform(0.0, 0.9) * v_lim)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    elif family == "distractors":
        v0 = float(rng.uniform(0.5, 1.0) * v_lim)
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 2.0, v_lim, brake_prob=0.35)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(2, 6)), at_kerb=True)
    elif family == "lead_brake":
        v0 = float(rng.uniform(0.6, 1.0) * v_lim)
        kind = _vehicle_type(rng)
        v_lead = float(rng.uniform(0.5, 0.95) * v_lim)
        gap = float(clearance(p, v0, v_lead, kind.a_brake, True)) + CLEARANCE_MARGIN
        gap += float(rng.uniform(1.0, 12.0))
        brake = BrakeEvent(float(rng.uniform(1.0, 3.5)), float(rng.uniform(0.6, 1.0) * kind.a_brake),
                           float(rng.uniform(1.5, 5.0)))
        spawns.append(Spawn(kind, _color(rng, kind), gap + kind.length / 2, ego_y, v_lead, 1, "drive",
                            lane=ego_lane, v_desired=v_lead, brake=brake))
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.2)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    elif family == "ped_crossing":
        v0 = float(rng.uniform(0.6, 1.0) * v_lim)
        spawns.append(_crossing_pedestrian(rng, spec, ego_lane, v0, p))
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.0)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    else:  # stopped_vehicle
        v0 = float(rng.uniform(0.6, 1.0) * v_lim)
        kind = _vehicle_type(rng)
        gap = max(float(clearance(p, v0, 0.0, kind.a_brake, True)) + CLEARANCE_MARGIN
                  + float(rng.uniform(2.0, 15.0)), float(rng.uniform(20.0, 70.0)))
        spawns.append(Spawn(kind, _color(rng, kind), gap + kind.length / 2, ego_y, 0.0, 1, "parked",
                            lane=ego_lane))
        spawns += _other_lanes_traffic(rng, spec, ego_lane, 0.5, v_lim, brake_prob=0.2)
        spawns += _sidewalk_pedestrians(rng, spec, int(rng.integers(0, 3)), at_kerb=False)
    return Scenario(family, map_name, int(seed), ego_lane, v0, tuple(spawns), scenario_v_lim)
