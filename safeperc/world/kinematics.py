"""Longitudinal motion: exact constant-acceleration steps and the IDM car-following law.

Data flow: loop.py moves the ego with `advance`; traffic.py moves vehicles with `advance` and picks
their accelerations with `idm_acceleration`. Pure numpy functions, vectorized over bodies.

The one-step model decides whether the paper's lemmas hold (shared/NOTES.md), so it is stated here
once: over a step of length dt with constant commanded acceleration a, a body at speed v >= 0 moves
v·dt + a·dt²/2 and ends at v + a·dt — unless v + a·dt < 0, in which case it stops after v / (−a)
seconds, having moved v² / (2·(−a)), and stays stopped (it never reverses).
"""

from __future__ import annotations

import numpy as np


def advance(v: np.ndarray | float, a: np.ndarray | float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(distance travelled, new speed) after dt at constant acceleration a from speed v >= 0."""
    v = np.asarray(v, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    if np.any(v < 0):
        raise ValueError("advance() takes speeds >= 0 (a body moving backwards is not modelled)")
    v_end = v + a * dt
    stops = v_end < 0
    # where the body stops inside the step, a < 0 strictly; guard the division elsewhere
    safe_a = np.where(stops, a, -1.0)
    distance = np.where(stops, v * v / (2.0 * -safe_a), v * dt + 0.5 * a * dt * dt)
    return distance, np.where(stops, 0.0, v_end)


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
