"""Vectorized temporal kernels (numpy) over a batch of ragged episodes: the engine under stl.py.

Every kernel takes `values` of shape (N, *rest) (rest = objects, ...), the episodes' `offsets` (E+1,)
from timeline.py, and window offsets in samples. Window [lo, hi] of a *past* kernel at row i covers
rows i-hi .. i-lo, of a *future* kernel rows i+lo .. i+hi, always clipped to row i's episode (a window
never reads another realization). A window with no row in the episode gives the operator's identity:
-inf for max, +inf for min, 0 for sum. `hi=None` means unbounded (back to the episode's start).

Cost: no Python loop over rows, episodes or window offsets. Running max/min is van Herk / Gil-Werman
(prefix and suffix maxima in blocks of the window length, aligned at each episode's start -- or at
run positions given by `phase`, for the monitor's run suffixes: three passes, whatever the window);
sums are block-local prefix sums (same layout); `since`/`until` reduce to running windows plus one
unbounded since, a segmented scan of log2(longest episode) passes.
Future windows use the same blocks (suffix of one block, prefix of the next); `until` is `since` on
the time-reversed batch (max/min only select, so reversal changes no bit).

Sums: every output is the sum of at most two block-local running sums of at most w = hi-lo+1 terms
(float64, sequential), so |computed - exact| <= gamma_w * sum(|v_j| over the window), with
gamma_w = w*u/(1-w*u), u = 2**-53 -- independent of the episode's length and of the row's position
(a global cumsum difference would instead lose precision with the size of the running total).
"""

from __future__ import annotations

import numpy as np

_INF = np.inf


