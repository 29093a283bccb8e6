"""The time axis of a batch of realizations: which rows of a world form one realization, and the step.

Layout (the world's contract; docs/temporal.md, "Layout"):

- `time.t` (N,) float, seconds; `time.episode` (N,) int, the realization each state belongs to.
- States are sorted by (episode, t): each episode is one contiguous run of rows, episodes in
  non-decreasing id order, time stamps strictly increasing inside an episode.
- One uniform step `dt` for the whole batch (every consecutive pair of states in an episode is `dt`
  apart, to a relative 1e-6). Windows are defined on sample counts: `[a, b]` seconds covers the
  offsets k with a <= k*dt <= b. A gap (a missing state) is therefore an error, not a longer step.
- `time.t` without `time.episode`: the whole batch is one realization. `time.episode` without
  `time.t` is an error (no step). No time fields at all (today's worlds): every state is its own
  one-state realization, with no step; only operators that need no duration (`prev`, `next`, [0, 0]
  windows) can be evaluated there, others are refused naming `time.t`.

The validated result is a `Timeline`: ragged `offsets` (E+1,) so that episode e is rows
offsets[e]:offsets[e+1]; every temporal kernel (windows.py, windows_torch.py) consumes these offsets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rulebook.errors import WorldError

STEP_RTOL = 1e-6  # relative tolerance on each step against dt (float time stamps like 0.1*k drift ~1e-16)


@dataclass(frozen=True, eq=False)
class Timeline:
    """Episodes of a batch as ragged offsets, plus the uniform step.

    offsets: (E+1,) int64, strictly increasing, offsets[0] = 0, offsets[-1] = N.
    dt: the step in seconds, or None where no episode has two states (or the world has no time).
    t: (N,) float64 time stamps, or None for an untimed world.
    first_position: (E,) int, the position in its run of each episode's first row; None = 0 (every
      episode is a whole run). The online monitor evaluates the suffix of a run that it holds: window
      sums then use the same blocks, hence the same rounding, as offline.
    """

    offsets: np.ndarray
    dt: float | None
    t: np.ndarray | None = None
    first_position: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.offsets[-1])

    @property
    def n_episodes(self) -> int:
        return len(self.offsets) - 1

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def episode_of_row(self) -> np.ndarray:
        """(N,) the episode index (0..E-1, not the world's id) of each row."""
        return np.repeat(np.arange(self.n_episodes), self.lengths)

    def position(self) -> np.ndarray:
        """(N,) each row's index inside its episode (0 at the episode's first state)."""
        return np.arange(self.n_states) - np.repeat(self.offsets[:-1], self.lengths)

    def samples(self, seconds_lo: float, seconds_hi: float, what: str = "interval") -> tuple[int, int | None]:
        """[a, b] seconds -> (lo, hi) sample offsets with a <= k*dt <= b; hi None for b = inf.

        Errors name the interval (`what`) when it is malformed, empty on this grid, or needs a step
        that the world does not have.
        """
        a, b = float(seconds_lo), float(seconds_hi)
        if not (a >= 0 and b >= a) or math.isnan(a) or math.isnan(b):
            raise WorldError(f"{what}: the interval [{a:g} s, {b:g} s] must satisfy 0 <= a <= b")
        if a == 0 and b == 0:
            return 0, 0
        if self.dt is None:
            raise WorldError(f"{what}: a duration needs the step of the world's `time.t` "
                             f"(the world has no `time.t`, or no episode with two states)")
        lo = math.ceil(a / self.dt - 1e-9)
        if math.isinf(b):
            return lo, None
        hi = math.floor(b / self.dt + 1e-9)
        if hi < lo:
            raise WorldError(f"{what}: the interval [{a:g} s, {b:g} s] holds no multiple of the step "
                             f"dt = {self.dt:g} s")
        return lo, hi

    def chunks(self, max_states: int):
        """Yield (first_row, stop_row, Timeline of those rows): whole episodes, at most `max_states`
        rows each (an episode longer than that is one chunk by itself). Episodes are independent, so
        evaluating chunk by chunk gives the batch's values with memory bounded by the chunk."""
        if max_states < 1:
            raise ValueError("max_states must be >= 1")
        e, n_episodes = 0, self.n_episodes
        while e < n_episodes:
            first = int(self.offsets[e])
            # the last episode boundary within first + max_states (at least one episode)
            stop_e = int(np.searchsorted(self.offsets, first + max_states, side="right")) - 1
            stop_e = max(stop_e, e + 1)
            stop = int(self.offsets[stop_e])
            t = None if self.t is None else self.t[first:stop]
            yield first, stop, Timeline(self.offsets[e:stop_e + 1] - first, self.dt, t)
            e = stop_e

    @staticmethod
    def untimed(n_states: int) -> Timeline:
        """Today's worlds: each state is its own one-state realization, no step."""
        return Timeline(np.arange(n_states + 1, dtype=np.int64), None, None)

    @staticmethod
    def from_lengths(lengths: Any, dt: float, t0: float = 0.0) -> Timeline:
        """Episodes of the given lengths, stamps t0 + k*dt (tests, simulators)."""
        lengths = np.asarray(lengths, dtype=np.int64)
        if lengths.ndim != 1 or (lengths <= 0).any():
            raise WorldError("episode lengths must be a 1-D array of positive ints")
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        pos = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lengths)
        return Timeline(offsets, float(dt), t0 + pos * float(dt))


