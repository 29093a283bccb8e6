"""Temporal formulas: a small frozen AST, its exact discrete-time semantics, and two evaluators.

Data flow: a world's signals (dict of (N,) or (N, M) arrays) + its Timeline (timeline.py) ->
`robustness` / `satisfied` (vectorized, on windows.py or windows_torch.py) or `reference_robustness`
/ `reference_satisfied` (pure Python, one sample at a time: the oracle the fast path is tested
against). The language (grammar/IR) is meant to lower its temporal operators onto these nodes.

Semantics (docs/temporal.md has the tables). Sample i lies in episode [s, f) of the Timeline.
Intervals are in seconds and become sample offsets lo..hi with lo*dt >= a, hi*dt <= b.

- Compare(l, op, r): robustness r - l for `<`/`<=`, l - r for `>`/`>=` (strictness does not change
  the number; the boolean semantics is the exact comparison); 0 where l == r, which also defines
  the case of two equal infinities (an empty max window compared with another).
- Not: -rho. And: min. Or: max. Implies(p, q): max(-rho_p, rho_q).
- Prev(phi): rho(phi, i-1); at the episode's first sample +inf (weak previous: "no previous state"
  is not a violation). Next(phi): rho(phi, i+1); at the last sample +inf (weak next).
- Once[a,b]: max over j in [i-b, i-a] ∩ episode, -inf if empty. Historically: min, +inf if empty.
- Since[a,b](p, q): max over d in [a, b], j = i-d in the episode, of min(rho_q(j), min_{k in (j, i]} rho_p(k)).
- Eventually[a,b]: max over j in [i+a, i+b] ∩ episode; Always: min; Until[a,b](p, q): max over d in
  [a, b], j = i+d in the episode, of min(rho_q(j), min_{k in [i, j)} rho_p(k)).
- Trace ends: windows are clipped to the episode (the samples that exist); an empty window gives the
  identity (always/historically +inf, eventually/once/since/until -inf). So a bounded-future value at
  the last samples is judged on the samples that exist -- rtamt's discrete-time offline semantics.
  `decided(phi, timeline)` marks the samples whose whole future window lies inside the episode.
- Signal terms: Var, Const, PrevValue(x, initial) (x at i-1; at the first sample `initial`, or x(i)
  itself when initial is None), Aggregate(max|min|sum, x, [a,b], future) over the same clipped windows.
- Boolean semantics: the same evaluation with every comparison replaced by +1 (holds, exactly) or -1;
  max/min/negation on {-1, +1, ±inf} is the Boolean algebra, so satisfied = value > 0.
  Soundness: rho > 0 implies satisfied, rho < 0 implies violated; rho = 0 decides nothing.
- Objects absent at a sample (present = False) are skipped: every window, prev and next reads only
  samples where the object is present (an absent sample is the operator's identity), and the value at
  an absent sample itself is meaningless (masked by the caller).
- Online delay: an online monitor decides sample i once sample i + future_horizon(phi) is in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rulebook.errors import BackendError, WorldError
from rulebook.temporal.timeline import Timeline

INF = math.inf


# ---------------------------------------------------------------------------------------------- AST
@dataclass(frozen=True)
class Interval:
    """[lo, hi] in seconds (hi may be inf for past operators only)."""

    lo: float
    hi: float

    def __str__(self) -> str:
        return f"[{self.lo:g} s, {self.hi:g} s]"


@dataclass(frozen=True)
class Var:
    name: str


@dataclass(frozen=True)
class Const:
    value: float


@dataclass(frozen=True)
class PrevValue:
    """x at the previous sample; at the first sample (or after an absence) `initial`, or x itself if None."""

    expr: Expr
    initial: float | None = None


@dataclass(frozen=True)
class Aggregate:
    """max / min / sum of expr over the past (or future) window."""

    op: str
    expr: Expr
    window: Interval
    future: bool = False


Expr = Var | Const | PrevValue | Aggregate

COMPARISONS = ("<", "<=", ">", ">=")


@dataclass(frozen=True)
class Compare:
    lhs: Expr
    op: str
    rhs: Expr


@dataclass(frozen=True)
class Not:
    phi: Formula


@dataclass(frozen=True)
class And:
    lhs: Formula
    rhs: Formula


@dataclass(frozen=True)
class Or:
    lhs: Formula
    rhs: Formula


@dataclass(frozen=True)
class Implies:
    lhs: Formula
    rhs: Formula


@dataclass(frozen=True)
class Prev:
    phi: Formula


@dataclass(frozen=True)
class Next:
    phi: Formula


@dataclass(frozen=True)
class Once:
    phi: Formula
    window: Interval


@dataclass(frozen=True)
class Historically:
    phi: Formula
    window: Interval


@dataclass(frozen=True)
class Since:
    lhs: Formula
    rhs: Formula
    window: Interval


@dataclass(frozen=True)
class Eventually:
    phi: Formula
    window: Interval


@dataclass(frozen=True)
class Always:
    phi: Formula
    window: Interval


@dataclass(frozen=True)
class Until:
    lhs: Formula
    rhs: Formula
    window: Interval


Formula = Compare | Not | And | Or | Implies | Prev | Next | Once | Historically | Since | Eventually | Always | Until
PAST_WINDOWED = (Once, Historically, Since)
FUTURE_WINDOWED = (Eventually, Always, Until)


def children(node: Any) -> tuple:
    """The sub-formulas and sub-expressions of a node, in order."""
    if isinstance(node, (Var, Const)):
        return ()
    if isinstance(node, (PrevValue, Aggregate)):
        return (node.expr,)
    if isinstance(node, Compare):
        return (node.lhs, node.rhs)
    if isinstance(node, (Not, Prev, Next, Once, Historically, Eventually, Always)):
        return (node.phi,)
    if isinstance(node, (And, Or, Implies, Since, Until)):
        return (node.lhs, node.rhs)
    raise BackendError(f"not a temporal formula node: {type(node).__name__}")


def signal_names(node: Any) -> set[str]:
    """Every signal (world field) the formula reads."""
    if isinstance(node, Var):
        return {node.name}
    out: set[str] = set()
    for c in children(node):
        out |= signal_names(c)
    return out


def is_temporal(node: Any) -> bool:
    """Does the formula look at any sample other than the current one?"""
    if isinstance(node, (PrevValue, Aggregate, Prev, Next, *PAST_WINDOWED, *FUTURE_WINDOWED)):
        return True
    return any(is_temporal(c) for c in children(node))


# ----------------------------------------------------------------------------------- sample offsets
def _window_samples(node: Any, timeline: Timeline) -> tuple[int, int | None]:
    future = isinstance(node, FUTURE_WINDOWED) or (isinstance(node, Aggregate) and node.future)
    what = f"`{type(node).__name__.lower()}{node.window}`"
    if future and math.isinf(node.window.hi):
        raise WorldError(f"{what}: a future window must be bounded (an online monitor could never decide it)")
    return timeline.samples(node.window.lo, node.window.hi, what)


def _future_window_samples(node: Any, timeline: Timeline) -> tuple[int, int]:
    """(lo, hi) of a future window, which _window_samples has refused unless it is bounded."""
    lo, hi = _window_samples(node, timeline)
    assert hi is not None  # an unbounded future window raised WorldError above
    return lo, hi


def future_horizon(node: Any, timeline: Timeline) -> int:
    """How many samples after i the value at i reads (exactly): the delay of an online monitor."""
    h = [future_horizon(c, timeline) for c in children(node)]
    if isinstance(node, (Var, Const)):
        return 0
    if isinstance(node, PrevValue) and node.initial is None:
        return h[0]  # "hold" reads x at i itself where there is no previous sample
    if isinstance(node, (PrevValue, Prev)):
        return max(h[0] - 1, 0)
    if isinstance(node, Next):
        return h[0] + 1
    if isinstance(node, Aggregate):
        if node.future:
            return h[0] + _future_window_samples(node, timeline)[1]
        return max(h[0] - _window_samples(node, timeline)[0], 0)
    if isinstance(node, (Eventually, Always)):
        return h[0] + _future_window_samples(node, timeline)[1]
    if isinstance(node, (Once, Historically)):
        return max(h[0] - _window_samples(node, timeline)[0], 0)
    if isinstance(node, Since):
        lo, hi = _window_samples(node, timeline)
        return max(h[1] - lo, h[0] if hi is None or hi >= 1 else 0, 0)
    if isinstance(node, Until):
        lo, hi = _future_window_samples(node, timeline)
        return max(hi + h[1], hi - 1 + h[0] if hi >= 1 else 0)
    return max(h)


def past_depth(node: Any, timeline: Timeline) -> int | None:
    """How many samples before i the value at i reads; None if unbounded (a past window [a, inf))."""
    maybe = [past_depth(c, timeline) for c in children(node)]
    if any(x is None for x in maybe):
        return None
    d = [x for x in maybe if x is not None]  # every one of them, by the test above
    if isinstance(node, (Var, Const)):
        return 0
    if isinstance(node, (PrevValue, Prev)):
        return d[0] + 1
    if isinstance(node, Next):
        return max(d[0] - 1, 0)
    if isinstance(node, Aggregate):
        lo, hi = _window_samples(node, timeline)
        if node.future:
            return max(d[0] - lo, 0)
        return None if hi is None else d[0] + hi
    if isinstance(node, (Once, Historically)):
        lo, hi = _window_samples(node, timeline)
        return None if hi is None else d[0] + hi
    if isinstance(node, Since):
        lo, hi = _window_samples(node, timeline)
        return None if hi is None else max(d[1] + hi, d[0] + hi - 1)
    if isinstance(node, (Eventually, Always)):
        return max(d[0] - _window_samples(node, timeline)[0], 0)
    if isinstance(node, Until):
        lo, hi = _future_window_samples(node, timeline)
        return max(d[1] - lo, d[0] if hi >= 1 else 0, 0)
    return max(d)


def decided(node: Any, timeline: Timeline) -> np.ndarray:
    """(N,) True where the value does not depend on where the episode ends (i + horizon inside it)."""
    h = future_horizon(node, timeline)
    lengths = timeline.lengths
    position = timeline.position()
    return position + h < np.repeat(lengths, lengths)


# ------------------------------------------------------------------------------- signal validation
def _signals(node: Any, signals: Mapping[str, Any], timeline: Timeline, to_array: Callable) -> dict[str, Any]:
    out = {}
    n = timeline.n_states
    for name in sorted(signal_names(node)):
        if name not in signals:
            raise WorldError(f"the formula reads signal `{name}`, which the world does not have")
        arr = to_array(signals[name])
        if arr.ndim not in (1, 2) or arr.shape[0] != n:
            raise WorldError(f"`{name}` must have shape ({n},) or ({n}, M), got {tuple(arr.shape)}")
        out[name] = arr
    return out


def _check_finite(values: dict[str, np.ndarray], present: np.ndarray | None) -> None:
    for name, arr in values.items():
        bad = ~np.isfinite(arr)
        if present is not None and arr.ndim == 2:
            bad &= present
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            raise WorldError(f"`{name}` holds NaN or inf (first at row {where[0]}"
                             + (f", slot {where[1]})" if len(where) > 1 else ")"))


# -------------------------------------------------------------------------- the vectorized evaluator
class _Vectorized:
    """One method per node kind; `K` is the kernel module (windows or windows_torch)."""

    def __init__(self, kernels: Any, signals: dict, timeline: Timeline, present: Any, sign: bool, two_d: bool):
        self.K = kernels
        self.const_shape = (timeline.n_states, 1) if two_d else (timeline.n_states,)
        self.like = next(iter(signals.values()), None)  # constants are made on the signals' device
        self.signals = signals
        self.timeline = timeline
        self.offsets = timeline.offsets
        self.present = present
        self.sign = sign
        self.memo: dict[Any, Any] = {}

    def eval(self, node: Any) -> Any:
        hit = self.memo.get(node)
        if hit is None:
            hit = getattr(self, "_" + type(node).__name__)(node)
            self.memo[node] = hit
        return hit

    def masked(self, x: Any, identity: float) -> Any:
        """x where the object is present, the reading operator's identity where it is absent."""
        if self.present is None:
            return x
        return self.K.where(self.present, x, identity)

    # signal terms
    def _Var(self, node: Var) -> Any:
        return self.signals[node.name]

    def _Const(self, node: Const) -> Any:
        return self.K.full(self.const_shape, float(node.value), self.like)

    def _PrevValue(self, node: PrevValue) -> Any:
        x = self.eval(node.expr)
        fallback = x if node.initial is None else self.K.full_like(x, float(node.initial))
        previous = self.K.shift(x, self.offsets, 1, fallback)
        if self.present is None:
            return previous
        was_present = self.K.shift(self.present, self.offsets, 1, False)
        return self.K.where(was_present, previous, fallback)

    def _Aggregate(self, node: Aggregate) -> Any:
        lo, hi = _window_samples(node, self.timeline)
        identity = {"max": -INF, "min": INF, "sum": 0.0}.get(node.op)
        if identity is None:
            raise BackendError(f"aggregate `{node.op}` over a window is not supported (max, min, sum are)")
        kernel = getattr(self.K, "window_" + node.op)
        return kernel(self.masked(self.eval(node.expr), identity), self.offsets, lo, hi, future=node.future,
                      phase=self.timeline.first_position)

    # formulas
    def _Compare(self, node: Compare) -> Any:
        lhs, rhs = self.eval(node.lhs), self.eval(node.rhs)
        if node.op not in COMPARISONS:
            raise BackendError(f"comparison `{node.op}` is not supported ({', '.join(COMPARISONS)} are)")
        if self.sign:
            holds = {"<": lhs < rhs, "<=": lhs <= rhs, ">": lhs > rhs, ">=": lhs >= rhs}[node.op]
            return self.K.where(holds, 1.0, -1.0)
        if node.op in (">", ">="):
            lhs, rhs = rhs, lhs
        with np.errstate(invalid="ignore"):  # inf - inf where both sides are the same infinity: 0 below
            return self.K.where(lhs == rhs, 0.0, rhs - lhs)

    def _Not(self, node: Not) -> Any:
        return -self.eval(node.phi)

    def _And(self, node: And) -> Any:
        return self.K.minimum(self.eval(node.lhs), self.eval(node.rhs))

    def _Or(self, node: Or) -> Any:
        return self.K.maximum(self.eval(node.lhs), self.eval(node.rhs))

    def _Implies(self, node: Implies) -> Any:
        return self.K.maximum(-self.eval(node.lhs), self.eval(node.rhs))

    def _Prev(self, node: Prev) -> Any:
        return self.K.shift(self.masked(self.eval(node.phi), INF), self.offsets, 1, INF)

    def _Next(self, node: Next) -> Any:
        return self.K.shift(self.masked(self.eval(node.phi), INF), self.offsets, -1, INF)

    def _window(self, node: Any, kernel: Callable, identity: float, future: bool) -> Any:
        lo, hi = _window_samples(node, self.timeline)
        return kernel(self.masked(self.eval(node.phi), identity), self.offsets, lo, hi, future=future,
                      phase=self.timeline.first_position)

    def _Once(self, node: Once) -> Any:
        return self._window(node, self.K.window_max, -INF, False)

    def _Historically(self, node: Historically) -> Any:
        return self._window(node, self.K.window_min, INF, False)

    def _Eventually(self, node: Eventually) -> Any:
        return self._window(node, self.K.window_max, -INF, True)

    def _Always(self, node: Always) -> Any:
        return self._window(node, self.K.window_min, INF, True)

    def _binary_window(self, node: Any, kernel: Callable) -> Any:
        lo, hi = _window_samples(node, self.timeline)
        p = self.masked(self.eval(node.lhs), INF)
        q = self.masked(self.eval(node.rhs), -INF)
        p, q = self.K.broadcast(p, q)
        return kernel(p, q, self.offsets, lo, hi)

    def _Since(self, node: Since) -> Any:
        return self._binary_window(node, self.K.since)

    def _Until(self, node: Until) -> Any:
        return self._binary_window(node, self.K.until)


