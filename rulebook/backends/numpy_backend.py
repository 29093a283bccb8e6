"""numpy backend: the vectorized evaluator with numpy as its array library.

IEEE semantics as the reference interpreter (x/0 = +-inf, 0/0 = nan; sqrt of a negative is 0);
floating-point warnings are silenced inside `score` because untaken branches of an `if` are computed
for every state and may divide by zero there.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from rulebook import ir
from rulebook.backends.vectorized import ArrayOps, VectorizedEvaluator

_IDENTITY = {"sum": 0.0, "min": np.inf, "max": -np.inf, "all": True, "any": False, "count": 0.0}
_INF_BITS = {"min": np.uint64(0x7FF0000000000000), "max": np.uint64(0xFFF0000000000000)}  # +inf, -inf
# A member's penalty is -0.0, not +0.0: x + -0.0 is x bit for bit (also for x = -0.0, which + 0.0 would
# turn into +0.0 and so flip 1 / min(...) from -inf to +inf).
_SIGN_BIT = np.uint64(0x8000000000000000)


def _reduce(op: str, values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Reduce the last (object) axis of `values` over the members `mask`.

    The obvious `np.where(mask, values, identity).op(axis=-1)` is slow twice over: `where` on an
    irregular mask mispredicts a branch per element, and numpy reduces a short last axis row by row.
    So the float reductions multiply or add a branch-free penalty and fold the columns; they fall back
    to the obvious form for a chunk whose result holds a NaN (a masked-out inf or NaN can cause one,
    and only the obvious form gives the reference's answer then). bench_scorer.py measures the gain.
    """
    members_only = values is mask and op in ("any", "count")  # empty(S), count(S)
    if values is not mask:
        shape = np.broadcast_shapes(np.shape(values), mask.shape)
        values, mask = np.broadcast_to(values, shape), np.broadcast_to(mask, shape)
    if mask.shape[-1] == 0:
        return _reduce_with_where(op, values, mask)
    if op in ("all", "any", "count"):
        hit = mask if members_only else np.logical_and(mask, np.logical_not(values) if op == "all" else values)
        if op == "count":
            return np.einsum("...j->...", hit, dtype=np.float64, casting="safe")
        found = _fold_columns(np.logical_or, hit)
        return ~found if op == "all" else found
    if op == "sum":
        result = np.einsum("...j->...", np.multiply(values, mask))
    else:
        penalty = ((np.logical_not(mask).astype(np.uint64) * (_INF_BITS[op] ^ _SIGN_BIT)) ^ _SIGN_BIT).view(np.float64)
        result = _fold_columns(np.minimum if op == "min" else np.maximum, values + penalty)
    if np.isnan(result).any():
        return _reduce_with_where(op, values, mask)
    return result


def _reduce_with_where(op: str, values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    masked = np.where(mask, values, _IDENTITY[op])
    if op == "count":
        return masked.sum(axis=-1, dtype=np.float64)
    if op == "sum":
        return masked.sum(axis=-1)
    if op == "min":
        return masked.min(axis=-1, initial=np.inf)
    if op == "max":
        return masked.max(axis=-1, initial=-np.inf)
    if op == "all":
        return np.all(masked, axis=-1)
    return np.any(masked, axis=-1)


def _fold_columns(f: np.ufunc, x: np.ndarray) -> np.ndarray:
    """f folded over the last axis one column at a time (elementwise over the other axes: vectorized)."""
    out = np.array(x[..., 0], copy=True)
    for k in range(1, x.shape[-1]):
        f(out, x[..., k], out=out)
    return out


def _pow(a, b):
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


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


NUMPY_OPS = ArrayOps(
    unary={"neg": np.negative, "not": np.logical_not},
    binary={
        "add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.true_divide,
        "pow": lambda a, b: _pow(a, b),
        "lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
        "eq": np.equal, "ne": np.not_equal, "and": np.logical_and, "or": np.logical_or,
    },
    call={"sqrt": _sqrt, "abs": np.abs, "min": lambda *xs: _fold(np.minimum, xs),
          "max": lambda *xs: _fold(np.maximum, xs), "clip": _clip},
    where=np.where,
    reduce=_reduce,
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
    return VectorizedEvaluator(program, params, NUMPY_OPS)


def evaluate(ev: VectorizedEvaluator, roots: list[ir.Node], world: Mapping[str, np.ndarray],
             chunk_size: int = 1 << 14, check_chunk: Callable[[Mapping[str, np.ndarray]], None] | None = None
             ) -> np.ndarray:
    """Evaluate `roots` (nodes of `ev`) on every state of a validated world: float64 (N, len(roots)).

    `check_chunk` sees each chunk before it is evaluated (the NaN/inf check, while the chunk is in cache).
    """
    n = len(world["obj.valid"])
    out = np.empty((n, len(roots)), dtype=np.float64)
    with np.errstate(all="ignore"):
        for start in range(0, n, chunk_size):
            stop = min(n, start + chunk_size)
            chunk = {k: v[start:stop] for k, v in world.items()}
            if check_chunk is not None:
                check_chunk(chunk)
            for j, value in enumerate(ev.evaluate(roots, chunk, stop - start)):
                out[start:stop, j] = value
    return out
