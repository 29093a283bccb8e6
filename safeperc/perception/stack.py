"""The perception stack the controller reads: 2D boxes -> fusion (camera + radar) -> tracker -> `Box3D`s.

Data flow: a `BoxSource` gives a frame's 2D boxes, classes and scores (`perfect_boxes`: the frame's
exact boxes from the segmentation buffer; `detector_boxes(policy)`: greedy detections) ->
`PerceptionStack.update(frame, boxes, classes, scores)` -> fusion.measure (radar in frame.radar,
odometry in frame.odometry) -> tracker.Tracker -> one `Box3D` per confirmed track (centre half a
nominal class length beyond the tracked near face, the class's nominal size, the tracker's cautious
speed, the mean score) -> Episode.step / step_lockstep -> schema.boxes_to_state -> the controller.

`TrackedPerception` wraps a source and a stack into the loop's `Perception` (Frame -> boxes) with
`reset()`, which run_episode calls before an episode. For lockstep driving see perception/drive.py.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safeperc.perception.fusion import FusionSpec, Measurements, measure
from safeperc.perception.radar import RadarSpec
from safeperc.perception.tracker import Tracker, TrackerSpec, TrackView
from safeperc.world.actors import class_type
from safeperc.world.camera import Frame
from safeperc.world.schema import Box3D

BoxSource = Callable[[Frame], tuple[np.ndarray, np.ndarray, np.ndarray]]  # frame -> boxes, classes, scores


def perfect_boxes(frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame's exact 2D boxes (visible extent, occlusion included), classes, score 1."""
    return (np.asarray(frame.boxes, np.float64).reshape(-1, 4), np.asarray(frame.classes, np.int64),
            np.ones(len(frame.classes)))


def detector_boxes(policy: Any) -> BoxSource:
    """A source that runs `policy` (detector.policy.DetectorPolicy) greedily on one frame."""
    def source(frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = policy.detect(frame.rgb[None])[0]
        return np.asarray(d.boxes, np.float64), np.asarray(d.classes, np.int64), np.asarray(d.scores, np.float64)
    return source


def track_boxes(tracks: list[TrackView]) -> tuple[Box3D, ...]:
    """Confirmed tracks -> `Box3D`s in the ego frame (module docstring)."""
    out = []
    for t in tracks:
        kind = class_type(t.cls)
        out.append(Box3D((t.gap + kind.length / 2, t.lateral, kind.height / 2), (kind.length, kind.width, kind.height),
                         t.speed, t.cls, min(max(t.score, 0.0), 1.0)))
    return tuple(out)


@dataclass
class PerceptionStack:
    """Fusion and tracking state of one episode."""

    fusion: FusionSpec = field(default_factory=FusionSpec)
    tracker_spec: TrackerSpec = field(default_factory=TrackerSpec)
    radar: RadarSpec = field(default_factory=RadarSpec)

    def __post_init__(self) -> None:
        self.tracker = Tracker(self.tracker_spec)
        self.last_measurements: Measurements | None = None
        self.last_tracks: list[TrackView] = []

    def reset(self) -> None:
        self.tracker.reset()
        self.last_measurements, self.last_tracks = None, []

    def update(self, frame: Frame, boxes: np.ndarray, classes: np.ndarray, scores: np.ndarray) -> tuple[Box3D, ...]:
        """One frame's 2D boxes -> the confirmed tracks as `Box3D`s (the controller's input)."""
        meas = measure(frame, boxes, classes, scores, self.radar, self.fusion)
        self.last_measurements = meas
        self.last_tracks = self.tracker.update(meas, frame.odometry)
        return track_boxes(self.last_tracks)

    def box_tracks(self, n_boxes: int) -> np.ndarray:
        """(n_boxes,) for each 2D box of the last update: the index in `last_tracks` (and so in the
        returned `Box3D`s) of the confirmed track its measurement updated or opened, -1 where the box
        reached no confirmed track (below threshold, dropped by fusion, or a tentative track)."""
        out = np.full(n_boxes, -1, dtype=np.int64)
        meas = self.last_measurements
        if meas is None or meas.box is None:
            return out
        position = {t.track_id: i for i, t in enumerate(self.last_tracks)}
        for b, tid in zip(meas.box, self.tracker.last_track_ids):
            out[int(b)] = position.get(int(tid), -1)
        return out


class TrackedPerception:
    """A loop `Perception` with state: `source` boxes through a `PerceptionStack`; `reset()` per episode."""

    def __init__(self, source: BoxSource, stack: PerceptionStack | None = None) -> None:
        self.source = source
        self.stack = stack or PerceptionStack()

    def reset(self) -> None:
        self.stack.reset()

    def __call__(self, frame: Frame) -> tuple[Box3D, ...]:
        return self.stack.update(frame, *self.source(frame))
