"""How well the perception stack tracked what mattered: gap errors, jumps, losses, detection timing.

Data flow: drive.DrivenEpisode (ground-truth realization, the controller's perceived realization,
the confirmed tracks) -> per-step series of the *critical object* (the nearest in-path true object)
-> `gap_errors`, `gap_jumps`, `lost_steps`, `detection_timing` -> benchmarks/closed_loop_table.py and
the tests. Everything is computed from the two realizations the loop records, slot arrays (N, M).

Definitions:
* g_t: the nearest in-path true gap; p_t: the nearest in-path perceived gap (inf when none);
  e_t = p_t - g_t. A step is *associated* when |e_t| <= `assoc` (3 m): the perceived nearest in-path
  object is the critical one.
* gap error: |e_t| over associated steps, binned by g_t;
* jump: |e_t - e_{t-1}| over consecutive associated steps whose critical object is the same one
  (|g_t - g_{t-1}| <= `same` m, no switch to another object);
* lost: a step with g_t <= `horizon` and no associated perceived object;
* timing: t_need = the first step at which the controller, fed the ground truth of that very state,
  brakes (its command < 0) because of an in-path object; t_track = the first step with an associated
  perceived in-path object (a confirmed track); late = t_track - t_need (s).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

ASSOC, SAME, HORIZON = 3.0, 3.0, 40.0


def nearest_in_path(world: Mapping[str, np.ndarray]) -> np.ndarray:
    """(N,) nearest obj.d among valid in-path objects (inf when none)."""
    mask = np.asarray(world["obj.in_path"], bool) & np.asarray(world["obj.valid"], bool)
    return np.where(mask, world["obj.d"], np.inf).min(axis=1)


def series(truth: Mapping[str, np.ndarray], perceived: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(g (N,), e (N,)): the critical object's true gap and the perceived error (nan where none)."""
    g, p = nearest_in_path(truth), nearest_in_path(perceived)
    with np.errstate(invalid="ignore"):
        e = np.where(np.isfinite(g) & np.isfinite(p), p - g, np.nan)
    return g, e


def gap_errors(truth, perceived, assoc: float = ASSOC) -> tuple[np.ndarray, np.ndarray]:
    """(true gap, |error|) at associated steps."""
    g, e = series(truth, perceived)
    ok = np.isfinite(e) & (np.abs(np.nan_to_num(e, nan=np.inf)) <= assoc)
    return g[ok], np.abs(e[ok])


def jump_steps(truth, perceived, assoc: float = ASSOC, same: float = SAME) -> tuple[np.ndarray, np.ndarray]:
    """(steps t, |e_t - e_{t-1}|) for every consecutive associated pair of steps of the same critical object."""
    g, e = series(truth, perceived)
    ok = np.isfinite(e) & (np.abs(np.nan_to_num(e, nan=np.inf)) <= assoc)
    pair = ok[1:] & ok[:-1] & (np.abs(np.diff(np.where(np.isfinite(g), g, 0.0))) <= same)
    return np.flatnonzero(pair) + 1, np.abs(np.diff(np.nan_to_num(e)))[pair]


def gap_jumps(truth, perceived, assoc: float = ASSOC, same: float = SAME) -> np.ndarray:
    """|e_t - e_{t-1}| over consecutive associated steps of the same critical object."""
    return jump_steps(truth, perceived, assoc, same)[1]


def lost_steps(truth, perceived, assoc: float = ASSOC, horizon: float = HORIZON) -> int:
    """Steps with a critical object within `horizon` m and no associated perceived object."""
    g, e = series(truth, perceived)
    ok = np.isfinite(e) & (np.abs(np.nan_to_num(e, nan=np.inf)) <= assoc)
    return int(((g <= horizon) & ~ok).sum())


def detection_timing(book, truth, perceived, dt: float, assoc: float = ASSOC) -> tuple[float, float]:
    """(t_need, t_track) in seconds (nan when the event never happens): module docstring."""
    commands = np.asarray(book.control(truth), dtype=np.float64)
    g, e = series(truth, perceived)
    need = np.flatnonzero((commands < 0) & np.isfinite(g))
    seen = np.flatnonzero(np.isfinite(e) & (np.abs(np.nan_to_num(e, nan=np.inf)) <= assoc))
    t_need = float(need[0] * dt) if len(need) else float("nan")
    t_track = float(seen[0] * dt) if len(seen) else float("nan")
    return t_need, t_track
