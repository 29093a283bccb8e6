"""Objects through time: follow each object by `obj.id` across the states of a realization.

A world's object slots (N, M) need not be stable: slot 2 may hold car 17 at one state and car 4 at
the next. Temporal operators must follow an object, not a slot, so `track_objects` re-indexes every
`obj.<field>` into columns (N, K) where column k of episode e is one object id through the whole
episode (K = the most distinct ids any episode has). `valid` (N, K) says where that object is
present; where it is absent, stl.py skips the sample (every window, prev and next reads only the
samples where the object is present; a window with none gives the operator's identity, `prev` the
first-state value). `to_slots` maps per-column results back onto the world's slots.

`evaluate_on_world` is the world-level entry: timeline + tracking + stl.robustness/satisfied, with
the error naming `obj.id` where a temporal operator reads object fields of a world without ids.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rulebook.errors import WorldError
from rulebook.temporal import stl
from rulebook.temporal.timeline import Timeline, timeline_of


@dataclass(frozen=True, eq=False)
class TrackedObjects:
    """Object fields re-indexed by id (see the module docstring)."""

    fields: dict[str, np.ndarray]  # `obj.<f>` -> (N, K)
    valid: np.ndarray  # (N, K) bool: the column's object is present at the state
    ids: np.ndarray  # (E, K) int: the id each column follows in each episode (-1: unused column)
    column: np.ndarray  # (N, M) int: the column of each world slot (-1 for an invalid slot)

    def to_slots(self, values: np.ndarray) -> np.ndarray:
        """(N, K) per-column values -> (N, M) per world slot (invalid slots get 0)."""
        values = np.asarray(values)
        n, m = self.column.shape
        rows = np.broadcast_to(np.arange(n)[:, None], (n, m))
        out = np.zeros((n, m), dtype=values.dtype)
        ok = self.column >= 0
        out[ok] = np.broadcast_to(values, (n, self.valid.shape[1]))[rows[ok], self.column[ok]]
        return out


def track_objects(world: Mapping[str, Any], timeline: Timeline, fields: list[str] | None = None) -> TrackedObjects:
    """Re-index `obj.*` fields by `obj.id` within each episode; errors name `obj.id` / `obj.valid`."""
    if "obj.id" not in world:
        raise WorldError("following objects through time needs `obj.id` (N, M): the world has no `obj.id`")
    if "obj.valid" not in world:
        raise WorldError("following objects through time needs `obj.valid` (N, M) beside `obj.id`")
    ids = np.asarray(world["obj.id"])
    valid = np.asarray(world["obj.valid"])
    n = timeline.n_states
    if ids.ndim != 2 or ids.shape[0] != n:
        raise WorldError(f"`obj.id` must have shape ({n}, M), got {tuple(ids.shape)}")
    if ids.dtype.kind not in "iu":
        raise WorldError(f"`obj.id` must hold ints, got {ids.dtype}")
    if valid.shape != ids.shape or valid.dtype != np.bool_:
        raise WorldError(f"`obj.valid` must be bool of shape {ids.shape} like `obj.id`")
    m = ids.shape[1]
    rows, slots = np.nonzero(valid)
    present_ids = ids[rows, slots].astype(np.int64)
    # one object per id per state
    order = np.lexsort((present_ids, rows))
    same = (rows[order][1:] == rows[order][:-1]) & (present_ids[order][1:] == present_ids[order][:-1])
    if same.any():
        k = order[1:][same][0]
        raise WorldError(f"`obj.id` holds id {present_ids[k]} twice at row {rows[k]} (slots of one state must "
                         f"hold distinct objects)")
    episode = timeline.episode_of_row()[rows]
    order = np.lexsort((present_ids, episode))
    ep_sorted, id_sorted = episode[order], present_ids[order]
    new_group = np.ones(len(order), dtype=bool)
    new_group[1:] = (ep_sorted[1:] != ep_sorted[:-1]) | (id_sorted[1:] != id_sorted[:-1])
    group = np.cumsum(new_group) - 1  # (episode, id) pair index, sorted
    first_group_of_episode = np.full(timeline.n_episodes, -1, dtype=np.int64)
    starts = np.flatnonzero(new_group)
    first_in_episode = np.ones(len(starts), dtype=bool)
    first_in_episode[1:] = ep_sorted[starts][1:] != ep_sorted[starts][:-1]
    first_group_of_episode[ep_sorted[starts][first_in_episode]] = group[starts][first_in_episode]
    col_sorted = group - first_group_of_episode[ep_sorted]
    columns = np.empty(len(order), dtype=np.int64)
    columns[order] = col_sorted
    k = int(columns.max()) + 1 if len(columns) else 0
    column = np.full((n, m), -1, dtype=np.int64)
    column[rows, slots] = columns
    tracked_valid = np.zeros((n, k), dtype=bool)
    tracked_valid[rows, columns] = True
    id_table = np.full((timeline.n_episodes, k), -1, dtype=np.int64)
    id_table[episode, columns] = present_ids
    names = fields
    if names is None:
        names = [f for f in world if f.startswith("obj.") and f not in ("obj.id", "obj.valid")]
    out = {}
    for name in names:
        value = np.asarray(world[name])
        if value.shape != ids.shape:
            raise WorldError(f"`{name}` must have shape {ids.shape} like `obj.id`, got {tuple(value.shape)}")
        tracked = np.zeros((n, k), dtype=value.dtype)
        tracked[rows, columns] = value[rows, slots]
        out[name] = tracked
    return TrackedObjects(out, tracked_valid, id_table, column)


def evaluate_on_world(phi: stl.Formula, world: Mapping[str, Any], semantics: str = "robustness",
                      dt: float | None = None) -> dict[str, Any]:
    """Evaluate a formula on a world dict (time fields, ego.*, obj.*): {"values": (N,) or (N, M) per
    world slot, "present": (N, M) or None, "timeline": Timeline}.

    A temporal formula that reads `obj.*` follows objects by `obj.id` (refused naming `obj.id` if the
    world has none); a formula of the current state alone reads the slots as they are. `dt`: see
    timeline.timeline_of.
    """
    evaluate = {"robustness": stl.robustness, "satisfied": stl.satisfied}.get(semantics)
    if evaluate is None:
        raise WorldError(f"semantics `{semantics}` is not one of robustness, satisfied")
    names = stl.signal_names(phi)
    n = _n_states(world, names)
    timeline = timeline_of(world, n, dt)
    object_fields = sorted(f for f in names if f.startswith("obj."))
    if not object_fields:
        return {"values": evaluate(phi, world, timeline), "present": None, "timeline": timeline}
    if not stl.is_temporal(phi):
        present = np.asarray(world["obj.valid"]) if "obj.valid" in world else None
        return {"values": evaluate(phi, world, timeline, present), "present": present, "timeline": timeline}
    if "obj.id" not in world:
        raise WorldError(f"a temporal operator reads {', '.join(f'`{f}`' for f in object_fields)}: following "
                         f"objects through time needs `obj.id` (N, M), which the world does not have")
    tracked = track_objects(world, timeline, object_fields)
    signals = {**{k: v for k, v in world.items() if k in names}, **tracked.fields}
    values = evaluate(phi, signals, timeline, tracked.valid)
    values = np.broadcast_to(values, tracked.valid.shape)
    return {"values": tracked.to_slots(values), "present": np.asarray(world["obj.valid"]), "timeline": timeline}


def _n_states(world: Mapping[str, Any], names: set[str]) -> int:
    for key in ("time.t", *sorted(names), "obj.valid"):
        if key in world:
            return int(np.shape(world[key])[0])
    raise WorldError("cannot tell the number of states: the world has none of the fields the formula reads")


class OnlineIdTracker:
    """The online counterpart of `track_objects`, for the monitor: each step maps the slots (R, M) of R
    parallel runs onto stable columns (R, K), one column per object id, vectorized across runs.

    A new id takes the lowest free column; a column is free when never used or when its object has been
    absent for `retention` steps (the monitor's buffer length), so a reused column never mixes two
    objects' samples inside the buffer. More than K objects within that memory is an error naming
    `max_objects`.
    """

    def __init__(self, n_runs: int, columns: int, retention: int):
        self.column_id = np.full((n_runs, columns), -1, dtype=np.int64)
        self.last_seen = np.full((n_runs, columns), -(2**62), dtype=np.int64)
        self.retention = int(retention)

    def assign(self, ids: Any, valid: Any, step: int) -> np.ndarray:
        """(R, M) ids and valid mask at this step -> (R, M) column of each slot (-1 where invalid)."""
        ids = np.asarray(ids)
        valid = np.asarray(valid, dtype=bool)
        r, k = self.column_id.shape
        if ids.ndim != 2 or ids.shape[0] != r or ids.dtype.kind not in "iu":
            raise WorldError(f"`obj.id` must be ints of shape ({r}, M) per step, got {ids.dtype} {tuple(ids.shape)}")
        if valid.shape != ids.shape:
            raise WorldError(f"`obj.valid` must have the shape of `obj.id` {ids.shape}, got {valid.shape}")
        ids = ids.astype(np.int64)
        sentinel = np.iinfo(np.int64).min
        ordered = np.sort(np.where(valid, ids, sentinel), axis=1)
        dup = (ordered[:, 1:] == ordered[:, :-1]) & (ordered[:, 1:] != sentinel)
        if dup.any():
            run, j = (int(a) for a in np.argwhere(dup)[0])
            raise WorldError(f"`obj.id` holds id {ordered[run, j]} twice in run {run} at step {step}")
        match = (ids[:, :, None] == self.column_id[:, None, :]) & valid[:, :, None] & (self.column_id[:, None, :] >= 0)
        matched = match.any(axis=2)  # (R, M)
        column = np.where(matched, match.argmax(axis=2), -1)
        taken = match.any(axis=1)  # (R, K) columns whose object is here now
        free = ((self.column_id < 0) | (step - self.last_seen >= self.retention)) & ~taken
        new = valid & ~matched
        need = new.sum(axis=1)
        if (need > free.sum(axis=1)).any():
            run = int(np.flatnonzero(need > free.sum(axis=1))[0])
            raise WorldError(f"run {run} has more than max_objects = {k} objects within the monitor's memory "
                             f"at step {step} (raise max_objects)")
        rank = np.cumsum(new, axis=1) - 1  # the j-th new object of a run takes its j-th free column
        free_first = np.argsort(~free, axis=1, kind="stable")
        rows = np.broadcast_to(np.arange(r)[:, None], new.shape)
        column = np.where(new, free_first[rows, np.clip(rank, 0, k - 1)], column)
        runs, slots = np.nonzero(valid)
        self.column_id[runs, column[runs, slots]] = ids[runs, slots]
        self.last_seen[runs, column[runs, slots]] = step
        return column
