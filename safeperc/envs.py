"""Gymnasium view of the closed loop: `PerceptionEnv` (observation = camera image, action = perceived
environment), the paper's MDP of section III-B with the rulebook as the reward.

Data flow: reset(seed) -> scenarios.make_scenario -> world.loop.Episode; step(action) ->
`decode_action` (a fixed-size array of 3D boxes) -> Episode.step (the rule file's controller on those
boxes, the ground truth scored online by the rule file's monitor, `rulebook.monitor`) -> (next image,
reward = −(sum of the violations decided at this step), terminated = a collision
(world.loop.contact_states: the contact state is scored, then the episode ends; info["collision"] holds
its impact speed), truncated = the step budget, info).

Which step's reward carries a violation: a rule without future operators is decided at its own state,
so step t's reward is x_t's violation (as before the monitor). A rule that looks H steps ahead
(`eventually[0, 1 s]`, `next`, `max(x over next ...)`: the monitor's `horizon`, delay H·dt) is decided H
steps later: step t's reward carries x_{t-H}'s violation (nothing while t < H), and the episode's last
step (terminated or truncated) also carries the last H states' violations, judged with the trace-end
semantics (`Episode.flush`). Over an episode the rewards add up to −(the offline per-state scores'
sum) of the realization with its time axis (tested). info["violations"] is the (K,) per-rule violation
the step's reward holds, info["decided"] maps each rule to the steps it holds. After a flush (a rule
looking ahead) the env refuses another step: reset().

The rule file defaults to rules/repaired.rb (world/rules.py); `rules="paper"` selects the paper's.

Action layout: float64 array (max_objects, 9) (float64 so that ground truth round-trips exactly), one
row per perceived object, columns ACTION_COLUMNS: present (> 0.5 means the row is an object); x, y, z
of the box centre and its length, width, height in the ego frame (safeperc/world/schema.py); signed
speed along the lane; class index (rounded).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from safeperc.world.actors import CLASSES
from safeperc.world.camera import CameraSpec, Frame
from safeperc.world.loop import DEFAULT_MAX_OBJECTS, Episode, RuleBook
from safeperc.world.rules import DEFAULT_RULES, rule_file
from safeperc.world.scenarios import FAMILIES, make_scenario
from safeperc.world.schema import Box3D, LaneFrame, slot_order

ACTION_COLUMNS: tuple[str, ...] = ("present", "x", "y", "z", "length", "width", "height", "speed", "class")
_LOW = np.array([0.0, -20.0, -40.0, -5.0, 0.1, 0.1, 0.1, -40.0, 0.0], dtype=np.float64)
_HIGH = np.array([1.0, 200.0, 40.0, 10.0, 20.0, 5.0, 6.0, 40.0, len(CLASSES) - 1], dtype=np.float64)


def encode_boxes(boxes: Sequence[Box3D], max_objects: int, lane: LaneFrame | None = None) -> np.ndarray:
    """3D boxes -> an action array; beyond max_objects keeps in-path boxes first, then nearest."""
    if lane is not None:
        boxes = [boxes[i] for i in slot_order(boxes, lane, max_objects)]
    action = np.zeros((max_objects, len(ACTION_COLUMNS)), dtype=np.float64)
    action[:, 1:] = _LOW[1:]
    for row, box in enumerate(list(boxes)[:max_objects]):
        values = [1.0, *box.center, *box.size, box.speed, float(box.cls)]
        action[row] = np.clip(np.asarray(values, dtype=np.float64), _LOW, _HIGH)
    return action


def decode_action(action: np.ndarray) -> list[Box3D]:
    """An action array -> the perceived 3D boxes (rows with present > 0.5)."""
    action = np.asarray(action, dtype=np.float64)
    if action.ndim != 2 or action.shape[1] != len(ACTION_COLUMNS):
        raise ValueError(f"an action has shape (max_objects, {len(ACTION_COLUMNS)}), got {action.shape}")
    boxes = []
    for row in action[action[:, 0] > 0.5]:
        size = tuple(float(s) for s in np.maximum(row[4:7], _LOW[4:7]))
        cls = int(np.clip(np.rint(row[8]), 0, len(CLASSES) - 1))
        boxes.append(Box3D((float(row[1]), float(row[2]), float(row[3])), size, float(row[7]), cls))
    return boxes


class PerceptionEnv(gymnasium.Env):
    """One scenario per episode; the agent is the perception, the controller and rules are the file's."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, rules: str | Path | RuleBook = DEFAULT_RULES, map_name: str = "train",
                 scenario: str | None = None, fog: float = 0.0, steps: int = 100, resolution: int = 96,
                 max_objects: int = DEFAULT_MAX_OBJECTS, params: dict[str, float] | None = None,
                 render_mode: str | None = None) -> None:
        if scenario is not None and scenario not in FAMILIES:
            raise ValueError(f"unknown scenario {scenario!r}; scenarios are: {', '.join(FAMILIES)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if isinstance(rules, str | Path):
            import rulebook

            self.book: RuleBook = rulebook.load(rule_file(rules), params=params)
        else:
            self.book = rules
        self.map_name = map_name
        self.scenario = scenario
        self.fog = float(fog)
        self.steps = steps
        self.camera = CameraSpec(resolution=resolution)
        self.max_objects = max_objects
        self.render_mode = render_mode
        self.observation_space = gymnasium.spaces.Box(0, 255, (resolution, resolution, 3), np.uint8)
        self.action_space = gymnasium.spaces.Box(np.tile(_LOW, (max_objects, 1)), np.tile(_HIGH, (max_objects, 1)),
                                                 dtype=np.float64)
        self.episode: Episode | None = None
        self.frame: Frame | None = None  # the latest full sensor record (ground truth included)

    def _info(self, violations: np.ndarray, command: float) -> dict[str, Any]:
        assert self.episode is not None
        return {
            "violations": violations,
            "rule_names": tuple(self.book.rule_names),
            "command": command,
            "scenario": self.episode.scenario.family,
            "scenario_seed": self.episode.scenario.seed,
            "step": self.episode.t,
            "collision": self.episode.collision,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        family = options.get("scenario", self.scenario)
        if family is None:
            family = FAMILIES[int(self.np_random.integers(len(FAMILIES)))]
        scenario_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        scenario = make_scenario(family, self.map_name, scenario_seed, self.book.params)
        if self.episode is None:
            self.episode = Episode(self.book, scenario, self.camera, self.fog, self.max_objects)
            self.frame = self.episode.observe()
        else:
            self.frame = self.episode.reset(scenario)
        return self.frame.rgb, self._info(np.zeros(len(self.book.rule_names)), 0.0)

    def step(self, action: np.ndarray):
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        if self.episode.done:
            raise RuntimeError("the episode ended with a collision (terminated=True); call reset()")
        if self.episode.flushed:
            raise RuntimeError("the episode ended at its step budget (truncated=True) and its scores were "
                               "flushed; call reset()")
        record = self.episode.step(decode_action(action))
        assert record.violations is not None and record.decided is not None  # stepped with score=True
        self.frame = self.episode.observe()
        truncated = self.episode.t >= self.steps and not self.episode.done
        violations = record.violations.copy()
        decided = {name: tuple(steps.tolist()) for name, steps in record.decided.items()}
        if self.episode.done or truncated:  # the last step: it also carries what the monitor had left open
            flushed = self.episode.flush()
            if any(len(steps) for steps in flushed.values()):
                scores = self.episode.violations()
                for k, name in enumerate(self.book.rule_names):
                    violations[k] += float(scores[flushed[name], k].sum())
                    decided[name] += tuple(flushed[name].tolist())
        reward = -float(violations.sum())
        info = self._info(violations, record.command)
        info["decided"] = decided
        return self.frame.rgb, reward, self.episode.done, bool(truncated), info

    def ground_truth_action(self) -> np.ndarray:
        """The action a perfect perception would take now."""
        if self.episode is None:
            raise RuntimeError("call reset() first")
        return encode_boxes(self.episode.true_boxes(), self.max_objects, self.episode.lane)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array" and self.frame is not None:
            return self.frame.rgb
        return None

    def close(self) -> None:
        if self.episode is not None:
            self.episode.close()
            self.episode = None
