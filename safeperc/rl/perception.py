"""What the controller sees, for training and evaluation alike: 2D detections -> the world's perception.

Data flow: a batch of episodes' frames -> 2D `Detections` (the detector's greedy or sampled boxes,
or `perfect_detections`: the frame's exact boxes from the segmentation buffer, score 1) ->
`perceive` -> each live episode's `PerceptionStack` (perception/stack.py: fusion of camera and radar,
then the Kalman tracker; one stack per episode, reset with it by `new_stacks`) -> per episode the
confirmed tracks as 3D boxes that `loop.step_lockstep` hands to the controller, and for each 2D box
the track it fed (`Perceived.box_track`, for the attribution's counterfactuals and the evaluation's
precision).

This is the one place in safeperc/rl that calls the world's perception: the detector, the perfect
boxes and every RL arm go through it the same way (the "ground-truth" baseline alone skips it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safeperc.detector.policy import Detections
from safeperc.detector.tokenizer import TOKENS_PER_OBJECT
from safeperc.perception.fusion import FusionSpec
from safeperc.perception.stack import PerceptionStack
from safeperc.perception.tracker import TrackerSpec
from safeperc.world.camera import Frame
from safeperc.world.loop import Episode
from safeperc.world.schema import Box3D

SCORE_THRESHOLD: float = FusionSpec().score_threshold  # a box below it never reaches the controller


@dataclass(frozen=True)
class Perceived:
    """One episode's perception of one frame."""

    boxes: tuple[Box3D, ...]  # the confirmed tracks, what the controller reads
    box_track: np.ndarray  # (P,) per 2D detection: index into `boxes` of the track it fed, -1 for none


def perfect_detections(frame: Frame) -> Detections:
    """The frame's exact 2D boxes of its visible objects (nearest-first), every one with score 1."""
    n = len(frame.classes)
    return Detections(np.asarray(frame.boxes, dtype=np.float32).reshape(n, 4),
                      np.asarray(frame.classes, dtype=np.int64), np.ones(n, dtype=np.float32),
                      np.arange(n, dtype=np.int64) * TOKENS_PER_OBJECT)


def new_stacks(episodes: Sequence[Episode]) -> list[PerceptionStack]:
    """One fresh `PerceptionStack` per episode (tracker dt from the episode's rule book): call it
    whenever the episodes (re)start, so no track outlives its episode."""
    return [PerceptionStack(tracker_spec=TrackerSpec(dt=float(ep.dt))) for ep in episodes]


def perceive(stacks: Sequence[PerceptionStack], frames: Sequence[Frame],
             detections: Sequence[Detections]) -> list[Perceived]:
    """Each episode's perception from its frame's detections (module docstring); one stack update each."""
    if not len(stacks) == len(frames) == len(detections):
        raise ValueError(f"{len(stacks)} stacks, {len(frames)} frames, {len(detections)} detections")
    out = []
    for stack, frame, d in zip(stacks, frames, detections):
        boxes = stack.update(frame, np.asarray(d.boxes, np.float64), np.asarray(d.classes, np.int64),
                             np.asarray(d.scores, np.float64))
        out.append(Perceived(boxes, stack.box_tracks(len(d.classes))))
    return out
