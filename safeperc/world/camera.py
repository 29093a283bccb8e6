"""The ego's camera: PyBullet TinyRenderer buffers -> metric depth, fog, exact 2D boxes -> `Frame`.

Data flow: scene.py places bodies; `render_buffers` renders RGB/depth-buffer/segmentation from the
ego's pose; `make_frame` turns them into a `Frame` (the sensor record the detector trains on and the
closed loop observes), joining each visible actor's ground truth. `box_from_detection` goes back:
a 2D box + depth + radar speed -> a `Box3D` in the ego frame, for a detector's 3D fusion.

Camera model (`CameraSpec`): a pinhole at `height` above the road, `mount_x` metres ahead of the ego's
front bumper (0 = on it) on the ego's centre line, looking along the lane with `pitch_deg` (negative
= down). Square images; `fov_deg` is the vertical (= horizontal) field of view; focal length in
pixels f = (resolution / 2) / tan(fov / 2); principal point at the image centre. Pixel coordinates are
continuous: column u in [0, W] to the right, row v in [0, H] downwards; pixel (row i, col j) covers
[j, j+1) x [i, i+1).

Depth: PyBullet's buffer value b in [0, 1] becomes the metric z-depth along the optical axis,
z = f·n / (f − (f − n)·b) (n = near, f = far); background pixels read z = far.

Fog: I' = I·t + A·(1 − t), t = exp(−k·z) on the z-depth, with k = FOG_K_PER_DENSITY · density
(density 0-100; 20 -> k = 0.03 /m, 40 -> 0.06, 60 -> 0.09, 100 -> 0.15; visibility ≈ 3/k: 100 m, 50 m,
33 m, 20 m) and airlight A = FOG_AIRLIGHT.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet

from safeperc.world.actors import RGB, class_type
from safeperc.world.schema import Box3D

FOG_K_PER_DENSITY: float = 0.0015  # extinction coefficient (1/m) per unit of fog density
FOG_AIRLIGHT: tuple[int, int, int] = (200, 203, 208)
MIN_BOX_PIXELS: int = 4  # an actor covering fewer visible pixels gets no 2D box


@dataclass(frozen=True)
class CameraSpec:
    """Intrinsics and mounting of the ego camera (module docstring)."""

    resolution: int = 96  # square images: resolution x resolution
    fov_deg: float = 45.0
    near: float = 0.1
    far: float = 150.0
    height: float = 1.5  # above the road (m)
    pitch_deg: float = -4.0  # negative looks down
    mount_x: float = -1.5  # ahead of the ego's front bumper (m); -1.5: behind the windscreen, so that
    # an object at the standstill gap d_0 = 1 m still shows its lower body and its rear face lies
    # 2.5 m from the camera, far outside the near plane (docs/world.md, "Camera, depth, fog")

    def __post_init__(self) -> None:
        if not 16 <= self.resolution <= 1024:
            raise ValueError(f"camera resolution must be within 16..1024 pixels, got {self.resolution}")
        if not 0 < self.near < self.far:
            raise ValueError(f"camera needs 0 < near < far, got near={self.near}, far={self.far}")

    # Derived once per camera (cached_property: the frozen fields cannot change; every step reads
    # them in the view matrix, the radar association and the fusion). The arrays are read-only.
    @functools.cached_property
    def focal_px(self) -> float:
        return (self.resolution / 2) / np.tan(np.radians(self.fov_deg) / 2)

    @functools.cached_property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors of the camera in the ego frame."""
        p = np.radians(self.pitch_deg)
        forward = np.array([np.cos(p), 0.0, np.sin(p)])
        right = np.array([0.0, -1.0, 0.0])
        up = np.array([-np.sin(p), 0.0, np.cos(p)])
        for axis in (forward, right, up):
            axis.flags.writeable = False
        return forward, right, up

    @functools.cached_property
    def position(self) -> np.ndarray:
        """Camera centre in the ego frame."""
        centre = np.array([self.mount_x, 0.0, self.height])
        centre.flags.writeable = False
        return centre

    def projection_matrix(self) -> tuple[float, ...]:
        return tuple(pybullet.computeProjectionMatrixFOV(self.fov_deg, 1.0, self.near, self.far))

    def view_matrix(self, ego_front_x: float, ego_y: float) -> tuple[float, ...]:
        """View matrix for an ego whose front bumper is at world (ego_front_x, ego_y) facing +x."""
        forward, _, up = self.axes
        eye = self.position + np.array([ego_front_x, ego_y, 0.0])
        return tuple(pybullet.computeViewMatrix(eye.tolist(), (eye + forward).tolist(), up.tolist()))

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Ego-frame ray directions through pixel coordinates (u, v), scaled to unit z-depth: (..., 3)."""
        forward, right, up = self.axes
        half = self.resolution / 2
        x = (np.asarray(u, dtype=np.float64) - half) / self.focal_px
        y = (half - np.asarray(v, dtype=np.float64)) / self.focal_px
        return forward + x[..., None] * right + y[..., None] * up

    def unproject(self, u: float | np.ndarray, v: float | np.ndarray, z: float | np.ndarray) -> np.ndarray:
        """Ego-frame point(s) at z-depth `z` behind pixel coordinates (u, v): (..., 3)."""
        return self.position + np.asarray(z, dtype=np.float64)[..., None] * self.rays(u, v)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ego-frame points (..., 3) -> pixel coordinates u, v and z-depth."""
        forward, right, up = self.axes
        rel = np.asarray(points, dtype=np.float64) - self.position
        z = rel @ forward
        u = self.resolution / 2 + self.focal_px * (rel @ right) / z
        v = self.resolution / 2 - self.focal_px * (rel @ up) / z
        return u, v, z


