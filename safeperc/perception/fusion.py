"""Camera + radar fusion: 2D boxes, the depth image and the radar scan -> one measurement per box.

Data flow: a frame's 2D boxes (a detector's or the exact ones) -> `camera_measurements` (the box's
pixels unprojected at their metric depth: the near face of what stands above the road inside the
box) -> `associate` radar returns (world/loop.py puts the scan in `frame.radar`) -> `measure` ->
`Measurements` (gap, lateral offset, along-lane speed where the radar saw the object, noise) ->
perception/tracker.py.

Camera depth. Every pixel of the box is unprojected at its own z-depth (camera.unproject), which
gives exact 3D points for the rendered depth buffer; points less than `min_height` above the road
(road, kerb, markings) and background pixels are dropped; the gap is the `near_percentile`-th
percentile of the remaining points' x (the object's near face: what stands behind it is farther) and
the lateral offset from the object's inner edge (`camera_measurements`). A box without a single
point above the road holds no object and is dropped, and so is a box cut by one side of the image
with no radar return (an object leaving the view beside the ego) (the plausibility filter NOTES.md asks for:
fog makes a detector emit boxes on empty road). This does not depend on where the box's bottom edge
is, so a vehicle whose lower body leaves the image, or a motorbike whose box is its rider's, still
gets the gap of its nearest visible part. Where boxes overlap, each is measured from its own pixels
(those outside the other boxes, when there are enough), and a box whose inner edge lies under a nearer
box gets a loose lateral sigma (`camera_measurements`): a partly hidden object neither takes its
occluder's depth nor drifts into the lane as more of it comes into view.

Association. A radar return becomes a point at the radar's height; it may pair with a box when it
projects into the box's columns (± `gate_px`) and its x lies within `gate_abs + gate_rel · gap` of the
camera gap; pairs are taken greedily, closest in x first, each box and return at most once. A paired
box takes the radar's range (x = range · cos azimuth) and its speed (ego speed + range-rate ·
range / x; lateral motion neglected, exact for vehicles in their lanes); the lateral offset stays the
camera's (the camera is better at angles, the radar at range). The returns no box took go to the
tracker as `RadarReturns`: they may keep a confirmed track measured while the camera misses it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeperc.perception.radar import RadarSpec
from safeperc.world.actors import class_type


@dataclass(frozen=True)
class FusionSpec:
    """Parameters of the camera measurement, the radar gate and the measurement noise the tracker uses."""

    score_threshold: float = 0.5  # boxes below this detector score are not objects
    min_height: float = 0.2  # m: points lower than this are road, kerb or markings
    near_percentile: float = 10.0  # of the above-road points' x: the near face
    side_depth: float = 1.5  # m behind the near face whose points give the inner edge (lateral offset)
    edge_percentile: float = 3.0  # robust min / max of those points' y
    face_tolerance: float = 0.3  # m in front of the near face still counted as the object
    exclusive_fraction: float = 0.25  # of a box's points outside every other box: enough to measure it alone
    hidden_margin: float = 1.0  # m: a box nearer than this hides the inner edge of one it overlaps
    hidden_lateral_sigma: float = 2.0  # m, lateral sigma of a box whose inner edge is hidden
    gate_px: float = 1.5  # columns a radar return may fall outside a box
    gate_abs: float = 1.5  # m
    gate_rel: float = 0.02  # of the camera gap (the camera's depth points are exact to centimetres)
    camera_sigma: float = 0.1  # m, gap noise of the camera measurement at 0 m ...
    camera_sigma_per_m: float = 0.01  # ... growing with the gap
    lateral_sigma: float = 0.1  # m ...
    lateral_sigma_per_m: float = 0.005  # ... growing with the gap


@dataclass(frozen=True)
class Measurements:
    """K per-box measurements of one frame (ego frame, at the frame's instant)."""

    gap: np.ndarray  # (K,) m, ego's front bumper to the object's near face along the lane
    lateral: np.ndarray  # (K,) m, y of the object's centre (left > 0)
    speed: np.ndarray  # (K,) m/s along the lane; NaN where no radar return was associated
    sigma: np.ndarray  # (K, 3) standard deviations of gap, lateral, speed (speed: inf without radar)
    cls: np.ndarray  # (K,) int64
    score: np.ndarray  # (K,) float
    radar: np.ndarray  # (K,) int64 index of the associated return in frame.radar, -1 for none
    box: np.ndarray | None = None  # (K,) int64 index of the input box each measurement came from
    unpaired: RadarReturns | None = None  # the radar returns no box took

    def __len__(self) -> int:
        return len(self.gap)


@dataclass(frozen=True)
class RadarReturns:
    """The R radar returns of one frame that no camera box took (ego frame, at the frame's instant).

    They never open a track (the radar does not classify, and a track must be seen by the camera to
    exist), but they may keep a confirmed one measured through the camera's misses: the tracker
    updates its gap and speed from them (perception/tracker.py)."""

    gap: np.ndarray  # (R,) m, x of the return's point (range cos azimuth)
    lateral: np.ndarray  # (R,) m, y of the return's point: the footprint's nearest point, not its centre
    speed: np.ndarray  # (R,) m/s along the lane; NaN where the geometry makes it unusable
    sigma: np.ndarray  # (R, 3) standard deviations of gap, lateral (of the point), speed

    def __len__(self) -> int:
        return len(self.gap)


NO_RETURNS = RadarReturns(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 3)))


