"""The kernels of windows.py in torch: same signatures, same semantics, differentiable.

Gradients flow like torch.max's subgradient: a running max/min passes its gradient to the sample
that attains it (torch.cummax/cummin pick one index at ties; elementwise torch.maximum/minimum split
a tie evenly). Index bookkeeping (blocks, episode positions) is computed once in numpy and moved to
the values' device; the arithmetic on values is all torch. See windows.py for the algorithms and
the error bound of sums.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from rulebook.temporal.windows import episode_layout, reverse_offsets

_INF = float("inf")


def _t(index: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(index, device=like.device)


def _col(mask: torch.Tensor, ndim: int) -> torch.Tensor:
    return mask.reshape(mask.shape + (1,) * (ndim - 1))


def _accumulate(blocks: torch.Tensor, op: str) -> torch.Tensor:
    if op == "max":
        return torch.cummax(blocks, dim=1).values
    if op == "min":
        return torch.cummin(blocks, dim=1).values
    return torch.cumsum(blocks, dim=1)


def _combine(a: torch.Tensor, b: torch.Tensor, op: str) -> torch.Tensor:
    ops: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
        "max": torch.maximum, "min": torch.minimum, "sum": torch.add}
    return ops[op](a, b)


def _trailing(values: torch.Tensor, offsets: np.ndarray, w: int, op: str) -> torch.Tensor:
    n = values.shape[0]
    if n == 0 or w == 1:
        return values.clone()
    lengths, episode, position = episode_layout(offsets)
    w = min(w, int(lengths.max()))
    if w == 1:
        return values.clone()
    pad = {"max": -_INF, "min": _INF, "sum": 0.0}[op]
    blocks_per_episode = -(-lengths // w)
    base = (np.cumsum(blocks_per_episode) - blocks_per_episode) * w
    slot = base[episode] + position
    rest = tuple(values.shape[1:])
    padded = torch.full((int(blocks_per_episode.sum()) * w, *rest), pad, dtype=values.dtype, device=values.device)
    padded = padded.index_put((_t(slot, values),), values)
    blocks = padded.reshape(-1, w, *rest)
    prefix = _accumulate(blocks, op).reshape(-1, *rest)
    suffix = torch.flip(_accumulate(torch.flip(blocks, dims=[1]), op), dims=[1]).reshape(-1, *rest)
    two = (position >= w - 1) & (position % w != w - 1)
    start = np.where(two, slot - w + 1, slot)  # a valid index everywhere; used only where `two`
    joined = _combine(suffix[_t(start, values)], prefix[_t(slot, values)], op)
    return torch.where(_col(_t(two, values), values.ndim), joined, prefix[_t(slot, values)])


def _past_window(values, offsets, lo, hi, op):
    offsets = np.asarray(offsets, dtype=np.int64)
    if lo < 0 or (hi is not None and hi < lo):
        raise ValueError(f"window [{lo}, {hi}] must satisfy 0 <= lo <= hi")
    n = values.shape[0]
    identity = {"max": -_INF, "min": _INF, "sum": 0.0}[op]
    longest = int(np.diff(offsets).max()) if n else 1
    width = longest if hi is None else min(hi - lo + 1, longest)
    trailing = _trailing(values, offsets, width, op)
    if lo == 0:
        return trailing
    _, _, position = episode_layout(offsets)
    has = position >= lo
    source = np.where(has, np.arange(n) - lo, 0)
    fill = torch.full_like(values, identity)
    return torch.where(_col(_t(has, values), values.ndim), trailing[_t(source, values)], fill)


def _future_window(values, offsets, lo, hi, op):
    offsets = np.asarray(offsets, dtype=np.int64)
    flipped = torch.flip(values, dims=[0])
    return torch.flip(_past_window(flipped, reverse_offsets(offsets), lo, hi, op), dims=[0])


def _no_phase(phase) -> None:
    if phase is not None and np.any(np.asarray(phase) != 0):
        from rulebook.errors import BackendError

        raise BackendError("windows_torch: episodes that start inside a run (`phase`) are numpy-only (the monitor)")


def window_max(values, offsets, lo, hi, future=False, phase=None):
    _no_phase(phase)
    return (_future_window if future else _past_window)(values, offsets, lo, hi, "max")


def window_min(values, offsets, lo, hi, future=False, phase=None):
    _no_phase(phase)
    return (_future_window if future else _past_window)(values, offsets, lo, hi, "min")


def window_sum(values, offsets, lo, hi, future=False, phase=None):
    _no_phase(phase)
    return (_future_window if future else _past_window)(values, offsets, lo, hi, "sum")


def shift(values, offsets, k, fill):
    """out[i] = values[i-k] inside row i's episode, else fill (scalar, bool or a tensor like values)."""
    offsets = np.asarray(offsets, dtype=np.int64)
    n = values.shape[0]
    if not torch.is_tensor(fill):
        fill = torch.full_like(values, fill) if values.dtype != torch.bool else torch.full_like(values, bool(fill))
    if k == 0 or n == 0:
        return values.clone()
    lengths, episode, position = episode_layout(offsets)
    has = position >= k if k > 0 else position < lengths[episode] + k
    source = np.where(has, np.arange(n) - k, 0)
    fill = torch.broadcast_to(fill, values.shape)
    return torch.where(_col(_t(has, values), values.ndim), values[_t(source, values)], fill)


def unbounded_since(phi1, phi2, offsets):
    offsets = np.asarray(offsets, dtype=np.int64)
    a, b = phi1, phi2
    if a.shape[0] == 0:
        return b
    _, _, position = episode_layout(offsets)
    longest = int(np.diff(offsets).max())
    s = 1
    while s < longest:
        inner = _col(_t(position >= s, a), a.ndim)
        a_prev = torch.cat([torch.full((s, *a.shape[1:]), _INF, dtype=a.dtype, device=a.device), a[:-s]])
        b_prev = torch.cat([torch.full((s, *b.shape[1:]), -_INF, dtype=b.dtype, device=b.device), b[:-s]])
        b = torch.where(inner, torch.maximum(b, torch.minimum(a, b_prev)), b)
        a = torch.where(inner, torch.minimum(a, a_prev), a)
        s *= 2
    return b


def since(phi1, phi2, offsets, lo, hi):
    offsets = np.asarray(offsets, dtype=np.int64)
    core = unbounded_since(phi1, phi2, offsets)
    if hi is not None:
        core = torch.minimum(core, window_max(phi2, offsets, 0, hi - lo))
    if lo == 0:
        return core
    held = window_min(phi1, offsets, 0, lo - 1)
    return torch.minimum(held, shift(core, offsets, lo, -_INF))


def until(phi1, phi2, offsets, lo, hi):
    offsets = np.asarray(offsets, dtype=np.int64)
    flip = lambda x: torch.flip(x, dims=[0])  # noqa: E731
    return flip(since(flip(phi1), flip(phi2), reverse_offsets(offsets), lo, hi))


# pointwise ops the evaluator in stl.py needs
def where(mask, a, b):
    a = a if torch.is_tensor(a) else torch.tensor(a, dtype=torch.float64, device=mask.device)
    b = b if torch.is_tensor(b) else torch.tensor(b, dtype=torch.float64, device=mask.device)
    return torch.where(mask, a, b)


minimum = torch.minimum
maximum = torch.maximum


def full(shape, value, like=None):
    device = None if like is None else like.device
    return torch.full(shape, float(value), dtype=torch.float64, device=device)


def full_like(x, value):
    return torch.full_like(x, float(value), dtype=torch.float64)


def broadcast(a, b):
    return torch.broadcast_tensors(a, b)
