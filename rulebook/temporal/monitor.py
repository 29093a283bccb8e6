"""Online monitoring: feed one state per step (for R parallel runs at once), get each formula's
value at sample i as soon as it is decided, i.e. once sample i + future_horizon(phi) has arrived.

Data flow: simulator / env step -> `Monitor.step(state)` -> {formula name: Decided(sample, values)}
-> ... -> `Monitor.finish()` -> the last horizon's worth of samples, decided with the trace-end
semantics of stl.py (windows clipped to the samples that exist).

How: a ring buffer holds the last K = max over formulas of (past_depth + future_horizon + 1) states
of every signal the formulas read, (K, R, ...) arrays: memory is bounded by the longest window, not
by the run. At each step the vectorized evaluator of stl.py runs on the buffer's last
P + H + 1 rows per formula, all R runs as one ragged batch, and the value of the row that is H behind
the newest is returned. That value equals the offline one, bit for bit, because the value at i reads
only rows i-P .. i+H (stl.past_depth / future_horizon; tested), the buffer starts at i-P or at the
run's first state, and window sums are blocked at the same run positions as offline
(Timeline.first_position). Cost per step: O((P + H) R), vectorized; no state is kept beyond the buffer.

`present` (R, M) masks the formulas that read a per-object (2-D) signal; an ego-only formula ignores
it (as objects.evaluate_on_world does offline) and returns (R,) values.

Limits: runs step in lockstep (same number of states; start a new Monitor per batch of episodes); a
past window unbounded to the left (`once[a s, inf]`) has no bounded memory here and is refused by
name. Objects: either stable slots, or `ids` per step with `max_objects` (objects.OnlineIdTracker
maps ids onto K stable columns; values come back per slot of the decided sample).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rulebook.errors import BackendError, WorldError
from rulebook.temporal import stl
from rulebook.temporal.objects import OnlineIdTracker
from rulebook.temporal.timeline import Timeline


@dataclass(frozen=True)
class Decided:
    """Values of one formula decided at this step: `samples` are run-local sample indices (one per
    row of `values`); values has shape (len(samples), R) or (len(samples), R, M)."""

    samples: np.ndarray
    values: np.ndarray


class Monitor:
    """Online evaluation of named formulas over R parallel runs (see the module docstring)."""

    def __init__(self, formulas: Mapping[str, stl.Formula], dt: float, n_runs: int = 1,
                 semantics: str = "robustness", max_objects: int | None = None):
        if semantics not in ("robustness", "satisfied"):
            raise BackendError(f"monitor semantics `{semantics}` is not supported (robustness, satisfied)")
        self.formulas = dict(formulas)
        self.dt = float(dt)
        self.n_runs = int(n_runs)
        self.semantics = semantics
        probe = Timeline(np.array([0, 2], dtype=np.int64), self.dt)  # converts seconds to samples
        self.horizon: dict[str, int] = {}
        self.depth: dict[str, int] = {}
        for name, phi in self.formulas.items():
            self.horizon[name] = stl.future_horizon(phi, probe)
            depth = stl.past_depth(phi, probe)
            if depth is None:
                raise BackendError(f"monitor: formula `{name}` has a past window unbounded to the left "
                                   f"(a bound [a s, b s] keeps the monitor's memory finite)")
            self.depth[name] = depth
        self.capacity = max([self.depth[k] + self.horizon[k] + 1 for k in self.formulas], default=1)
        self.signals = sorted(set().union(*[stl.signal_names(p) for p in self.formulas.values()]))
        self._buffers: dict[str, np.ndarray] = {}
        self.max_objects = max_objects
        self._tracker = None if max_objects is None else OnlineIdTracker(self.n_runs, max_objects, self.capacity)
        self.n_seen = 0  # states consumed per run
        self.finished = False

    # ring buffer -------------------------------------------------------------------------------
    def _store(self, key: str, value: np.ndarray) -> None:
        buf = self._buffers.get(key)
        if buf is None:
            buf = np.zeros((self.capacity, *value.shape), dtype=value.dtype)
            self._buffers[key] = buf
        elif buf.shape[1:] != value.shape:
            raise WorldError(f"`{key}` changed shape from {buf.shape[1:]} to {value.shape} between steps")
        buf[self.n_seen % self.capacity] = value

    def _last(self, key: str, rows: int) -> np.ndarray:
        """The newest `rows` states of a buffer in time order: (rows, R, ...)."""
        index = (self.n_seen - rows + np.arange(rows)) % self.capacity
        return self._buffers[key][index]

    def buffered_states(self) -> int:
        """How many states per run the monitor holds now (never more than `capacity`)."""
        return min(self.n_seen, self.capacity)

    def step(self, state: Mapping[str, Any], present: Any = None, ids: Any = None) -> dict[str, Decided]:
        """Consume one state of every run: state[name] is (R,) or (R, M); present (R, M) or None.

        `ids` (R, M): the objects' `obj.id` (needs `max_objects` and `present`); the monitor then
        follows each object by id (OnlineIdTracker) and the slots may change between steps; values
        are returned per slot of the decided sample. Without ids, slots must be stable.
        Returns, for every formula decided at this step, its values at sample n - horizon.
        """
        if self.finished:
            raise BackendError("monitor: step after finish (start a new Monitor for new runs)")
        values = {}
        for name in self.signals:
            if name not in state:
                raise WorldError(f"monitor: the state has no signal `{name}`")
            value = np.asarray(state[name], dtype=np.float64)
            if value.ndim not in (1, 2) or value.shape[0] != self.n_runs:
                raise WorldError(f"`{name}` must have shape ({self.n_runs},) or ({self.n_runs}, M) per step, "
                                 f"got {value.shape}")
            values[name] = value
        if present is not None:
            present = np.asarray(present, dtype=bool)
        if ids is not None:
            if self._tracker is None or present is None:
                raise WorldError("monitor: following objects by `obj.id` needs Monitor(..., max_objects=K) and "
                                 "`present` (obj.valid) at every step")
            column = self._tracker.assign(ids, present, self.n_seen)
            self._store("__column__", column)
            values = {k: (self._to_columns(v, column) if v.ndim == 2 else v) for k, v in values.items()}
            present = self._to_columns(present, column)
        elif "__column__" in self._buffers:
            raise WorldError("monitor: `ids` were given before and are missing at this step")
        for name, value in values.items():
            bad = ~np.isfinite(value)
            if present is not None and value.ndim == 2:
                bad &= present
            if bad.any():
                raise WorldError(f"`{name}` holds NaN or inf at step {self.n_seen}")
            self._store(name, np.where(bad, 0.0, value) if value.ndim == 2 else value)
        if present is not None:
            self._store("__present__", present)
        elif "__present__" in self._buffers:
            raise WorldError("monitor: `present` was given before and is missing at this step")
        self.n_seen += 1
        out = {}
        for name in self.formulas:
            i = self.n_seen - 1 - self.horizon[name]
            if i >= 0:
                out[name] = Decided(np.array([i]), self._to_slots(self._evaluate(name, i, i + 1), i))
        return out

    def _to_columns(self, value: np.ndarray, column: np.ndarray) -> np.ndarray:
        """(R, M) per slot -> (R, K) per tracked column (absent columns: 0 / False)."""
        assert self.max_objects is not None  # columns exist only when objects are followed by id
        out = np.zeros((self.n_runs, self.max_objects), dtype=value.dtype)
        runs, slots = np.nonzero(column >= 0)
        out[runs, column[runs, slots]] = value[runs, slots]
        return out

    def _to_slots(self, values: np.ndarray, first: int) -> np.ndarray:
        """(len, R, K) per column at samples first.. -> (len, R, M) per slot of each sample (with ids)."""
        if "__column__" not in self._buffers or values.ndim < 3:
            return values
        assert self.max_objects is not None  # a "__column__" buffer exists only when objects are followed by id
        samples = first + np.arange(values.shape[0])
        column = self._buffers["__column__"][samples % self.capacity]  # (len, R, M)
        values = np.broadcast_to(values, (*values.shape[:2], self.max_objects))
        picked = np.take_along_axis(values, np.clip(column, 0, None), axis=2)
        return np.where(column >= 0, picked, np.zeros((), dtype=picked.dtype))

    def finish(self) -> dict[str, Decided]:
        """The runs have ended: decide the samples still waiting for their future (trace-end semantics)."""
        self.finished = True
        out = {}
        for name in self.formulas:
            first = max(self.n_seen - self.horizon[name], 0)
            if first < self.n_seen:
                values = self._evaluate(name, first, self.n_seen)
                out[name] = Decided(np.arange(first, self.n_seen), self._to_slots(values, first))
        return out

    def _evaluate(self, name: str, first: int, stop: int) -> np.ndarray:
        """Values of formula `name` at run samples first..stop-1 from the buffer: (stop-first, R, ...)."""
        phi = self.formulas[name]
        # the rows i-P .. newest (at least the window widths, so that no kernel clips a window and
        # every block sits where it sits offline); at finish, all that is held
        begin = max(self.n_seen - self.capacity, 0)
        if not self.finished:
            begin = max(first - self.depth[name], begin)
        rows = self.n_seen - begin
        r = self.n_runs
        signals = {}
        for key in stl.signal_names(phi):
            window = self._last(key, rows)  # (rows, R, ...)
            signals[key] = np.moveaxis(window, 1, 0).reshape(r * rows, *window.shape[2:])
        present = None
        per_object = any(self._buffers[key].ndim == 3 for key in stl.signal_names(phi))
        if "__present__" in self._buffers and per_object:  # an ego-only formula ignores object presence
            window = self._last("__present__", rows)
            present = np.moveaxis(window, 1, 0).reshape(r * rows, *window.shape[2:])
        timeline = Timeline(np.arange(r + 1, dtype=np.int64) * rows, self.dt,
                            first_position=np.full(r, begin, dtype=np.int64))
        evaluate = stl.robustness if self.semantics == "robustness" else stl.satisfied
        values = np.asarray(evaluate(phi, signals, timeline, present))
        values = values.reshape(r, rows, *values.shape[1:])
        return np.moveaxis(values[:, first - begin:stop - begin], 1, 0)