def radar_speed(ego_v: float, r: np.ndarray, az: np.ndarray, rate: np.ndarray, radar: RadarSpec
                ) -> tuple[np.ndarray, np.ndarray]:
    """Along-lane speed (ego speed + range-rate · range / x) and its sigma of each return; NaN / inf
    where the return lies more than 60 degrees off the lane or within 0.3 m (lateral motion neglected,
    exact for vehicles in their lanes)."""
    x = r * np.cos(az)
    ahead = x > 0.3
    ratio = r / np.where(ahead, x, 1.0)
    usable = ahead & (ratio < 2.0)
    speed = np.where(usable, ego_v + rate * ratio, np.nan)
    sigma = np.where(usable, radar.sigma_range_rate * ratio + 0.05, np.inf)
    return speed, sigma


@functools.lru_cache(maxsize=8)
def _pixel_ray_planes(camera: Any) -> np.ndarray:
    """(3, H, W) ego-frame ray of every pixel centre, scaled to unit z-depth, one contiguous plane per
    axis (x, y, z: the fusion reads one axis of a window at a time); cached per camera, read-only."""
    n = camera.resolution
    v, u = np.mgrid[0:n, 0:n].astype(np.float64) + 0.5
    planes = np.ascontiguousarray(camera.rays(u, v).transpose(2, 0, 1))
    planes.flags.writeable = False  # shared by every caller with an equal camera: nobody may edit it
    return planes


def _quantile(x: np.ndarray, q: float) -> float:
    """The element of rank round(q (len - 1)) (an actual value, like method="nearest"), by partition."""
    k = int(round(q * (len(x) - 1)))
    return float(np.partition(x, k)[k])


