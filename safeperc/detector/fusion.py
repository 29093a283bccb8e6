"""3D fusion: the detector's 2D boxes + the depth image + radar speed -> 3D objects -> world schema.

Data flow (paper, section IV-A): `Detections` (policy.py) and the camera `Frame` they came from ->
per box a robust depth (a low percentile of the depth pixels inside the box: the object stands in
front of whatever else the box holds) and a radar speed (`radar_speeds`) -> `camera.box_from_detection`
-> `Box3D`s (centre, size, speed, class, score) -> `schema.boxes_to_state`, the same conversion the
ground truth goes through, so the controller consumes perceived objects in exactly the format the
rules consume real ones.

This is the untracked, per-frame fusion (kept for RL fine-tuning's per-box attribution). The closed
loop's controller reads safeperc/perception/ instead: the simulated radar (range, range-rate) paired
with camera boxes, depth from unprojected pixels, and a Kalman tracker (docs/world.md).

The radar here is simulated from the frame: a box's reading is the speed of the actor that owns the most
pixels inside it (from the segmentation buffer), and 0 m/s when no actor does (the radar sees a
static return from road, clutter or nothing).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from safeperc.detector.policy import Detections, DetectorPolicy
from safeperc.world.camera import Frame, box_from_detection
from safeperc.world.schema import Box3D, LaneFrame, boxes_to_state


@dataclass(frozen=True)
class FusionConfig:
    score_threshold: float = 0.5
    """Boxes whose class-token score is below this are not objects for the controller."""
    depth_percentile: float = 25.0
    """Percentile of the depth pixels inside a box taken as the object's depth (docs/detector.md)."""


def pixel_window(box: Sequence[float], size: int) -> tuple[slice, slice]:
    """Rows and columns of the pixels a box `[x_min, x_max, y_min, y_max]` covers (at least one)."""
    x_min, x_max, y_min, y_max = (float(c) for c in box)
    c0 = int(np.clip(np.floor(x_min), 0, size - 1))
    r0 = int(np.clip(np.floor(y_min), 0, size - 1))
    c1 = int(np.clip(np.ceil(x_max), c0 + 1, size))
    r1 = int(np.clip(np.ceil(y_max), r0 + 1, size))
    return slice(r0, r1), slice(c0, c1)


def box_depth(depth: np.ndarray, box: Sequence[float], percentile: float) -> float:
    """Robust z-depth (m) of the object in `box`: a low percentile of the depth pixels it covers."""
    rows, cols = pixel_window(box, depth.shape[0])
    return float(np.percentile(depth[rows, cols], percentile))


def radar_speeds(frame: Frame, boxes: np.ndarray) -> np.ndarray:
    """(K,) simulated radar speed (m/s) of each box (module docstring)."""
    speeds = np.zeros(len(boxes), dtype=np.float64)
    if len(frame.body_ids) == 0:
        return speeds
    speed_of = dict(zip(frame.body_ids.tolist(), frame.v.tolist()))
    for i, box in enumerate(boxes):
        rows, cols = pixel_window(box, frame.seg.shape[0])
        ids, counts = np.unique(frame.seg[rows, cols], return_counts=True)
        actors = [(n, speed_of[b]) for b, n in zip(ids.tolist(), counts.tolist()) if b in speed_of]
        if actors:
            speeds[i] = max(actors)[1]
    return speeds


def fuse(detections: Detections, frame: Frame, config: FusionConfig = FusionConfig()) -> tuple[Box3D, ...]:
    """One image's detections -> `Box3D`s in the ego frame (boxes below the score threshold dropped)."""
    keep = np.flatnonzero(detections.scores >= config.score_threshold)
    boxes = np.asarray(detections.boxes, dtype=np.float64)[keep].reshape(-1, 4)
    # Quantized boxes can have zero width; the detection is still an object, one pixel wide.
    boxes[:, 1] = np.maximum(boxes[:, 1], boxes[:, 0] + 1.0)
    boxes[:, 3] = np.maximum(boxes[:, 3], boxes[:, 2] + 1.0)
    speeds = radar_speeds(frame, boxes)
    return tuple(
        box_from_detection(box, int(detections.classes[k]),
                           box_depth(frame.depth, box, config.depth_percentile), float(speed), frame.camera,
                           float(detections.scores[k]))
        for box, k, speed in zip(boxes, keep, speeds)
    )


def perceived_state(detections: Detections, frame: Frame, lane: LaneFrame, max_objects: int,
                    config: FusionConfig = FusionConfig()) -> dict[str, np.ndarray]:
    """Detections -> the rulebook world schema's object arrays, via the world's own conversion."""
    return boxes_to_state(fuse(detections, frame, config), lane, max_objects)


def perceive(policy: DetectorPolicy, frames: Sequence[Frame],
             config: FusionConfig = FusionConfig()) -> list[tuple[Box3D, ...]]:
    """Greedy detection on a batch of frames (one forward pass for all) -> each frame's `Box3D`s."""
    detections = policy.detect(np.stack([f.rgb for f in frames]))
    return [fuse(d, f, config) for d, f in zip(detections, frames)]


def detector_perception(policy: DetectorPolicy,
                        config: FusionConfig = FusionConfig()) -> Callable[[Frame], tuple[Box3D, ...]]:
    """A `loop.Perception` (Frame -> 3D boxes) that runs the detector greedily on each frame."""
    return lambda frame: perceive(policy, [frame], config)[0]
