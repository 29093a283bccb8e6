"""torch backend: the vectorized evaluator with torch as its array library, on any device.

Same values as numpy. Differentiable where the math is: division by zero, sqrt at or below 0 and
fractional powers of non-positive numbers use the "double where" trick, so an untaken branch of an
`if` (which is computed for every state) cannot poison gradients with NaN.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import torch

from rulebook import ir
from rulebook.backends.vectorized import ArrayOps, VectorizedEvaluator, chunks

# op -> (the empty set's value, the reduction of the masked values over the last axis)
REDUCTIONS: dict[str, tuple[float | bool, Callable[[torch.Tensor], torch.Tensor]]] = {
    "sum": (0.0, lambda masked: masked.sum(dim=-1)),
    "min": (float("inf"), lambda masked: masked.amin(dim=-1)),
    "max": (float("-inf"), lambda masked: masked.amax(dim=-1)),
    "all": (True, lambda masked: masked.all(dim=-1)),
    "any": (False, lambda masked: masked.any(dim=-1)),
    "count": (0.0, lambda masked: masked.bool().sum(dim=-1).to(torch.float64)),
}


def _t(x, like: torch.Tensor) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    dtype = torch.bool if isinstance(x, bool) else torch.float64
    return torch.tensor(x, dtype=dtype, device=like.device)


def _div(a, b):
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    zero = b == 0
    if not bool(zero.any()):
        return a / b
    safe = torch.where(zero, torch.ones_like(b), b)
    ieee = (a.detach() / b.detach())  # +-inf or nan where b == 0, no gradient
    return torch.where(zero, ieee, a / safe)


def _sqrt(x):
    x = torch.as_tensor(x, dtype=torch.float64)
    positive = x > 0
    safe = torch.where(positive, x, torch.ones_like(x))
    root = torch.sqrt(safe)
    return torch.where(positive, root, torch.where(torch.isnan(x), x, torch.zeros_like(x)))


def _pow(a, b):
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    if b.numel() == 1 and float(b) == round(float(b)) and float(b) >= 0:
        return torch.pow(a, b)
    risky = a <= 0
    safe = torch.where(risky, torch.ones_like(a), a)
    return torch.where(risky, torch.pow(a.detach(), b.detach()), torch.pow(safe, b))


def _reduce(op: str, values, mask):
    identity, reduce = ir.rule_for(REDUCTIONS, op, "backend `torch`", "the aggregate")
    values = torch.as_tensor(values, device=mask.device)
    values, mask = torch.broadcast_tensors(values, mask)
    if values.shape[-1] == 0:
        dtype = torch.bool if op in ("all", "any") else torch.float64
        return torch.full(values.shape[:-1], identity, dtype=dtype, device=mask.device)
    fill = torch.tensor(identity, dtype=values.dtype, device=mask.device)
    return reduce(torch.where(mask, values, fill))


def _fold(f, xs):
    out = xs[0]
    for x in xs[1:]:
        out = f(torch.as_tensor(out, dtype=torch.float64), torch.as_tensor(x, dtype=torch.float64))
    return out


def _binary_float(f):
    return lambda a, b: f(torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64))


def _where(c, a, b):
    c = torch.as_tensor(c)
    a, b = torch.as_tensor(a, device=c.device), torch.as_tensor(b, device=c.device)
    if a.dtype != b.dtype:
        a, b = a.to(torch.float64), b.to(torch.float64)
    return torch.where(c, a, b)


TORCH_OPS = ArrayOps(
    unary={"neg": torch.neg, "not": torch.logical_not},
    binary={
        "add": _binary_float(torch.add), "sub": _binary_float(torch.sub), "mul": _binary_float(torch.mul),
        "div": _div, "pow": _pow,
        "lt": _binary_float(torch.lt), "le": _binary_float(torch.le), "gt": _binary_float(torch.gt),
        "ge": _binary_float(torch.ge),
        "eq": lambda a, b: torch.eq(torch.as_tensor(a), torch.as_tensor(b)),
        "ne": lambda a, b: torch.ne(torch.as_tensor(a), torch.as_tensor(b)),
        "and": torch.logical_and, "or": torch.logical_or,
    },
    call={"sqrt": _sqrt, "abs": torch.abs, "min": lambda *xs: _fold(torch.minimum, xs),
          "max": lambda *xs: _fold(torch.maximum, xs),
          "clip": lambda x, lo, hi: _fold(torch.minimum, [_fold(torch.maximum, [x, lo]), hi])},
    where=_where,
    reduce={op: functools.partial(_reduce, op) for op in REDUCTIONS},
    reshape=lambda x, shape: torch.reshape(x, shape),
    broadcast_to=lambda x, shape: torch.broadcast_to(torch.as_tensor(x), shape),
    constant=_t,
    logical_and=torch.logical_and,
    temporal="torch",
)


def compile_program(program: ir.Program, params: Mapping[str, float]) -> VectorizedEvaluator:
    return VectorizedEvaluator(program, params, TORCH_OPS, "backend `torch`")


def to_tensors(world: Mapping[str, object], device: str | torch.device | None = None) -> dict[str, torch.Tensor]:
    """A validated world as tensors: floats as float64, bools as bool, enums as int64."""
    out = {}
    for k, v in world.items():
        t = v if isinstance(v, torch.Tensor) else torch.as_tensor(v)
        if t.dtype.is_floating_point:
            t = t.to(torch.float64)
        out[k] = t.to(device) if device is not None else t
    return out


def evaluate(ev: VectorizedEvaluator, roots: list[ir.Node], world: Mapping[str, torch.Tensor],
             chunk_size: int = 1 << 14) -> torch.Tensor:
    """Evaluate `roots` on every state: float64 tensor (N, len(roots)), on the world's device."""
    n = world["obj.valid"].shape[0]
    parts = []
    for start, stop, timeline in chunks(ev, world, n, chunk_size):
        chunk = {k: v[start:stop] for k, v in world.items()}
        values = ev.evaluate(roots, chunk, stop - start, timeline)
        parts.append(torch.stack([torch.as_tensor(v, dtype=torch.float64) for v in values], dim=-1))
    return torch.cat(parts, dim=0) if parts else torch.zeros((0, len(roots)), dtype=torch.float64)
