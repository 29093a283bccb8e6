"""One-step models of longitudinal motion, in z3 (for proofs) and in numpy (for replays).

Each maps (speed v, acceleration a, dt) to (next speed, distance travelled). A body moving forward
never reverses within a step: its next speed is clipped at 0. What differs is the distance:

- exact: constant acceleration; a body that stops inside the step stays stopped (s = v^2 / (2|a|)).
- semi-implicit: semi-implicit (symplectic) Euler, s = v' dt with v' the clipped next speed.
- euler: explicit Euler, s = v dt.

Bodies moving backwards (v < 0, oncoming traffic) integrate without the stop.

The z3 and numpy forms of a model are the same formula twice because a proof needs terms and a replay
needs arrays; tests/rulebook/test_check_models.py checks they agree on random states. The numpy
"exact" step is also the simulator's (safeperc/world/kinematics.py runs it), its one home.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import z3

MODELS = ("exact", "semi-implicit", "euler")


@dataclass(frozen=True)
class StepModel:
    name: str

    def z3_step(self, v, a, dt, fresh, side: list) -> tuple:
        v_free = v + a * dt
        stops = z3.And(v >= 0, v_free < 0)
        v_next = z3.If(stops, 0, v_free)
        if self.name == "exact":
            s_stop = fresh("stop")
            side.append(z3.Implies(stops, s_stop * (-2 * a) == v * v))
            s = z3.If(stops, s_stop, v * dt + a * dt * dt / 2)
        elif self.name == "semi-implicit":
            s = v_next * dt
        else:
            s = v * dt
        return v_next, s

    def np_step(self, v: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        v_free = v + a * dt
        stops = (v >= 0) & (v_free < 0)
        v_next = np.where(stops, 0.0, v_free)
        if self.name == "exact":
            with np.errstate(all="ignore"):
                s = np.where(stops, v * v / np.where(stops, -2 * a, 1.0), v * dt + a * dt * dt / 2)
        elif self.name == "semi-implicit":
            s = v_next * dt
        else:
            s = v * dt
        return v_next, s


def model(name: str) -> StepModel:
    if name not in MODELS:
        raise ValueError(f"unknown model `{name}`; one of {', '.join(MODELS)}")
    return StepModel(name)