@dataclass(frozen=True)
class Frame:
    """One camera frame with exact ground truth for every visible actor.

    Per-box arrays have length K (visible actors), sorted nearest-first by `d`.
    """

    rgb: np.ndarray  # (H, W, 3) uint8, fog applied
    depth: np.ndarray  # (H, W) float32 metric z-depth (m), no fog
    seg: np.ndarray  # (H, W) int32 PyBullet body id per pixel, -1 for background
    boxes: np.ndarray  # (K, 4) float32 pixel boxes [x_min, x_max, y_min, y_max] (the paper's order)
    classes: np.ndarray  # (K,) int64 indices into CLASSES
    d: np.ndarray  # (K,) float32 gap along the lane from the ego's front bumper (m), = obj.d
    v: np.ndarray  # (K,) float32 signed speed along the lane (m/s): the radar reading
    in_path: np.ndarray  # (K,) bool, = obj.in_path
    boxes3d: tuple[Box3D, ...]  # (K) ground-truth 3D boxes in the ego frame
    body_ids: np.ndarray  # (K,) int32 segmentation id of each box's actor
    camera: CameraSpec
    fog: float  # fog density 0-100 this frame was rendered with
    radar: Any = None  # perception.radar.RadarScan of the same instant (None: no radar, e.g. detector data)
    ego_v: float = 0.0  # the ego's speed (m/s, wheel odometry) when the frame was taken
    odometry: float = 0.0  # distance (m) the ego's front bumper has travelled since the episode began


