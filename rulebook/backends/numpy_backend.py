"""numpy backend: the vectorized evaluator with numpy as its array library.

IEEE semantics as the reference interpreter (x/0 = +-inf, 0/0 = nan; sqrt of a negative is 0);
floating-point warnings are silenced inside `score` because untaken branches of an `if` are computed
for every state and may divide by zero there.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from rulebook import ir
from rulebook.backends.vectorized import ArrayOps, VectorizedEvaluator, chunks

_INF_BITS = {"min": np.uint64(0x7FF0000000000000), "max": np.uint64(0xFFF0000000000000)}  # +inf, -inf
# A member's penalty is -0.0, not +0.0: x + -0.0 is x bit for bit (also for x = -0.0, which + 0.0 would
# turn into +0.0 and so flip 1 / min(...) from -inf to +inf).
_SIGN_BIT = np.uint64(0x8000000000000000)


def _fast_sum(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
    return np.einsum("...j->...", np.multiply(values, mask))


def _fast_extreme(op: str) -> Callable[[np.ndarray, np.ndarray, bool], np.ndarray]:
    fold = np.minimum if op == "min" else np.maximum

    def extreme(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
        penalty = ((np.logical_not(mask).astype(np.uint64) * (_INF_BITS[op] ^ _SIGN_BIT)) ^ _SIGN_BIT).view(np.float64)
        return _fold_columns(fold, values + penalty)

    return extreme


def _hits(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
    return mask if members_only else np.logical_and(mask, values)


def _fast_all(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
    return ~_fold_columns(np.logical_or, np.logical_and(mask, np.logical_not(values)))


def _fast_any(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
    return _fold_columns(np.logical_or, _hits(values, mask, members_only))


def _fast_count(values: np.ndarray, mask: np.ndarray, members_only: bool) -> np.ndarray:
    return np.einsum("...j->...", _hits(values, mask, members_only), dtype=np.float64, casting="safe")


@dataclass(frozen=True)
class _Reduction:
    """One aggregate over the last axis: the empty set's value, the obvious `where` form over the
    masked values, and the fast form (values, mask, members_only) -> result."""

    identity: float | bool
    plain: Callable[[np.ndarray], np.ndarray]
    fast: Callable[[np.ndarray, np.ndarray, bool], np.ndarray]
    floats: bool  # a float result: a NaN in it sends the chunk to the plain form


REDUCTIONS: dict[str, _Reduction] = {
    "sum": _Reduction(0.0, lambda masked: masked.sum(axis=-1), _fast_sum, True),
    "min": _Reduction(np.inf, lambda masked: masked.min(axis=-1, initial=np.inf), _fast_extreme("min"), True),
    "max": _Reduction(-np.inf, lambda masked: masked.max(axis=-1, initial=-np.inf), _fast_extreme("max"), True),
    "all": _Reduction(True, lambda masked: np.all(masked, axis=-1), _fast_all, False),
    "any": _Reduction(False, lambda masked: np.any(masked, axis=-1), _fast_any, False),
    "count": _Reduction(0.0, lambda masked: masked.sum(axis=-1, dtype=np.float64), _fast_count, False),
}


def _reduce(op: str, values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Reduce the last (object) axis of `values` over the members `mask`.

    The obvious `np.where(mask, values, identity).op(axis=-1)` is slow twice over: `where` on an
    irregular mask mispredicts a branch per element, and numpy reduces a short last axis row by row.
    So the float reductions multiply or add a branch-free penalty and fold the columns; they fall back
    to the obvious form for a chunk whose result holds a NaN (a masked-out inf or NaN can cause one,
    and only the obvious form gives the reference's answer then). bench_scorer.py measures the gain.
    `values is mask` (count(S), empty(S)) counts the members themselves.
    """
    reduction = ir.rule_for(REDUCTIONS, op, "backend `numpy`", "the aggregate")
    members_only = values is mask and op in ("any", "count")
    if values is not mask:
        shape = np.broadcast_shapes(np.shape(values), mask.shape)
        values, mask = np.broadcast_to(values, shape), np.broadcast_to(mask, shape)
    if mask.shape[-1] == 0:
        return _reduce_with_where(op, values, mask)
    result = reduction.fast(values, mask, members_only)
    if reduction.floats and np.isnan(result).any():
        return _reduce_with_where(op, values, mask)
    return result


