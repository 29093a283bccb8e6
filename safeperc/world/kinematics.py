"""Longitudinal motion: exact constant-acceleration steps and the IDM car-following law.

Data flow: loop.py moves the ego with `advance`; traffic.py moves vehicles with `advance` and picks
their accelerations with `idm_acceleration`. Pure numpy functions, vectorized over bodies.

The one-step model decides whether the paper's lemmas hold (shared/NOTES.md), so it has one home:
`rulebook check`'s model "exact" (rulebook/check/models.py, `StepModel.np_step`), which `advance` runs.
Over a step of length dt with constant commanded acceleration a, a body at speed v >= 0 moves
v·dt + a·dt²/2 and ends at v + a·dt — unless v + a·dt < 0, in which case it stops after v / (−a)
seconds, having moved v² / (2·(−a)), and stays stopped (it never reverses). So a lemma the checker
proves under `--model exact` speaks of the motion these episodes have.
"""

from __future__ import annotations

import numpy as np

from rulebook.check.models import StepModel, model

EXACT: StepModel = model("exact")  # the checker's exact constant-acceleration step


def advance(v: np.ndarray | float, a: np.ndarray | float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(distance travelled, new speed) after dt at constant acceleration a from speed v >= 0 (`EXACT`)."""
    v = np.asarray(v, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    if np.any(v < 0):
        raise ValueError("advance() takes speeds >= 0 (a body moving backwards is not modelled)")
    v_next, distance = EXACT.np_step(v, a, dt)
    return distance, v_next


def idm_acceleration(v: np.ndarray, v_desired: np.ndarray, gap: np.ndarray, v_leader: np.ndarray,
                     a_max: np.ndarray, b_comfort: np.ndarray, time_headway: float = 1.5,
                     min_gap: float = 2.0) -> np.ndarray:
    """Intelligent Driver Model acceleration (Treiber et al.); gap = +inf where there is no leader.

    The caller clips the result to the body's braking limit: IDM alone can ask for any deceleration.
    """
    v = np.asarray(v, dtype=np.float64)
    free = 1.0 - (v / np.maximum(v_desired, 0.1)) ** 4
    dv = v - v_leader
    s_star = min_gap + np.maximum(0.0, v * time_headway + v * dv / (2.0 * np.sqrt(a_max * b_comfort)))
    interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
    return a_max * (free - interaction)