class _NumpyKernels:
    """windows.py plus the pointwise ops the evaluator needs, as one namespace."""

    from rulebook.temporal import windows as _w

    window_max = staticmethod(_w.window_max)
    window_min = staticmethod(_w.window_min)
    window_sum = staticmethod(_w.window_sum)
    shift = staticmethod(_w.shift)
    since = staticmethod(_w.since)
    until = staticmethod(_w.until)
    where = staticmethod(np.where)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    full = staticmethod(lambda shape, v, like=None: np.full(shape, v))
    full_like = staticmethod(lambda x, v: np.full_like(x, v, dtype=np.float64))
    broadcast = staticmethod(lambda a, b: np.broadcast_arrays(a, b))


def _prepare(node: Any, signals: Mapping[str, Any], timeline: Timeline, present: Any, backend: str):
    if backend == "numpy":
        kernels: Any = _NumpyKernels
        values = _signals(node, signals, timeline, lambda a: np.asarray(a, dtype=np.float64))
        mask: Any = None if present is None else np.asarray(present, dtype=bool)  # an ndarray or a tensor
        _check_finite(values, mask)
    elif backend == "torch":
        import torch

        from rulebook.temporal import windows_torch as kernels

        values = _signals(node, signals, timeline, lambda a: torch.as_tensor(a, dtype=torch.float64))
        mask = None if present is None else torch.as_tensor(present, dtype=torch.bool)
        _check_finite({k: v.detach().cpu().numpy() for k, v in values.items()},
                      None if mask is None else mask.cpu().numpy())
    else:
        raise BackendError(f"temporal evaluation has no backend `{backend}` (numpy, torch)")
    two_d = any(v.ndim == 2 for v in values.values()) or (mask is not None and mask.ndim == 2)
    if two_d:  # ego signals (N,) beside object signals (N, M): a column that broadcasts over slots
        values = {k: (v[:, None] if v.ndim == 1 else v) for k, v in values.items()}
        if mask is not None and mask.ndim == 1:
            mask = mask[:, None]
    return kernels, values, mask, two_d