def _reduce_with_where(op: str, values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    reduction = REDUCTIONS[op]
    return reduction.plain(np.where(mask, values, reduction.identity))


# Below this many rows (states x outer objects), `f.accumulate` along the last axis is cheaper than one
# ufunc call per column: the closed loop's controller call has one row (16 columns: 1.3 against 29 us).
_ACCUMULATE_ROWS = 64


def _fold_columns(f: np.ufunc, x: np.ndarray) -> np.ndarray:
    """f folded over the last axis one column at a time (elementwise over the other axes: vectorized).

    Few rows: `f.accumulate`, which applies the same binary f in the same order (out = f(out, column k)),
    so the same bits, signed zeros and NaNs included (tests/rulebook/test_numpy_reduce.py)."""
    if x.shape[-1] > 1 and x.size <= _ACCUMULATE_ROWS * x.shape[-1]:
        return f.accumulate(x, axis=-1)[..., -1]
    out = np.array(x[..., 0], copy=True)
    for k in range(1, x.shape[-1]):
        f(out, x[..., k], out=out)
    return out


def ieee_pow(a, b):
    if np.ndim(b) == 0 and b == 2:  # the common case (v^2): a multiply, not the general power
        return np.multiply(a, a, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    out = np.power(a, b)
    # C99 (and the reference): (-inf)^y is +inf for y > 0 and +0 for y < 0 when y is not an integer;
    # numpy says NaN there, as for any negative base.
    fractional = np.not_equal(np.floor(b), b)
    if np.any(fractional):
        out = np.where(np.isneginf(a) & fractional, np.where(np.greater(b, 0), np.inf, 0.0), out)
    return out


def _sqrt(x):
    return np.sqrt(np.maximum(x, 0.0))


# Two-argument min/max as the reference's (Python's min/max): the first of equal values, so min(0, -0) is
# 0 and min(-0, 0) is -0 (np.minimum returns the last; the sign shows through 1/x), and NaN wins.
def _min2(a, b):
    return np.where((a <= b) | np.isnan(a), a, b)


def _max2(a, b):
    return np.where((a >= b) | np.isnan(a), a, b)


def _clip(x, lo, hi):
    return _min2(_max2(x, lo), hi)


NUMPY_OPS = ArrayOps(
    unary={"neg": np.negative, "not": np.logical_not},
    binary={
        "add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.true_divide,
        "pow": lambda a, b: ieee_pow(a, b),
        "lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
        "eq": np.equal, "ne": np.not_equal, "and": np.logical_and, "or": np.logical_or,
    },
    call={"sqrt": _sqrt, "abs": np.abs, "min": lambda *xs: _fold(_min2, xs),
          "max": lambda *xs: _fold(_max2, xs), "clip": _clip},
    where=np.where,
    reduce={op: functools.partial(_reduce, op) for op in REDUCTIONS},
    reshape=lambda x, shape: np.reshape(x, shape),
    broadcast_to=lambda x, shape: np.broadcast_to(x, shape),
    constant=lambda value, like: np.float64(value) if isinstance(value, float | int) and not isinstance(
        value, bool) else np.bool_(value),
    logical_and=np.logical_and,
)


def _fold(f, xs):
    out = xs[0]
    for x in xs[1:]:
        out = f(out, x)
    return out


def compile_program(program: ir.Program, params: Mapping[str, float]) -> VectorizedEvaluator:
    return VectorizedEvaluator(program, params, NUMPY_OPS, "backend `numpy`")


def evaluate(ev: VectorizedEvaluator, roots: list[ir.Node], world: Mapping[str, np.ndarray],
             chunk_size: int = 1 << 14, check_chunk: Callable[[Mapping[str, np.ndarray]], None] | None = None
             ) -> np.ndarray:
    """Evaluate `roots` (nodes of `ev`) on every state of a validated world: float64 (N, len(roots)).

    `check_chunk` sees each chunk before it is evaluated (the NaN/inf check, while the chunk is in cache).
    """
    n = len(world["obj.valid"])
    out = np.empty((n, len(roots)), dtype=np.float64)
    with np.errstate(all="ignore"):
        for start, stop, timeline in chunks(ev, world, n, chunk_size):
            chunk = {k: v[start:stop] for k, v in world.items()}
            if check_chunk is not None:
                check_chunk(chunk)
            for j, value in enumerate(ev.evaluate(roots, chunk, stop - start, timeline)):
                out[start:stop, j] = value
    return out