def episode_layout(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lengths (E,), episode of each row (N,), position in episode (N,))."""
    lengths = np.diff(offsets)
    episode = np.repeat(np.arange(len(lengths)), lengths)
    position = np.arange(int(offsets[-1])) - offsets[:-1][episode]
    return lengths, episode, position


def reverse_offsets(offsets: np.ndarray) -> np.ndarray:
    return (offsets[-1] - offsets[::-1]).astype(np.int64)


def _blocks(values: np.ndarray, offsets: np.ndarray, w: int, pad: float, phase: np.ndarray):
    """Scatter each episode into blocks of w rows whose boundaries sit at run positions that are
    multiples of w (position + phase); (blocks (B, w, *rest), slot (N,), q = run position (N,),
    blocks of each row's episode (N,))."""
    lengths, episode, position = episode_layout(offsets)
    lead = phase % w  # identity pads before the episode's first row, so blocks align with the run
    blocks_per_episode = -(-(lengths + lead) // w)
    base = (np.cumsum(blocks_per_episode) - blocks_per_episode) * w
    slot = base[episode] + lead[episode] + position  # each row's place in the padded, blocked layout
    rest = values.shape[1:]
    padded = np.full((int(blocks_per_episode.sum()) * w, *rest), pad, dtype=values.dtype)
    padded[slot] = values
    return padded.reshape(-1, w, *rest), slot, lead[episode] + position, blocks_per_episode[episode]


def _running(values: np.ndarray, offsets: np.ndarray, w: int, op: str, future: bool,
             phase: np.ndarray | None) -> np.ndarray:
    """Past: out[k] = op over rows k-w+1 .. k; future: rows k .. k+w-1; clipped to k's episode.

    van Herk / Gil-Werman: with blocks of w rows, a window of w rows is a suffix of one block and a
    prefix of the next (or exactly one block), so out = suffix (+) prefix, whatever w is.
    """
    n = values.shape[0]
    if n == 0 or w == 1:
        return values.copy()
    if phase is None:
        # a window longer than every episode reaches each episode's start (or end) from every row, so
        # clipping it changes no value and bounds the padding by the longest episode
        w = min(w, int(np.diff(offsets).max()))
        phase = np.zeros(len(offsets) - 1, dtype=np.int64)
        if w == 1:
            return values.copy()
    ufunc = {"max": np.maximum, "min": np.minimum, "sum": np.add}[op]
    pad = {"max": -_INF, "min": _INF, "sum": 0.0}[op]
    blocks, slot, q, n_blocks = _blocks(values, offsets, w, pad, np.asarray(phase, dtype=np.int64))
    rest = values.shape[1:]
    prefix = ufunc.accumulate(blocks, axis=1).reshape(-1, *rest)
    suffix = ufunc.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].reshape(-1, *rest)
    if future:
        out = suffix[slot]
        # [k, k+w-1] ends in the next block unless k starts its block; past the last block: pads only
        two = (q % w != 0) & (q // w + 1 < n_blocks)
        out[two] = ufunc(suffix[slot[two]], prefix[slot[two] + w - 1])
    else:
        out = prefix[slot]
        # [k-w+1, k] starts in the previous block unless k ends its block; before the first: pads only
        two = (q >= w - 1) & (q % w != w - 1)
        out[two] = ufunc(suffix[slot[two] - w + 1], prefix[slot[two]])
    return out


def _window(values, offsets, lo: int, hi: int | None, op: str, future: bool, phase=None) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    if lo < 0 or (hi is not None and hi < lo):
        raise ValueError(f"window [{lo}, {hi}] must satisfy 0 <= lo <= hi")
    n = values.shape[0]
    if n == 0:
        return values.copy()
    identity = {"max": -_INF, "min": _INF, "sum": 0.0}[op]
    lengths, episode, position = episode_layout(offsets)
    longest = int(lengths.max())
    width = longest if hi is None else hi - lo + 1  # _running clips it to the longest episode offline
    running = _running(values, offsets, width, op, future, phase)
    if lo == 0:
        return running
    out = np.full_like(values, identity)
    # the window of row i is the running window of row i-lo (past) or i+lo (future), if in the episode
    has = position + lo < lengths[episode] if future else position >= lo
    rows = np.flatnonzero(has)
    out[rows] = running[rows + lo if future else rows - lo]
    return out


def window_max(values, offsets, lo: int, hi: int | None, future: bool = False, phase=None) -> np.ndarray:
    """max over the past rows i-hi..i-lo (or future rows i+lo..i+hi) in row i's episode; -inf if none.

    `phase` (E,) is the run position of each episode's first row (the online monitor evaluates a
    suffix of a run); blocks align with run positions, so a sum is rounded the same way online and
    offline. None: every episode starts its run.
    """
    return _window(values, offsets, lo, hi, "max", future, phase)


def window_min(values, offsets, lo: int, hi: int | None, future: bool = False, phase=None) -> np.ndarray:
    """min over the window (see window_max); +inf if the window holds no row."""
    return _window(values, offsets, lo, hi, "min", future, phase)


def window_sum(values, offsets, lo: int, hi: int | None, future: bool = False, phase=None) -> np.ndarray:
    """sum over the window (see window_max); 0 if the window holds no row. Error bound: module docstring."""
    return _window(values, offsets, lo, hi, "sum", future, phase)


def shift(values, offsets, k: int, fill) -> np.ndarray:
    """out[i] = values[i-k] (k > 0: the k-th previous row; k < 0: the |k|-th next row) in row i's episode,
    else `fill` (a scalar, or an array shaped like values whose row i is taken)."""
    values = np.asarray(values)
    offsets = np.asarray(offsets, dtype=np.int64)
    out = np.array(np.broadcast_to(np.asarray(fill, dtype=np.result_type(values, np.asarray(fill))),
                                   values.shape))
    if k == 0:
        return values.copy()
    lengths, episode, position = episode_layout(offsets)
    has = position >= k if k > 0 else position < lengths[episode] + k
    rows = np.flatnonzero(has)
    out[rows] = values[rows - k]
    return out


def unbounded_since(phi1, phi2, offsets) -> np.ndarray:
    """y[i] = max over rows j <= i of the episode of min(phi2[j], min(phi1[j+1..i])), i.e. the scan
    y[i] = max(phi2[i], min(phi1[i], y[i-1])), y[start-1] = -inf.

    Each step is the clamp f_i(y) = max(B_i, min(A_i, y)); clamps compose into clamps
    (g o f: A = min(A_f, A_g), B = max(B_g, min(A_g, B_f))), so a Hillis-Steele scan does it in
    ceil(log2(longest episode)) vectorized passes; y[i] = B_i of the composed clamp.
    """
    a = np.asarray(phi1, dtype=np.float64).copy()
    b = np.asarray(phi2, dtype=np.float64).copy()
    offsets = np.asarray(offsets, dtype=np.int64)
    if a.shape[0] == 0:
        return b
    _, _, position = episode_layout(offsets)
    longest = int(np.diff(offsets).max())
    tail = (slice(None),) + (None,) * (a.ndim - 1)
    s = 1
    while s < longest:
        inner = position[tail] >= s  # the earlier clamp (covering rows up to i-s) is in the episode
        a_prev = np.concatenate([np.full((s, *a.shape[1:]), _INF), a[:-s]])
        b_prev = np.concatenate([np.full((s, *b.shape[1:]), -_INF), b[:-s]])
        b = np.where(inner, np.maximum(b, np.minimum(a, b_prev)), b)
        a = np.where(inner, np.minimum(a, a_prev), a)
        s *= 2
    return b


def since(phi1, phi2, offsets, lo: int, hi: int | None) -> np.ndarray:
    """(phi1 S[lo,hi] phi2)[i] = max over d in [lo, hi] (row i-d in the episode) of
    min(phi2[i-d], min(phi1[i-d+1 .. i])); -inf if no such d.

    = min(min phi1 over rows i-lo+1..i, shift_lo(min(once[0, hi-lo] phi2, phi1 S phi2))): the bounded
    since at i-lo equals the unbounded one capped by `once` (an identity of max/min lattice
    expressions, exact in floating point because max and min only select).
    """
    phi1 = np.asarray(phi1, dtype=np.float64)
    phi2 = np.asarray(phi2, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    core = unbounded_since(phi1, phi2, offsets)
    if hi is not None:
        core = np.minimum(core, window_max(phi2, offsets, 0, hi - lo))
    if lo == 0:
        return core
    held = window_min(phi1, offsets, 0, lo - 1)
    return np.minimum(held, shift(core, offsets, lo, -_INF))


def until(phi1, phi2, offsets, lo: int, hi: int | None) -> np.ndarray:
    """(phi1 U[lo,hi] phi2)[i] = max over d in [lo, hi] (row i+d in the episode) of
    min(phi2[i+d], min(phi1[i .. i+d-1])); -inf if no such d. The since of the time-reversed batch."""
    phi1 = np.asarray(phi1, dtype=np.float64)
    phi2 = np.asarray(phi2, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    return since(phi1[::-1], phi2[::-1], reverse_offsets(offsets), lo, hi)[::-1]