def evaluate_arrays(phi: Formula, signals: dict[str, Any], timeline: Timeline, present: Any, backend: str,
                    sign: bool) -> Any:
    """The vectorized evaluator on arrays the caller has already checked (the language's backends: an
    atom may be an empty aggregate's +-inf, which `robustness` would refuse). Every signal is (N,) or
    (N, K) float64 of the backend's library; `sign` selects the Boolean semantics (value > 0 holds)."""
    if backend == "numpy":
        kernels: Any = _NumpyKernels
    elif backend == "torch":
        from rulebook.temporal import windows_torch as kernels
    else:
        raise BackendError(f"temporal evaluation has no backend `{backend}` (numpy, torch)")
    two_d = any(v.ndim == 2 for v in signals.values()) or (present is not None and present.ndim == 2)
    if two_d:
        signals = {k: (v[:, None] if v.ndim == 1 else v) for k, v in signals.items()}
    return _Vectorized(kernels, signals, timeline, present, sign, two_d).eval(phi)


def robustness(phi: Formula, signals: Mapping[str, Any], timeline: Timeline, present: Any = None,
               backend: str = "numpy") -> Any:
    """Signed STL robustness at every sample: (N,) or (N, M) float64 (torch: differentiable)."""
    kernels, values, mask, two_d = _prepare(phi, signals, timeline, present, backend)
    return _Vectorized(kernels, values, timeline, mask, False, two_d).eval(phi)


