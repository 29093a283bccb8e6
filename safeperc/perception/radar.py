"""A simulated automotive radar: range, range-rate and azimuth of the actors in its field of view.

Data flow: world/loop.py calls `scan` once per step with every actor's true 3D box (ego frame), its
lateral speed and the ego's speed -> `RadarScan` (stored in the camera `Frame` as `frame.radar`) ->
perception/fusion.py associates returns with camera boxes.

Sensor model (`RadarSpec`, numbers in the docs table of docs/world.md):
* mounted on the ego's front bumper, centre line, `height` above the road; it looks along the lane;
* one return per actor, from the point of the actor's footprint nearest to the radar (for an object
  ahead: the middle of its rear face, or its nearest corner when it is off-centre), so the range of an
  object straight ahead is its gap obj.d;
* two zones: |azimuth| <= `long_half_fov_deg` out to `long_range`, |azimuth| <= `mid_half_fov_deg` out
  to `mid_range`; nothing closer than `min_range` or behind the bumper;
* occlusion: an actor whose return azimuth lies inside the azimuth span of a nearer actor's footprint
  gives no return (the radar sees the first thing along each bearing; pedestrians behind a parked van
  are hidden until they step out);
* detection probability `p_detect_vehicle` / `p_detect_pedestrian` per actor per scan (a pedestrian
  reflects far less), independent between scans;
* Gaussian noise: range sigma_range + range_noise_per_m * range, range-rate sigma_range_rate, azimuth
  sigma_azimuth_deg; no false returns (clutter returns would only matter through association with a
  camera box, which the gate in fusion.py bounds; not modelled);
* range-rate is the radial component of the relative velocity (object minus ego, along-lane and lateral).
Deterministic: the noise comes from the generator the caller owns (one per episode, seeded from the
scenario).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

PEDESTRIAN_CLASSES = frozenset({4})  # actors.CLASSES index of "pedestrian" (append-only contract)


@dataclass(frozen=True)
class RadarSpec:
    """Field of view and noise of the simulated radar (module docstring)."""

    height: float = 0.5  # m above the road, on the front bumper
    min_range: float = 0.2  # m
    long_range: float = 160.0  # m, narrow zone
    long_half_fov_deg: float = 10.0
    mid_range: float = 70.0  # m, wide zone
    mid_half_fov_deg: float = 45.0
    sigma_range: float = 0.05  # m
    range_noise_per_m: float = 0.001  # m of extra sigma per metre of range
    sigma_range_rate: float = 0.1  # m/s
    sigma_azimuth_deg: float = 0.3
    p_detect_vehicle: float = 0.98
    p_detect_pedestrian: float = 0.85

    def __post_init__(self) -> None:
        if not 0 < self.min_range < min(self.mid_range, self.long_range):
            raise ValueError(f"radar needs 0 < min_range < ranges, got {self.min_range}")
        for p in (self.p_detect_vehicle, self.p_detect_pedestrian):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"detection probabilities lie in [0, 1], got {p}")


@dataclass(frozen=True)
class RadarScan:
    """The returns of one scan, R of them (no order)."""

    range: np.ndarray  # (R,) m
    range_rate: np.ndarray  # (R,) m/s, > 0 opening
    azimuth: np.ndarray  # (R,) rad, > 0 to the left
    actor: np.ndarray  # (R,) int64 index into the boxes the scan was made from (truth: tests, tables only)

    def __len__(self) -> int:
        return len(self.range)

    @staticmethod
    def empty() -> RadarScan:
        return RadarScan(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))


def scan(spec: RadarSpec, boxes: Sequence[Any], lateral_speed: np.ndarray, ego_v: float,
         rng: np.random.Generator) -> RadarScan:
    """One radar scan of the actors `boxes` (schema.Box3D, ego frame) moving sideways at `lateral_speed`.

    Vectorized over actors; consumes the same number of random draws for any scene of the same size.
    """
    n = len(boxes)
    if n == 0:
        return RadarScan.empty()
    center = np.array([b.center for b in boxes], dtype=np.float64)  # (A, 3)
    size = np.array([b.size for b in boxes], dtype=np.float64)  # (A, 3)
    speed = np.array([b.speed for b in boxes], dtype=np.float64)  # (A,)
    ped = np.array([b.cls in PEDESTRIAN_CLASSES for b in boxes])
    lo, hi = center[:, :2] - size[:, :2] / 2, center[:, :2] + size[:, :2] / 2
    near = np.minimum(np.maximum(0.0, lo), hi)  # (A, 2): nearest footprint point to the radar at the origin
    rng_true = np.hypot(near[:, 0], near[:, 1])
    az_true = np.arctan2(near[:, 1], near[:, 0])
    ahead = near[:, 0] > 0.0
    in_fov = ahead & (rng_true >= spec.min_range) & (
        ((np.abs(az_true) <= np.radians(spec.long_half_fov_deg)) & (rng_true <= spec.long_range))
        | ((np.abs(az_true) <= np.radians(spec.mid_half_fov_deg)) & (rng_true <= spec.mid_range)))
    # azimuth span of each footprint's near face, seen from the radar
    face_x = np.maximum(lo[:, 0], 1e-3)
    span_lo = np.arctan2(lo[:, 1], face_x)
    span_hi = np.arctan2(hi[:, 1], face_x)
    nearer = rng_true[None, :] < rng_true[:, None]  # [i, j]: j is nearer than i
    covers = (span_lo[None, :] <= az_true[:, None]) & (az_true[:, None] <= span_hi[None, :]) & ahead[None, :]
    occluded = (nearer & covers).any(axis=1)
    # draws of fixed shape: the noise of one actor does not depend on which others are visible
    u = rng.random(n)
    noise = rng.standard_normal((n, 3))
    detected = u < np.where(ped, spec.p_detect_pedestrian, spec.p_detect_vehicle)
    keep = np.flatnonzero(in_fov & ~occluded & detected)
    rel_v = np.empty((n, 2))  # (A, 2): along and across the lane
    rel_v[:, 0], rel_v[:, 1] = speed - ego_v, lateral_speed
    rate_true = np.einsum("ij,ij->i", near, rel_v) / np.maximum(rng_true, 1e-9)
    sigma_r = spec.sigma_range + spec.range_noise_per_m * rng_true
    return RadarScan(
        range=np.maximum(rng_true + sigma_r * noise[:, 0], 0.0)[keep],
        range_rate=(rate_true + spec.sigma_range_rate * noise[:, 1])[keep],
        azimuth=(az_true + np.radians(spec.sigma_azimuth_deg) * noise[:, 2])[keep],
        actor=keep.astype(np.int64),
    )
