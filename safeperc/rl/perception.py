"""What the controller sees, for training and evaluation alike: 2D detections -> the world's perception.

Data flow: a batch of episodes' frames -> 2D `Detections` (the detector's greedy or sampled boxes,
or `perfect_detections`: the frame's exact boxes from the segmentation buffer, score 1) ->
`perceive` -> per episode the 3D boxes that `loop.step_lockstep` hands to the controller.

This is the one place in safeperc/rl that calls the world's perception stack (today
`detector.fusion.fuse`: depth from the depth image, speed from the simulated radar): when the world
gains another stack (radar association, a tracker: issue 13), only `perceive` changes, and the
detector, the perfect boxes and every RL arm go through it the same way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from safeperc.detector.fusion import FusionConfig, fuse
from safeperc.detector.policy import Detections
from safeperc.detector.tokenizer import TOKENS_PER_OBJECT
from safeperc.world.camera import Frame
from safeperc.world.loop import Episode
from safeperc.world.schema import Box3D


def perfect_detections(frame: Frame) -> Detections:
    """The frame's exact 2D boxes of its visible objects (nearest-first), every one with score 1."""
    n = len(frame.classes)
    return Detections(np.asarray(frame.boxes, dtype=np.float32).reshape(n, 4),
                      np.asarray(frame.classes, dtype=np.int64), np.ones(n, dtype=np.float32),
                      np.arange(n, dtype=np.int64) * TOKENS_PER_OBJECT)


def perceive(episodes: Sequence[Episode], frames: Sequence[Frame], detections: Sequence[Detections],
             fusion: FusionConfig) -> list[tuple[Box3D, ...]]:
    """Each episode's perceived 3D objects from its frame's detections (module docstring)."""
    if not len(episodes) == len(frames) == len(detections):
        raise ValueError(f"{len(episodes)} episodes, {len(frames)} frames, {len(detections)} detections")
    return [fuse(d, f, fusion) for d, f in zip(detections, frames)]