def camera_measurements(frame: Any, boxes: np.ndarray, classes: np.ndarray, spec: FusionSpec = FusionSpec()
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gap, lateral, has_object, truncated, inner_hidden) of each pixel box [x_min, x_max, y_min, y_max]
    (the last three bool).

    The lateral offset comes from the object's inner edge (the one nearest the ego's centre line, what
    obj.in_path depends on): the `edge_percentile`-th percentile of |y| over the points within
    `side_depth` of the near face, plus half the class's nominal width; an object whose points straddle
    the centre line gets the middle of their y range. A box touching the image's left or right border
    on one side only is `truncated`: the object is leaving the view sideways (beside the ego), and its
    nearest visible point need not be its nearest point, nor its visible edge its inner edge. (A box
    cut on both sides is an object straight ahead that fills the view: its near face is in view.)

    Overlapping boxes. Where boxes overlap, the pixels of the overlap belong to whichever object is in
    front, and a partly hidden object's box may hold more of its occluder than `near_percentile` (it
    then took the occluder's gap: a parked car at 22 m measured at 13 m). So a box is measured from its
    pixels outside every other box when they are at least `exclusive_fraction` of its points (else from
    all of them: a pedestrian in front of a car lies inside the car's box). And a box whose inner edge
    (the side towards the lane centre) lies under a box nearer by `hidden_margin` is `inner_hidden`:
    its visible edge is only a bound on the object's inner edge (an oncoming car emerging beside the
    lead is seen farther out than it is, then less so, which the tracker would read as a lateral
    speed into the lane). `measure` gives such a lateral offset `hidden_lateral_sigma`.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    k = len(boxes)
    gap, lateral, ok = np.zeros(k), np.zeros(k), np.zeros(k, dtype=bool)
    n = frame.depth.shape[0]
    truncated = (boxes[:, 0] <= 0.5) ^ (boxes[:, 1] >= n - 0.5)  # cut on one side: leaving the view
    hidden = np.zeros(k, dtype=bool)
    if k == 0:
        return gap, lateral, ok, truncated, hidden
    ray_x, ray_y, ray_z = _pixel_ray_planes(frame.camera)
    position = frame.camera.position
    far = frame.camera.far * 0.999
    halves = [class_type(int(c)).width / 2 for c in classes]
    # pixel windows: [c0, c1) x [r0, r1), at least one pixel, inside the image (np.minimum/np.maximum:
    # the same as np.clip on these finite values, at a fraction of its call cost)
    first = np.minimum(np.maximum(np.floor(boxes[:, 0::2]), 0), n - 1).astype(int)  # (K, 2): c0, r0
    last = np.maximum(np.minimum(np.maximum(np.ceil(boxes[:, 1::2]), 1), n).astype(int), first + 1)  # c1, r1
    c0s, r0s = first[:, 0], first[:, 1]
    c1s, r1s = last[:, 0], last[:, 1]
    boxes_over = np.zeros(frame.depth.shape, dtype=np.int32)  # how many boxes hold each pixel
    for i in range(k):
        boxes_over[r0s[i]:r1s[i], c0s[i]:c1s[i]] += 1
    for i in range(k):
        # each pixel's ego-frame point is position + depth * ray, one axis at a time: z over the window
        # (what is solid), x and y only over the solid pixels (the same values as the (h, w, 3) points)
        win = (slice(r0s[i], r1s[i]), slice(c0s[i], c1s[i]))
        depth = frame.depth[win]
        depth64 = depth.astype(np.float64)
        solid = (position[2] + depth64 * ray_z[win] >= spec.min_height) & (depth < far)  # above the road, not sky
        shared = boxes_over[win] > 1  # pixels inside another box too
        if shared.any():
            alone = solid & ~shared
            n_alone = np.count_nonzero(alone)
            if n_alone and n_alone >= spec.exclusive_fraction * np.count_nonzero(solid):
                solid = alone
        solid_depth = depth64[solid]
        if len(solid_depth) == 0:
            continue
        xs = position[0] + solid_depth * ray_x[win][solid]
        near = _quantile(xs, spec.near_percentile / 100)  # an actual point
        # the near face and the side behind it; points well in front of the near face are occluders
        # (they are fewer than near_percentile of the box), not the object
        face = (xs >= near - spec.face_tolerance) & (xs <= near + spec.side_depth)
        ys = position[1] + solid_depth[face] * ray_y[win][solid][face]
        q = spec.edge_percentile / 100
        kl, kh = int(round(q * (len(ys) - 1))), int(round((1 - q) * (len(ys) - 1)))
        part = np.partition(ys, (kl, kh))
        lo, hi = float(part[kl]), float(part[kh])
        if lo < 0 < hi:
            y = (lo + hi) / 2
        else:
            y = lo + halves[i] if lo >= 0 else hi - halves[i]
        gap[i], lateral[i], ok[i] = near, float(y), True
    rows_meet = (r0s[:, None] < r1s[None, :]) & (r0s[None, :] < r1s[:, None])  # (i, j): rows overlap
    nearer = ok[None, :] & (gap[None, :] < gap[:, None] - spec.hidden_margin)  # (i, j): j in front of i
    left = lateral > 0  # +y is the image's left: the inner edge of a left object is its box's right side
    inner = np.where(left, boxes[:, 1], boxes[:, 0])
    under = np.where(left[:, None], (boxes[None, :, 0] - 1 <= inner[:, None]) & (inner[:, None] < boxes[None, :, 1]),
                     (boxes[None, :, 0] < inner[:, None]) & (inner[:, None] <= boxes[None, :, 1] + 1))
    hidden = ok & (rows_meet & nearer & under).any(axis=1)
    return gap, lateral, ok, truncated, hidden


def associate(frame: Any, boxes: np.ndarray, camera_gap: np.ndarray, radar: RadarSpec,
              spec: FusionSpec = FusionSpec()) -> np.ndarray:
    """(K,) index of the radar return paired with each box, -1 for none (module docstring)."""
    scan = frame.radar
    k = len(camera_gap)
    pairing = np.full(k, -1, dtype=np.int64)
    if scan is None or len(scan) == 0 or k == 0:
        return pairing
    x = scan.range * np.cos(scan.azimuth)
    y = scan.range * np.sin(scan.azimuth)
    pts = np.empty((len(x), 3))  # (R, 3) points at the radar's height (column writes: cheaper than np.stack)
    pts[:, 0], pts[:, 1], pts[:, 2] = x, y, radar.height
    u, _, z = frame.camera.project(pts)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    in_cols = ((u[None, :] >= boxes[:, :1] - spec.gate_px) & (u[None, :] <= boxes[:, 1:2] + spec.gate_px)
               & (z[None, :] > 0))
    dx = np.abs(x[None, :] - camera_gap[:, None])  # (K, R)
    ok = in_cols & (dx <= spec.gate_abs + spec.gate_rel * np.maximum(camera_gap[:, None], 0.0))
    cost = np.where(ok, dx, np.inf)
    for flat in np.argsort(cost, axis=None):
        i, j = divmod(int(flat), cost.shape[1])
        if not np.isfinite(cost[i, j]):
            break
        if pairing[i] < 0 and j not in pairing:
            pairing[i] = j
    return pairing