def satisfied(phi: Formula, signals: Mapping[str, Any], timeline: Timeline, present: Any = None,
              backend: str = "numpy") -> Any:
    """Boolean semantics at every sample (exact comparisons): True where phi holds."""
    kernels, values, mask, two_d = _prepare(phi, signals, timeline, present, backend)
    return _Vectorized(kernels, values, timeline, mask, True, two_d).eval(phi) > 0


def violated(phi: Formula, signals: Mapping[str, Any], timeline: Timeline, present: Any = None,
             backend: str = "numpy") -> Any:
    """True where phi is violated (the negation of `satisfied`)."""
    return ~satisfied(phi, signals, timeline, present, backend)


# ------------------------------------------------------------------------------ the reference oracle
class STLReference:
    """The definitions above, one sample at a time, for one column of objects (pure Python)."""

    def __init__(self, signals: dict[str, list[float]], timeline: Timeline, present: list[bool], sign: bool):
        self.signals = signals
        self.timeline = timeline
        self.present = present
        self.sign = sign
        ep = timeline.episode_of_row()
        self.start = [int(timeline.offsets[e]) for e in ep]
        self.stop = [int(timeline.offsets[e + 1]) for e in ep]
        self.memo: dict[tuple[Any, int], float] = {}

    def rows(self, i: int, lo: int, hi: int | None, future: bool) -> list[int]:
        """The rows of the window that exist in the episode and where the object is present."""
        s, f = self.start[i], self.stop[i]
        if future:
            last = f - 1 if hi is None else min(i + hi, f - 1)
            js = range(i + lo, last + 1)
        else:
            first = s if hi is None else max(i - hi, s)
            js = range(first, i - lo + 1)
        return [j for j in js if self.present[j]]

    def at(self, node: Any, i: int) -> float:
        key = (node, i)
        if key not in self.memo:
            self.memo[key] = getattr(self, "_" + type(node).__name__)(node, i)
        return self.memo[key]

    def _Var(self, node, i):
        return self.signals[node.name][i]

    def _Const(self, node, i):
        return float(node.value)

    def _PrevValue(self, node, i):
        if i - 1 >= self.start[i] and self.present[i - 1]:
            return self.at(node.expr, i - 1)
        return self.at(node.expr, i) if node.initial is None else float(node.initial)

    def _Aggregate(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        vals = [self.at(node.expr, j) for j in self.rows(i, lo, hi, node.future)]
        if node.op == "sum":
            return math.fsum(vals)
        if not vals:
            return -INF if node.op == "max" else INF
        return max(vals) if node.op == "max" else min(vals)

    def _Compare(self, node, i):
        lhs, rhs = self.at(node.lhs, i), self.at(node.rhs, i)
        if self.sign:
            holds = {"<": lhs < rhs, "<=": lhs <= rhs, ">": lhs > rhs, ">=": lhs >= rhs}[node.op]
            return 1.0 if holds else -1.0
        if node.op in (">", ">="):
            lhs, rhs = rhs, lhs
        return 0.0 if lhs == rhs else rhs - lhs

    def _Not(self, node, i):
        return -self.at(node.phi, i)

    def _And(self, node, i):
        return min(self.at(node.lhs, i), self.at(node.rhs, i))

    def _Or(self, node, i):
        return max(self.at(node.lhs, i), self.at(node.rhs, i))

    def _Implies(self, node, i):
        return max(-self.at(node.lhs, i), self.at(node.rhs, i))

    def _Prev(self, node, i):
        ok = i - 1 >= self.start[i] and self.present[i - 1]
        return self.at(node.phi, i - 1) if ok else INF

    def _Next(self, node, i):
        ok = i + 1 < self.stop[i] and self.present[i + 1]
        return self.at(node.phi, i + 1) if ok else INF

    def _Once(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        return max([self.at(node.phi, j) for j in self.rows(i, lo, hi, False)], default=-INF)

    def _Historically(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        return min([self.at(node.phi, j) for j in self.rows(i, lo, hi, False)], default=INF)

    def _Eventually(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        return max([self.at(node.phi, j) for j in self.rows(i, lo, hi, True)], default=-INF)

    def _Always(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        return min([self.at(node.phi, j) for j in self.rows(i, lo, hi, True)], default=INF)

    def _Since(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        best = -INF
        for j in self.rows(i, lo, hi, False):
            held = [self.at(node.lhs, k) for k in range(j + 1, i + 1) if self.present[k]]
            best = max(best, min([self.at(node.rhs, j), *held]))
        return best

    def _Until(self, node, i):
        lo, hi = _window_samples(node, self.timeline)
        best = -INF
        for j in self.rows(i, lo, hi, True):
            held = [self.at(node.lhs, k) for k in range(i, j) if self.present[k]]
            best = max(best, min([self.at(node.rhs, j), *held]))
        return best


def _reference(phi: Formula, signals: Mapping[str, Any], timeline: Timeline, present: Any, sign: bool) -> np.ndarray:
    values = _signals(phi, signals, timeline, lambda a: np.asarray(a, dtype=np.float64))
    mask = None if present is None else np.asarray(present, dtype=bool)
    _check_finite(values, mask)
    n = timeline.n_states
    columns = max([v.shape[1] for v in values.values() if v.ndim == 2]
                  + ([mask.shape[1]] if mask is not None and mask.ndim == 2 else []), default=0)
    out = np.empty((n, max(columns, 1)))
    for m in range(max(columns, 1)):
        column = {k: [float(x) for x in (v[:, m] if v.ndim == 2 else v)] for k, v in values.items()}
        if mask is None:
            alive = [True] * n
        else:
            alive = [bool(x) for x in (mask[:, m] if mask.ndim == 2 else mask)]
        ref = STLReference(column, timeline, alive, sign)
        out[:, m] = [ref.at(phi, i) for i in range(n)]
    return out if columns else out[:, 0]


def reference_robustness(phi: Formula, signals: Mapping[str, Any], timeline: Timeline,
                         present: Any = None) -> np.ndarray:
    """The oracle for `robustness`: every sample from the definitions, one at a time."""
    return _reference(phi, signals, timeline, present, sign=False)


def reference_satisfied(phi: Formula, signals: Mapping[str, Any], timeline: Timeline,
                        present: Any = None) -> np.ndarray:
    """The oracle for `satisfied`."""
    return _reference(phi, signals, timeline, present, sign=True) > 0
