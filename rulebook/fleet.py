"""A synthetic fleet for tests and benchmarks: random traffic driven by a rule file's controller.

Data flow: `FleetConfig` (logs, steps, seed) -> `simulate` (all logs of a file in lockstep, the ego's
command from `Rulebook.control` at every state) -> world dicts of the rule file's schema ->
`rulebook.logs.table_from_world` -> DIR/fleet-NNNNN.parquet. No rendering, no physics engine, and
nothing from safeperc: the model below is the whole of it (docs/logs.md repeats it).

The random-traffic model (rules/paper.rb's world: ego v, a; objects d, v, a_brake, vehicle, in_path):
- ego: initial speed U(0.3, 1.0) * v_lim (v_lim from the rule file, default 15 m/s); at every state
  the controller's command a = CTRL(x_t) is recorded as `ego.a` (the (state, action) pair) and applied
  for dt (the file's `dt`, default 0.1 s): v' = max(0, v + a dt), travel = (v + v') / 2 * dt.
- slot 0, the lead: with probability 0.85 a vehicle in the ego's lane, gap U(8, 80) m, speed
  U(0, 1.2) * v_lim, a_brake,i U(a_brake, 2.5 a_brake) (>= the ego's, as the paper assumes). Its
  acceleration is a random braking profile: piecewise constant, switching with probability 0.03 per
  step between cruise (0), braking (-U(0.3, 1) a_brake,i) and speeding up (+U(0.2, 1.5) m/s^2);
  speed kept in [0, 1.3 v_lim]. A lead that falls 150 m behind or ahead is replaced by a new one.
- slots 1..M-1: other road users, each present (valid) with probability 0.6, persisting with
  probability 0.98 per step: vehicles in adjacent lanes (in_path false) at U(-20, 80) m moving at
  U(0.5, 1.2) v_lim, and pedestrians (vehicle false, speed 0, a_brake,i = a_brake) U(5, 60) m ahead
  that step into the lane (in_path true) with probability 0.2 when they appear.
Every draw comes from one numpy Generator seeded by (seed, file index): the same config writes the same
files, bit for bit, and a file does not depend on how many other files there are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rulebook.errors import RulebookError

EGO_FIELDS = {"v", "a"}
OBJECT_FIELDS = {"d", "v", "a_brake", "vehicle", "in_path"}


@dataclass(frozen=True)
class FleetConfig:
    """A synthetic fleet: `logs` realizations of `steps` states each, `objects` slots per state."""

    logs: int
    steps: int
    seed: int = 0
    objects: int = 8
    logs_per_file: int = 50  # logs in one Parquet file (a log is never split across files)
    rules: str = "rules/paper.rb"  # whose world schema is written and whose controller drives the ego
    controller: str | None = None


def _check(config: FleetConfig) -> None:
    for name in ("logs", "steps", "objects", "logs_per_file"):
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise RulebookError(f"fleet: --{name.replace('_', '-')} must be a positive integer, got {value!r}")


def simulate(book, n_logs: int, steps: int, m: int, rng: np.random.Generator, controller: str | None = None
             ) -> dict[str, np.ndarray]:
    """`n_logs` realizations in lockstep: a world dict with log-major rows (log 0's steps, then log 1's)."""
    program = book.program
    ego = {f.name for f in program.ego}
    obj = {f.name for f in program.objects}
    if ego != EGO_FIELDS or obj != OBJECT_FIELDS:
        raise RulebookError(f"fleet: the random-traffic model writes ego {{{', '.join(sorted(EGO_FIELDS))}}} and "
                            f"object {{{', '.join(sorted(OBJECT_FIELDS))}}} (rules/paper.rb's world); "
                            f"{program.source} declares ego {{{', '.join(sorted(ego))}}}, object "
                            f"{{{', '.join(sorted(obj))}}}")
    p = book.params
    dt, v_lim, a_brake = p.get("dt", 0.1), p.get("v_lim", 15.0), p.get("a_brake", 3.0)
    k = n_logs
    shape = (k, m)
    v = rng.uniform(0.3, 1.0, k) * v_lim
    d = np.zeros(shape)
    vo = np.zeros(shape)
    ab = np.full(shape, a_brake)
    vehicle = np.zeros(shape, bool)
    in_path = np.zeros(shape, bool)
    valid = np.zeros(shape, bool)
    lead_acc = np.zeros(k)

    def new_lead(idx: np.ndarray) -> None:
        n = len(idx)
        d[idx, 0] = rng.uniform(8, 80, n)
        vo[idx, 0] = rng.uniform(0, 1.2, n) * v_lim
        ab[idx, 0] = rng.uniform(1.0, 2.5, n) * a_brake
        vehicle[idx, 0] = True
        in_path[idx, 0] = True
        valid[idx, 0] = rng.random(n) < 0.85
        lead_acc[idx] = 0.0

    def new_others(mask: np.ndarray) -> None:
        n = int(mask.sum())
        is_ped = rng.random(n) < 0.3
        d[mask] = np.where(is_ped, rng.uniform(5, 60, n), rng.uniform(-20, 80, n))
        vo[mask] = np.where(is_ped, 0.0, rng.uniform(0.5, 1.2, n) * v_lim)
        ab[mask] = np.where(is_ped, a_brake, rng.uniform(1.0, 2.5, n) * a_brake)
        vehicle[mask] = ~is_ped
        in_path[mask] = is_ped & (rng.random(n) < 0.2)

    new_lead(np.arange(k))
    if m > 1:
        others = np.zeros(shape, bool)
        others[:, 1:] = True
        new_others(others)
        valid[:, 1:] = rng.random((k, m - 1)) < 0.6
    out = {name: np.empty((k, steps) + ((m,) if name.startswith("obj.") else ()), dtype=dtype)
           for name, dtype in (("ego.v", float), ("ego.a", float), ("obj.d", float), ("obj.v", float),
                               ("obj.a_brake", float), ("obj.vehicle", bool), ("obj.in_path", bool),
                               ("obj.valid", bool))}
    for step in range(steps):
        state = {"ego.v": v, "obj.d": d, "obj.v": vo, "obj.a_brake": ab, "obj.vehicle": vehicle,
                 "obj.in_path": in_path, "obj.valid": valid}
        a = book.control(state, controller)  # the rule file's controller decides the ego's command
        for name, value in (("ego.v", v), ("ego.a", a), ("obj.d", d), ("obj.v", vo), ("obj.a_brake", ab),
                            ("obj.vehicle", vehicle), ("obj.in_path", in_path), ("obj.valid", valid)):
            out[name][:, step] = value
        # ---- one step of dt: ego, then the lead's braking profile, then the others
        v_next = np.maximum(0.0, v + a * dt)
        travel = (v + v_next) / 2 * dt
        switch = rng.random(k) < 0.03
        mode = rng.integers(0, 3, k)
        lead_acc = np.where(switch, np.select([mode == 0, mode == 1], [0.0, -rng.uniform(0.3, 1.0, k) * ab[:, 0]],
                                              rng.uniform(0.2, 1.5, k)), lead_acc)
        vo_lead = np.clip(vo[:, 0] + lead_acc * dt, 0.0, 1.3 * v_lim)
        d[:, 0] += (vo[:, 0] + vo_lead) / 2 * dt - travel
        vo[:, 0] = vo_lead
        d[:, 1:] += vo[:, 1:] * dt - travel[:, None]
        v = v_next
        gone = (d[:, 0] < -150) | (d[:, 0] > 150)
        if gone.any():
            new_lead(np.flatnonzero(gone))
        if m > 1:
            keep = rng.random((k, m - 1)) < 0.98
            far = (d[:, 1:] < -30) | (d[:, 1:] > 120)
            reborn = np.zeros(shape, bool)
            reborn[:, 1:] = (~keep | far) & (rng.random((k, m - 1)) < 0.5)
            dropped = np.zeros(shape, bool)
            dropped[:, 1:] = ~keep | far
            valid[dropped] = False
            if reborn.any():
                new_others(reborn)
                valid[reborn] = rng.random(int(reborn.sum())) < 0.6
    return {name: value.reshape((k * steps,) + value.shape[2:]) for name, value in out.items()}


def write_fleet(config: FleetConfig, out_dir: str | Path) -> dict:
    """Write the fleet as Parquet log files under `out_dir`; returns {"files", "logs", "states"}."""
    from rulebook.api import load
    from rulebook.logs import table_from_world, write_table_atomic

    _check(config)
    book = load(config.rules)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dt = book.params.get("dt", 0.1)
    files = 0
    for f, first in enumerate(range(0, config.logs, config.logs_per_file)):
        n_logs = min(config.logs_per_file, config.logs - first)
        rng = np.random.default_rng([config.seed, f])
        world = simulate(book, n_logs, config.steps, config.objects, rng, config.controller)
        ids = np.repeat(np.array([f"s{config.seed}-{first + i:06d}" for i in range(n_logs)], dtype=object),
                        config.steps)
        t = np.tile(np.arange(config.steps) * dt, n_logs)
        write_table_atomic(table_from_world(book.program, world, ids, t), out / f"fleet-{f:05d}.parquet")
        files += 1
    return {"files": files, "logs": config.logs, "states": config.logs * config.steps, "out": str(out)}
