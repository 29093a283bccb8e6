"""What one driven episode amounts to: per-rule totals, collision, impact speed, distance travelled.

Data flow: a realization (the loop's ground-truth states x_t: ego.* (N,), obj.* (N, M)) and its
(N, K) per-state violations -> `episode_outcome` -> the numbers a cell of the evaluation records
(evaluate.py) and a training epoch logs (train.py). Rule totals come from rulebook's own
aggregation (`aggregate_realization`: sum, or max for `over max` rules), never re-implemented here.

Definitions (docs/results.md repeats them):
* collision: some state has an in-path object with obj.d < COLLISION_GAP (-1 cm; the centimetre
  ignores floating-point contact of an ego creeping up to a standing obstacle, docs/world.md);
* impact speed: the ego's speed minus the object's along-lane speed (>= 0) at the first colliding
  state, for the object that collides first; 0 without a collision;
* distance: the ego's travel over the episode, each state advanced by its command for dt exactly as
  the loop moves it (kinematics.advance); mean speed = distance / (N dt).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rulebook.api import aggregate_realization
from safeperc.world.kinematics import advance

COLLISION_GAP = -0.01  # m


def collision_mask(realization: dict[str, np.ndarray]) -> np.ndarray:
    """(N, M) bool: in-path objects more than 1 cm behind the ego's front."""
    return (realization["obj.d"] < COLLISION_GAP) & realization["obj.in_path"] & realization["obj.valid"]


def collided(realization: dict[str, np.ndarray]) -> bool:
    """Whether the ego's front passed an in-path object's rear by more than 1 cm in some state."""
    return bool(collision_mask(realization).any())


def impact_speed(realization: dict[str, np.ndarray]) -> float:
    """Closing speed (m/s, >= 0) at the first colliding state (module docstring); 0 without a collision."""
    hit = collision_mask(realization)
    states = np.flatnonzero(hit.any(axis=1))
    if len(states) == 0:
        return 0.0
    t = int(states[0])
    k = int(np.flatnonzero(hit[t])[0])
    return float(max(realization["ego.v"][t] - realization["obj.v"][t, k], 0.0))


def distance_travelled(realization: dict[str, np.ndarray], dt: float) -> float:
    """The ego's travel (m) over the realization's N states (module docstring)."""
    distance, _ = advance(np.asarray(realization["ego.v"], dtype=np.float64),
                          np.asarray(realization["ego.a"], dtype=np.float64), dt)
    return float(np.sum(distance))


def rule_totals(violations: np.ndarray, overs: Sequence[str]) -> tuple[float, ...]:
    """(N, K) per-state violations -> (K,) per-rule totals, aggregated as each rule says."""
    return tuple(float(x) for x in aggregate_realization(np.asarray(violations, dtype=np.float64), list(overs)))


def episode_outcome(realization: dict[str, np.ndarray], violations: np.ndarray, overs: Sequence[str],
                    dt: float) -> dict:
    """The per-episode numbers of a cell (module docstring): raw totals (no cap), collision, impact
    speed, distance and mean speed, the number of states."""
    n = int(len(realization["ego.v"]))
    distance = distance_travelled(realization, dt)
    return {"totals": list(rule_totals(violations, overs)), "collided": collided(realization),
            "impact_speed": impact_speed(realization), "distance": distance,
            "mean_speed": distance / (n * dt) if n else 0.0, "states": n}
