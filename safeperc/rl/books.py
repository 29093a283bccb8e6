"""The rule book of the closed loop: any rule file's rules as the reward, a controller to drive the car.

Data flow: `--rules FILE` -> `closed_loop_book` -> a `ClosedLoopBook` that world/loop.py steps with
(`control`, `params`: the controller's) and that attribution and evaluation score with (`score`,
`rule_names`, `overs`: the reward file's). A rule file that declares a controller and the
parameters the simulator needs (dt, a_brake, a_max, v_lim) drives itself, as rules/paper.rb does;
any other file (rules/examples/headway.rb, say) is scored on the same worlds while the controller of
`controller_rules` drives. Worlds are cut down to the fields the reward file declares, so a file
that reads fewer fields works unchanged; one that needs a field the simulator does not provide is
refused by name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

import rulebook
from rulebook.world import required_fields
from safeperc.world.schema import EGO_KEYS, OBJECT_KEYS

SIMULATOR_PARAMS = ("dt", "a_brake", "a_max", "v_lim")
PROVIDED_FIELDS = frozenset((*EGO_KEYS, *OBJECT_KEYS))


def schema_fields(book: rulebook.Rulebook) -> tuple[str, ...]:
    """The world fields a rule file declares (obj.valid included): rulebook's `required_fields`."""
    return tuple(required_fields(book.program))


@dataclass(frozen=True)
class ClosedLoopBook:
    """The `loop.RuleBook` protocol with rules from one file and the controller from another (or the same)."""

    reward: rulebook.Rulebook
    controller: rulebook.Rulebook

    @property
    def rule_names(self) -> tuple[str, ...]:
        return self.reward.rule_names

    @property
    def params(self) -> dict[str, float]:
        return self.controller.params

    @property
    def rules(self) -> tuple[Any, ...]:
        """The reward file's rules (IR), in rule_names' order."""
        return self.reward.rules

    @property
    def scoring_book(self) -> rulebook.Rulebook:
        """The book whose rules score the loop (the closed loop monitors it online: world/loop.py)."""
        return self.reward

    @property
    def overs(self) -> tuple[str, ...]:
        """Each rule's aggregation over a realization ("sum" | "max")."""
        return tuple(r.over for r in self.rules)

    def _cut(self, world: Mapping[str, Any], book: rulebook.Rulebook) -> dict[str, Any]:
        keep = set(schema_fields(book))
        return {k: v for k, v in world.items() if k in keep}

    def score(self, world: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(self.reward.score(self._cut(world, self.reward)), dtype=np.float64)

    def control(self, world: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(self.controller.control(self._cut(world, self.controller)), dtype=np.float64)

    def compare(self, x1: Any, x2: Any) -> rulebook.Comparison:
        return self.reward.compare(x1, x2)


def _drives(book: rulebook.Rulebook) -> bool:
    return bool(book.controller_names) and all(p in book.params for p in SIMULATOR_PARAMS)


def closed_loop_book(rules: str, controller_rules: str) -> ClosedLoopBook:
    """Load `rules` (the reward) and, unless it can drive itself, `controller_rules` (module docstring).

    Raises rulebook.RulebookError / ValueError with one-line messages.
    """
    reward = rulebook.load(rules)
    missing = sorted(set(schema_fields(reward)) - PROVIDED_FIELDS)
    if missing:
        raise ValueError(f"{rules} needs world fields the simulator does not provide: {', '.join(missing)} "
                         f"(it provides {', '.join(sorted(PROVIDED_FIELDS))})")
    controller = reward if _drives(reward) else rulebook.load(controller_rules)
    if not _drives(controller):
        raise ValueError(f"{controller_rules} declares no controller or lacks parameters "
                         f"{', '.join(SIMULATOR_PARAMS)}")
    return ClosedLoopBook(reward, controller)