def timeline_of(world: Mapping[str, Any], n_states: int | None = None, dt: float | None = None) -> Timeline:
    """Validate the time fields of a world (see the module docstring) and return its Timeline.

    `n_states` (N) is needed only for an untimed world, where there is no time field to read it from.
    `dt`: the step, when the caller knows it (a simulator); the stamps must then follow it, and a batch
    of one-state episodes still has a step. None: read it from the first step of the stamps.
    Every error is a WorldError naming the field and the first offending row.
    """
    if dt is not None and not (float(dt) > 0 and math.isfinite(float(dt))):
        raise WorldError(f"the step dt must be a positive number of seconds, got {dt!r}")
    if "time.t" not in world:
        if "time.episode" in world:
            raise WorldError("world has `time.episode` but no `time.t`: the step of a realization comes from `time.t`")
        if n_states is None:
            raise WorldError("an untimed world (no `time.t`) needs its number of states")
        return Timeline.untimed(n_states)
    t = _numeric_vector(world, "time.t", float_ok=True)
    n = len(t)
    if n_states is not None and n != n_states:
        raise WorldError(f"`time.t` must have shape ({n_states},), got ({n},)")
    bad = ~np.isfinite(t)
    if bad.any():
        raise WorldError(f"`time.t` holds NaN or inf (first at row {int(np.argmax(bad))})")
    if "time.episode" in world:
        episode = _numeric_vector(world, "time.episode", float_ok=False)
        if len(episode) != n:
            raise WorldError(f"`time.episode` must have shape ({n},) like `time.t`, got ({len(episode)},)")
        down = np.flatnonzero(episode[1:] < episode[:-1])
        if len(down):
            r = int(down[0]) + 1
            raise WorldError(f"`time.episode` is not sorted: row {r} has episode {episode[r]} after episode "
                             f"{episode[r - 1]} at row {r - 1} (states must be sorted by (episode, t), each "
                             f"episode one contiguous run of rows)")
        starts = np.flatnonzero(np.concatenate([[True], episode[1:] != episode[:-1]])) if n else np.zeros(0, int)
    else:
        starts = np.zeros(1 if n else 0, dtype=np.int64)
    offsets = np.concatenate([starts, [n]]).astype(np.int64)
    same = np.ones(max(n - 1, 0), dtype=bool)
    same[starts[1:] - 1] = False  # step r -> r+1 crosses an episode boundary
    step = np.diff(t)
    dup = np.flatnonzero(same & (step == 0))
    if len(dup):
        r = int(dup[0]) + 1
        raise WorldError(f"`time.t` has a duplicate time stamp at row {r} (t = {t[r]:g} s, as at row {r - 1})")
    back = np.flatnonzero(same & (step < 0))
    if len(back):
        r = int(back[0]) + 1
        raise WorldError(f"`time.t` is not sorted: row {r} has t = {t[r]:g} s after t = {t[r - 1]:g} s at row "
                         f"{r - 1} (states must be sorted by (episode, t))")
    steps = step[same]
    if len(steps) == 0:
        return Timeline(offsets, None if dt is None else float(dt), t)
    dt = float(steps[0]) if dt is None else float(dt)
    off = np.flatnonzero(same & (np.abs(step - dt) > STEP_RTOL * dt))
    if len(off):
        r = int(off[0]) + 1
        raise WorldError(f"`time.t` has a non-uniform step at row {r}: t jumps by {step[r - 1]:g} s from row "
                         f"{r - 1}, the step is dt = {dt:g} s (a missing or extra state? windows count samples, "
                         f"so every episode must be sampled every dt)")
    return Timeline(offsets, dt, t)


def _numeric_vector(world: Mapping[str, Any], key: str, float_ok: bool) -> np.ndarray:
    value = world[key]
    if type(value).__module__.startswith("torch"):
        value = value.detach().cpu().numpy()
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise WorldError(f"`{key}` must have shape (N,), got {tuple(arr.shape)}")
    kinds = "fiu" if float_ok else "iu"
    if arr.dtype.kind not in kinds:
        want = "numbers (seconds)" if float_ok else "ints (episode ids)"
        raise WorldError(f"`{key}` must hold {want}, got {arr.dtype}")
    return arr.astype(np.float64) if float_ok else arr.astype(np.int64)
