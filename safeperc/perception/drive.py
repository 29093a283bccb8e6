"""Whole episodes through the perception stack: `drive` (several episodes in lockstep).

Data flow: scenarios -> one world/loop.Episode and one `PerceptionStack` per scenario -> per step:
every live episode's frame -> 2D boxes (the frames' exact boxes, or one batched detector call for
all live episodes) -> each stack's fusion + tracker -> `loop.step_lockstep` (one controller call) ->
until `steps` or a collision -> `DrivenEpisode`s (realizations, violations, the collision, every
step's confirmed tracks). The evaluation (safeperc/rl/evaluate.py) and benchmarks/closed_loop_table.py
call `drive`; "ground-truth" perception renders nothing and uses every actor's true box.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeperc.perception.fusion import FusionSpec
from safeperc.perception.stack import PerceptionStack, perfect_boxes
from safeperc.perception.tracker import TrackerSpec, TrackView
from safeperc.world.camera import CameraSpec
from safeperc.world.loop import Collision, Episode, RuleBook, run_episode, step_lockstep
from safeperc.world.scenarios import Scenario
from safeperc.world.schema import stack_states

GROUND_TRUTH, PERFECT_BOXES = "ground-truth", "perfect-boxes"


@dataclass(frozen=True)
class DrivenEpisode:
    """One episode driven through a perception (N <= steps states; fewer after a collision)."""

    scenario: Scenario
    realization: dict[str, np.ndarray]  # ground truth x_t: ego.* (N,), obj.* (N, M)
    perceived_realization: dict[str, np.ndarray]  # the controller's view of each state
    violations: np.ndarray  # (N, K)
    collision: Collision | None
    tracks: tuple[tuple[TrackView, ...], ...]  # confirmed tracks per step (empty for ground truth)
    book: Any  # the rule book the episode ran (its own v_lim for highway scenarios)

    @property
    def collided(self) -> bool:
        return self.collision is not None


def drive(book: RuleBook, scenarios: Sequence[Scenario], perception: str | Any = PERFECT_BOXES,
          fog: float = 0.0, steps: int = 100, batch: int = 25, camera: CameraSpec | None = None,
          tracker: TrackerSpec | None = None, fusion: FusionSpec | None = None) -> list[DrivenEpisode]:
    """Drive every scenario with `perception`: "ground-truth", "perfect-boxes" or a DetectorPolicy
    (`tracker` / `fusion`: the stack's settings; default TrackerSpec(dt of the book), FusionSpec())."""
    if perception == GROUND_TRUTH:
        out = []
        for sc in scenarios:
            r = run_episode(book, sc, "ground_truth", steps=steps, render=False, camera=camera)
            out.append(DrivenEpisode(sc, r.realization, r.perceived_realization, r.violations, r.collision, (),
                                     book))
        return out
    spec = tracker or TrackerSpec(dt=float(book.params["dt"]))
    out = []
    for lo in range(0, len(scenarios), batch):
        group = list(scenarios[lo:lo + batch])
        episodes = [Episode(book, sc, camera, fog) for sc in group]
        stacks = [PerceptionStack(fusion=fusion or FusionSpec(), tracker_spec=spec) for _ in group]
        logs: list[list[tuple[TrackView, ...]]] = [[] for _ in group]
        try:
            for _ in range(steps):
                live = [i for i, ep in enumerate(episodes) if not ep.done]
                if not live:
                    break
                frames = {i: episodes[i].observe() for i in live}
                if perception == PERFECT_BOXES:
                    boxes = {i: perfect_boxes(frames[i]) for i in live}
                else:
                    detections = perception.detect(np.stack([frames[i].rgb for i in live]))
                    boxes = {i: (d.boxes, d.classes, d.scores) for i, d in zip(live, detections)}
                perceived: list[Any] = [()] * len(group)
                for i in live:
                    perceived[i] = stacks[i].update(frames[i], *boxes[i])
                    logs[i].append(tuple(stacks[i].last_tracks))
                step_lockstep(episodes, perceived)
            for ep, sc, log in zip(episodes, group, logs):
                out.append(DrivenEpisode(sc, ep.realization(), stack_states([r.perceived_state for r in ep.records]),
                                         ep.violations(), ep.collision, tuple(log), ep.book))
        finally:
            for ep in episodes:
                ep.close()
    return out