def depth_from_buffer(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric z-depth (m) from an OpenGL depth-buffer value in [0, 1] (module docstring)."""
    b = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * b)).astype(np.float32)


def fog_extinction(density: float) -> float:
    """k (1/m) for a fog density 0-100."""
    if not 0.0 <= density <= 100.0:
        raise ValueError(f"fog density must be within 0..100, got {density:g}")
    return FOG_K_PER_DENSITY * density


def apply_fog(rgb: np.ndarray, depth: np.ndarray, density: float,
              airlight: tuple[int, int, int] = FOG_AIRLIGHT) -> np.ndarray:
    """I' = I·t + A·(1 − t), t = exp(−k·z): returns a new uint8 image (the input is unchanged)."""
    k = fog_extinction(density)
    if k == 0.0:
        return rgb.copy()
    t = np.exp(-k * depth.astype(np.float32))[..., None]
    out = rgb.astype(np.float32) * t + np.asarray(airlight, dtype=np.float32) * (1.0 - t)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def boxes_from_seg(seg: np.ndarray, ids: Sequence[int],
                   min_pixels: int = MIN_BOX_PIXELS) -> tuple[np.ndarray, np.ndarray]:
    """Tight pixel boxes of the visible pixels of each body in `ids`.

    Returns (boxes (len(ids), 4) float32 [x_min, x_max, y_min, y_max] in continuous pixel coordinates,
    visible (len(ids),) bool: at least `min_pixels` pixels). Rows of invisible ids are zeros.
    """
    ids = np.asarray(ids, dtype=np.int64)
    boxes = np.zeros((len(ids), 4), dtype=np.float32)
    if len(ids) == 0:
        return boxes, np.zeros(0, dtype=bool)
    width = seg.shape[1]
    # lookup table shifted by one so that background (-1) maps to "not asked for"
    lut = np.full(max(int(ids.max()), int(seg.max()), 0) + 2, -1, dtype=np.int64)
    lut[ids + 1] = np.arange(len(ids))
    which_all = lut[seg.ravel() + 1]
    pixels = np.flatnonzero(which_all >= 0)  # row-major order
    which = which_all[pixels]
    counts = np.bincount(which, minlength=len(ids))
    visible = counts >= min_pixels
    if not visible.any():
        return boxes, visible
    # group pixels by body; a stable sort keeps each group's pixels in row-major order, so its first
    # and last pixel hold its top and bottom rows
    order = np.argsort(which, kind="stable")
    rows, cols = np.divmod(pixels[order], width)
    starts = np.cumsum(counts) - counts
    present = np.flatnonzero(counts > 0)
    x_min = np.minimum.reduceat(cols, starts[present])
    x_max = np.maximum.reduceat(cols, starts[present])
    y_min = rows[starts[present]]
    y_max = rows[starts[present] + counts[present] - 1]
    found = np.empty((len(present), 4), dtype=np.float32)  # column writes: cheaper than np.stack
    found[:, 0], found[:, 1], found[:, 2], found[:, 3] = x_min, x_max + 1, y_min, y_max + 1
    boxes[present] = found
    boxes[~visible] = 0.0
    return boxes, visible


def render_buffers(client: int, camera: CameraSpec, ego_front_x: float,
                   ego_y: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render from the ego's pose: (rgb (H,W,3) uint8, metric z-depth (H,W) float32, seg (H,W) int32)."""
    n = camera.resolution
    _, _, rgba, buffer, seg = pybullet.getCameraImage(
        n, n, camera.view_matrix(ego_front_x, ego_y), camera.projection_matrix(),
        shadow=0, lightDirection=[0.4, -0.3, 1.0], renderer=pybullet.ER_TINY_RENDERER, physicsClientId=client,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(n, n, 4)
    depth = depth_from_buffer(np.asarray(buffer, dtype=np.float32).reshape(n, n), camera.near, camera.far)
    return rgba[..., :3].copy(), depth, np.asarray(seg, dtype=np.int32).reshape(n, n)


@dataclass(frozen=True)
class VisibleTruth:
    """Ground truth of one actor, keyed by its segmentation id (what `make_frame` joins to pixels)."""

    body_id: int
    box: Box3D
    in_path: bool


def make_frame(rgb: np.ndarray, depth: np.ndarray, seg: np.ndarray, truths: Sequence[VisibleTruth],
               camera: CameraSpec, fog: float, sky_color: RGB, radar: Any = None, ego_v: float = 0.0,
               odometry: float = 0.0) -> Frame:
    """Paint the sky, apply fog, and join each visible actor's ground truth to its 2D box (the radar
    scan and the ego's odometry of the same instant ride along)."""
    rgb = np.array(rgb, dtype=np.uint8, order="C")  # a new image (C order: its flat view below is a view)
    sky = np.rint(np.asarray(sky_color) * 255).astype(np.uint8)
    # putmask repeats its values over the flat index: the 3 sky channels land on each sky pixel's 3 bytes
    # (half the time of a boolean-mask assignment of rows)
    np.putmask(rgb.reshape(-1), np.repeat((seg < 0).ravel(), 3), sky)
    if fog > 0:
        rgb = apply_fog(rgb, depth, fog)
    boxes, visible = boxes_from_seg(seg, [t.body_id for t in truths])
    shown = [i for i in np.flatnonzero(visible)]
    shown.sort(key=lambda i: truths[i].box.gap)
    return Frame(
        rgb=rgb,
        depth=depth,
        seg=seg,
        boxes=boxes[shown].reshape(-1, 4),
        classes=np.array([truths[i].box.cls for i in shown], dtype=np.int64),
        d=np.array([truths[i].box.gap for i in shown], dtype=np.float32),
        v=np.array([truths[i].box.speed for i in shown], dtype=np.float32),
        in_path=np.array([truths[i].in_path for i in shown], dtype=bool),
        boxes3d=tuple(truths[i].box for i in shown),
        body_ids=np.array([truths[i].body_id for i in shown], dtype=np.int32),
        camera=camera,
        fog=float(fog),
        radar=radar,
        ego_v=float(ego_v),
        odometry=float(odometry),
    )


def box_from_detection(box_px: Sequence[float], cls: int, depth: np.ndarray | float, speed: float,
                       camera: CameraSpec, score: float = 1.0) -> Box3D:
    """A detector's 2D box + depth + radar speed -> a `Box3D` in the ego frame.

    `depth` is either the frame's depth image (the median z-depth inside the box is used: the object's
    visible face) or one z-depth in metres. The box's bottom-centre pixel is unprojected to that depth:
    it lands on the object's near face, so the 3D centre is half a nominal class length further on.
    The size is the class's nominal size (actors.class_type).
    """
    x_min, x_max, y_min, y_max = (float(c) for c in box_px)
    if not (x_max > x_min and y_max > y_min):
        raise ValueError(f"degenerate 2D box {tuple(box_px)}: need x_max > x_min and y_max > y_min")
    if np.ndim(depth) == 2:
        n = depth.shape[0]
        r0, r1 = int(np.clip(np.floor(y_min), 0, n - 1)), int(np.clip(np.ceil(y_max), 1, n))
        c0, c1 = int(np.clip(np.floor(x_min), 0, n - 1)), int(np.clip(np.ceil(x_max), 1, n))
        z = float(np.median(depth[r0:max(r1, r0 + 1), c0:max(c1, c0 + 1)]))
    else:
        z = float(depth)
    kind = class_type(cls)
    # row y_max - 0.5: the centre of the box's bottom pixel row, which sees the object's near face
    near_face = camera.unproject((x_min + x_max) / 2, y_max - 0.5, z)
    center = (float(near_face[0]) + kind.length / 2, float(near_face[1]), kind.height / 2)
    return Box3D(center, (kind.length, kind.width, kind.height), float(speed), int(cls), float(score))
