"""Online monitoring of a rule book: `rulebook.monitor(book, dt)` (api.py) returns a `RuleMonitor`.

Data flow: the simulator loop (or a Gymnasium env) calls `step(state)` once per time step with the
state of R parallel runs (`ego.<f>` (R,), `obj.<f>` (R, M), `obj.valid` (R, M), `obj.id` (R, M) where a
temporal operator follows objects) -> the monitor keeps the last K states in a ring buffer -> each
rule's score at sample i is decided once sample i + H(rule) has arrived and comes back as
`Decided(samples, values)` (values (len(samples), R)); `finish()` decides the last H samples of every
run with the trace-end semantics (windows clipped to the samples that exist), as offline, and ends the
run (a later `step` is an error); `pending()` gives the same values without ending it.

Exactness: the value at sample i reads only samples i - P .. i + H (P: past depth, H: future horizon,
in samples, computed from the rule's IR: `horizons`). The buffer holds K = max(P + H + 1) states, so
the monitor evaluates each rule on the buffer with the same numpy evaluator as offline scoring, the
buffer's rows being the tail of each run (Timeline.first_position keeps the window sums' blocks, hence
their rounding, where offline puts them): online == offline bit for bit (tests/rulebook/test_temporal_
rule_monitor.py). Memory: K states, whatever the run's length. A rule whose past is unbounded
(`once(phi)`, `[a, inf]`) has no bounded memory and is refused by name.

Cost per step: one evaluation of the rules on K x R states (vectorized; not O(1) amortized).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.errors import EvaluationError, RulebookError, WorldError
from rulebook.temporal import language, stl
from rulebook.temporal.monitor import Decided
from rulebook.temporal.timeline import Timeline


def horizons(node: ir.Node, defs: Mapping[str, ir.Node], params: Mapping[str, float], timeline: Timeline,
             memo: dict[int, tuple[ir.Node, int, int | None]] | None = None) -> tuple[int, int | None]:
    """(H, P) of an IR expression, in samples of `timeline`'s step: how far ahead and back its value at
    sample i reads (P None: unbounded). A temporal node adds its own reach (stl.py's future_horizon /
    past_depth of its lowered formula) to the largest of its atoms'; other nodes take their children's
    largest. An upper bound, exact for the operators of one level (docs/temporal.md)."""
    memo = {} if memo is None else memo
    hit = memo.get(id(node))
    if hit is not None:
        return hit[1], hit[2]
    if isinstance(node, ir.DefRef):
        h, p = horizons(defs[node.name], defs, params, timeline, memo)
    elif isinstance(node, ir.TEMPORAL_KINDS):
        lowered = language.lower(node, params)
        reach = [horizons(a, defs, params, timeline, memo) for _, a, _ in lowered.atoms]
        own_p = stl.past_depth(lowered.formula, timeline)
        h = stl.future_horizon(lowered.formula, timeline) + max((r[0] for r in reach), default=0)
        inner = [r[1] for r in reach]
        p = None if own_p is None or None in inner else own_p + max((x for x in inner if x is not None),
                                                                    default=0)
    else:
        reach = [horizons(c, defs, params, timeline, memo) for c in node.children()]
        h = max((r[0] for r in reach), default=0)
        inner = [r[1] for r in reach]
        p = None if None in inner else max((x for x in inner if x is not None), default=0)
    memo[id(node)] = (node, h, p)
    return h, p


class RuleMonitor:
    """Each rule of a book, online over `n_runs` runs stepped in lockstep (see the module docstring)."""

    def __init__(self, book: Any, dt: float, n_runs: int = 1):
        if not (float(dt) > 0):
            raise WorldError(f"the monitor's step dt must be a positive number of seconds, got {dt!r}")
        if int(n_runs) < 1:
            raise RulebookError(f"n_runs must be >= 1, got {n_runs!r}")
        self.book, self.dt, self.n_runs = book, float(dt), int(n_runs)
        program = book.program
        self.ev = book.compiled("numpy")  # the offline evaluator, compiled once
        probe = Timeline(np.array([0, 2], dtype=np.int64), self.dt)  # converts seconds to samples
        defs = dict(program.defs)
        memo: dict[int, tuple[ir.Node, int, int | None]] = {}
        self.horizon: dict[str, int] = {}
        self.depth: dict[str, int] = {}
        for rule, root in zip(program.rules, self.ev.rules):
            h, p = horizons(root, defs, book.params, probe, memo)
            if p is None:
                raise RulebookError(f"rule `{rule.name}` reads the whole past (an interval [a, inf], or "
                                    "`once(...)` / `historically(...)` / `since` without one): an online "
                                    "monitor needs a bounded window", rule.span)
            self.horizon[rule.name], self.depth[rule.name] = h, p
        self.memory = max((self.horizon[r] + self.depth[r] + 1 for r in self.horizon), default=1)
        self._buffer: deque[dict[str, np.ndarray]] = deque(maxlen=self.memory)
        self.n_steps = 0  # states received per run
        self._decided = {r: 0 for r in self.horizon}  # samples decided so far, per rule
        self.finished = False

    @property
    def rule_names(self) -> tuple[str, ...]:
        return tuple(self.horizon)

    @property
    def buffered_states(self) -> int:
        return len(self._buffer)

    def delay_s(self, rule: str) -> float:
        """How long after sample i the rule's value at i is decided: H * dt."""
        return self.horizon[rule] * self.dt

    def step(self, state: Mapping[str, Any]) -> dict[str, Decided]:
        """Consume one state of every run; return the rules decided at this step (sample n - H)."""
        return self.extend([state])

    def extend(self, states: Sequence[Mapping[str, Any]]) -> dict[str, Decided]:
        """Consume several consecutive states of every run in one evaluation; return every sample decided
        by them (each rule's samples up to n - H), the values `step` would give one state at a time. A
        caller that needs no value until later (the closed loop stepped with score=False) saves the
        per-call cost this way."""
        if self.finished:
            raise RulebookError("monitor step after finish(): the runs have ended (start a new monitor)")
        checked = [self._checked(s) for s in states]
        if not checked:
            return {}
        rows = [*self._buffer, *checked]  # what the last states' samples read: the buffer and the new states
        self._buffer.extend(checked)
        self.n_steps += len(checked)
        return self._decide(final=False, window=rows)

    def finish(self) -> dict[str, Decided]:
        """Decide the samples the runs' end leaves open (trace-end semantics, as offline); ends the runs."""
        self.finished = True
        return self._decide(final=True) if self.n_steps else {}

    def pending(self) -> dict[str, Decided]:
        """The values `finish()` would give now (the samples not decided yet, judged as if the runs ended
        here), without ending the runs: a later `step` decides those samples afresh."""
        return self._decide(final=True, commit=False) if self.n_steps else {}

    # ------------------------------------------------------------------------------------- internals
    def _checked(self, state: Mapping[str, Any]) -> dict[str, np.ndarray]:
        r = self.n_runs
        out = {}
        for key, value in state.items():
            arr = np.asarray(value)
            if arr.ndim == 0 or arr.shape[0] != r:
                raise WorldError(f"monitor step: `{key}` must have {r} row(s), one per run, got shape "
                                 f"{tuple(arr.shape)}")
            out[key] = arr.copy()
        if self._buffer and set(out) != set(self._buffer[-1]):
            raise WorldError(f"monitor step: the state's fields changed: {sorted(set(out) ^ set(self._buffer[-1]))}")
        return out

    def _buffer_world(self, states: Sequence[dict[str, np.ndarray]]) -> tuple[dict[str, np.ndarray], Timeline]:
        """The last states as a ragged batch: run r's states are episode r (rows r*L .. r*L + L-1)."""
        rows = len(states)
        world = {}
        for key in states[0]:
            stacked = np.stack([s[key] for s in states])  # (L, R, ...)
            world[key] = np.swapaxes(stacked, 0, 1).reshape(self.n_runs * rows, *stacked.shape[2:])
        first = self.n_steps - rows  # the run position of the buffer's first state
        positions = np.tile(np.arange(first, self.n_steps), self.n_runs)
        timeline = Timeline(np.arange(self.n_runs + 1, dtype=np.int64) * rows, self.dt, positions * self.dt,
                            np.full(self.n_runs, first, dtype=np.int64))
        return world, timeline

    def _decide(self, final: bool, commit: bool = True, window: Sequence[dict[str, np.ndarray]] | None = None
                ) -> dict[str, Decided]:
        from rulebook.world import validate_world

        states = list(self._buffer) if window is None else window
        world, timeline = self._buffer_world(states)
        checked = validate_world(self.book.program, world)
        rows = len(states)
        first = self.n_steps - rows
        with np.errstate(all="ignore"):
            values = self.ev.evaluate(self.ev.rules, checked, timeline.n_states, timeline)
        out = {}
        for k, name in enumerate(self.horizon):
            last = self.n_steps - 1 if final else self.n_steps - 1 - self.horizon[name]
            samples = np.arange(self._decided[name], last + 1)
            if len(samples) == 0:
                continue
            if commit:
                self._decided[name] = int(last) + 1
            local = samples - first  # rows of each run's episode in the buffer
            column = np.asarray(np.broadcast_to(values[k], (timeline.n_states,)), dtype=np.float64)
            got = column[(np.arange(self.n_runs)[None, :] * rows + local[:, None])]  # (samples, R)
            with np.errstate(invalid="ignore"):
                bad = ~(got >= 0)
            if bad.any():
                s, r = (int(x) for x in np.argwhere(bad)[0])
                raise EvaluationError(f"rule `{name}` is {got[s, r]:.6g} at sample {samples[s]} of run {r} "
                                      "(a rule scores >= 0)", self.book.program.rules[k].span)
            out[name] = Decided(samples, got)
        return out