def measure(frame: Any, boxes: np.ndarray, classes: np.ndarray, scores: np.ndarray, radar: RadarSpec,
            spec: FusionSpec = FusionSpec()) -> Measurements:
    """One frame's boxes (score >= threshold, with something above the road) -> `Measurements`."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    classes = np.asarray(classes, dtype=np.int64).reshape(-1)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    keep = scores >= spec.score_threshold
    source = np.flatnonzero(keep)  # which input box each kept row is (the RL attribution needs it)
    boxes, classes, scores = boxes[keep], classes[keep], scores[keep]
    boxes[:, 1] = np.maximum(boxes[:, 1], boxes[:, 0] + 1.0)  # quantized boxes can be 0 px wide
    boxes[:, 3] = np.maximum(boxes[:, 3], boxes[:, 2] + 1.0)
    gap, lateral, ok, truncated, hidden = camera_measurements(frame, boxes, classes, spec)
    boxes, classes, scores, gap, lateral, truncated, hidden = (boxes[ok], classes[ok], scores[ok], gap[ok],
                                                               lateral[ok], truncated[ok], hidden[ok])
    source = source[ok]
    pairing = associate(frame, boxes, gap, radar, spec)
    # a box leaving the view sideways with no radar return measures nothing reliable: dropped (its
    # track, if any, coasts); with a return, the radar gives its range
    usable_box = ~truncated | (pairing >= 0)
    boxes, classes, scores, gap, lateral, pairing, truncated, hidden = (
        boxes[usable_box], classes[usable_box], scores[usable_box], gap[usable_box], lateral[usable_box],
        pairing[usable_box], truncated[usable_box], hidden[usable_box])
    source = source[usable_box]
    speed = np.full(len(gap), np.nan)
    sigma = np.empty((len(gap), 3))
    sigma[:, 0] = spec.camera_sigma + spec.camera_sigma_per_m * np.abs(gap)
    sigma[:, 1] = spec.lateral_sigma + spec.lateral_sigma_per_m * np.abs(gap)
    sigma[:, 2] = np.inf
    sigma[hidden, 1] = np.maximum(sigma[hidden, 1], spec.hidden_lateral_sigma)
    scan = frame.radar
    if scan is None or len(scan) == 0:
        return Measurements(gap, lateral, speed, sigma, classes, scores, pairing, source, NO_RETURNS)
    scan_speed, scan_sigma = radar_speed(frame.ego_v, scan.range, scan.azimuth, scan.range_rate, radar)
    scan_sigma_r = radar.sigma_range + radar.range_noise_per_m * scan.range
    paired = np.flatnonzero(pairing >= 0)
    if len(paired):
        j = pairing[paired]
        r, az = scan.range[j], scan.azimuth[j]
        x = r * np.cos(az)
        gap[paired] = x
        # a box cut by the image side: the return's point (the footprint's nearest corner) gives the
        # inner edge where the camera sees only part of the object
        cut = truncated[paired]
        if cut.any():
            y_in = (r * np.sin(az))[cut]
            half = np.array([class_type(int(c)).width / 2 for c in classes[paired][cut]])
            lateral[paired[cut]] = y_in + np.sign(y_in) * half
        sigma[paired, 0] = scan_sigma_r[j]
        speed[paired], sigma[paired, 2] = scan_speed[j], scan_sigma[j]
    free = np.ones(len(scan), dtype=bool)  # the returns no box took
    free[pairing[paired]] = False
    r, az, sigma_r = scan.range[free], scan.azimuth[free], scan_sigma_r[free]
    free_sigma = np.empty((len(r), 3))
    free_sigma[:, 0], free_sigma[:, 1], free_sigma[:, 2] = (
        sigma_r, sigma_r + r * np.radians(radar.sigma_azimuth_deg), scan_sigma[free])
    unpaired = RadarReturns(r * np.cos(az), r * np.sin(az), scan_speed[free], free_sigma)
    return Measurements(gap, lateral, speed, sigma, classes, scores, pairing, source, unpaired)
