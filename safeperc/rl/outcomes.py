"""What one driven episode amounts to: per-rule totals, collision, impact speed, distance travelled.

Data flow: a realization (the loop's ground-truth states x_t: ego.* (N,), obj.* (N, M)) and its
(N, K) per-state violations -> `episode_outcome` -> the numbers a cell of the evaluation records
(evaluate.py) and a training epoch logs (train.py). Rule totals come from rulebook's own
aggregation (`aggregate_realization`: sum, or max for `over max` rules), never re-implemented here.

Definitions (docs/results.md repeats them):
* collision: the realization has a contact state (`safeperc.world.loop.contact_states`, the one
  definition: an in-path object with obj.d < loop.COLLISION_GAP = 0); the loop ends the episode
  there, so the contact state is the realization's last and it is scored;
* impact speed: the closing speed at the contact state, max(0, ego speed - the contacted object's
  along-lane speed), from the loop's `Collision` record when the episode has one (else computed the
  same way by `loop.first_collision`); 0 without a collision;
* distance: the ego's travel over the episode, each state advanced by its command for dt exactly as
  the loop moves it (kinematics.advance); mean speed = distance / (N dt).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rulebook.api import aggregate_realization
from safeperc.world.kinematics import advance
from safeperc.world.loop import Collision, collided, first_collision


def impact_speed(realization: dict[str, np.ndarray], collision: Collision | None = None) -> float:
    """Closing speed (m/s, >= 0) at the contact state (module docstring); 0 without a collision."""
    hit = collision if collision is not None else first_collision(realization)
    return 0.0 if hit is None else float(max(hit.closing_speed, 0.0))


def distance_travelled(realization: dict[str, np.ndarray], dt: float) -> float:
    """The ego's travel (m) over the realization's N states (module docstring)."""
    distance, _ = advance(np.asarray(realization["ego.v"], dtype=np.float64),
                          np.asarray(realization["ego.a"], dtype=np.float64), dt)
    return float(np.sum(distance))


def rule_totals(violations: np.ndarray, overs: Sequence[str]) -> tuple[float, ...]:
    """(N, K) per-state violations -> (K,) per-rule totals, aggregated as each rule says."""
    return tuple(float(x) for x in aggregate_realization(np.asarray(violations, dtype=np.float64), list(overs)))


def episode_outcome(realization: dict[str, np.ndarray], violations: np.ndarray, overs: Sequence[str],
                    dt: float, collision: Collision | None = None) -> dict:
    """The per-episode numbers of a cell (module docstring): raw totals (no cap), collision, impact
    speed, distance and mean speed, the number of states. `collision`: the episode's `Collision`."""
    n = int(len(realization["ego.v"]))
    distance = distance_travelled(realization, dt)
    return {"totals": list(rule_totals(violations, overs)), "collided": collision is not None or collided(realization),
            "impact_speed": impact_speed(realization, collision), "distance": distance,
            "mean_speed": distance / (n * dt) if n else 0.0, "states": n}
