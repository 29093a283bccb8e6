"""Validation of worlds: the dict of arrays that every array backend consumes.

A world holds one array per schema field: `ego.<field>` of shape (N,), `obj.<field>` of shape (N, M),
and `obj.valid` (N, M) bool, the presence mask (padded slots are False and may hold anything).
Every problem is a `WorldError` that names the field. A float field holds values in the unit its
declaration names (`v: float km/h` holds km/h); `validate_world` converts them to SI, the one unit
system every backend computes in.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.errors import WorldError, did_you_mean


def required_fields(program: ir.Program) -> dict[str, ir.Type]:
    fields: dict[str, ir.Type] = {f"ego.{f.name}": f.ty for f in program.ego}
    fields.update({f"obj.{f.name}": f.ty for f in program.objects})
    fields["obj.valid"] = ir.BoolT()
    return fields


def field_scales(program: ir.Program) -> dict[str, float]:
    """World key -> the SI value of one declared unit, for the fields whose unit is not SI."""
    scales = {f"ego.{f.name}": f.scale for f in program.ego if f.scale != 1.0}
    scales.update({f"obj.{f.name}": f.scale for f in program.objects if f.scale != 1.0})
    return scales


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def validate_world(program: ir.Program, world: Mapping[str, Any], needed: set[str] | None = None,
                   check_finite: bool = True) -> dict:
    """Check and normalise a world; returns a new dict (numpy arrays, or tensors if given tensors).

    `needed` restricts the check to the fields some computation reads (a controller does not read
    `ego.a`); None means every field of the schema. `check_finite=False` leaves the NaN/inf check to
    the caller (the numpy backend does it chunk by chunk, while the data is in cache).
    """
    if not isinstance(world, Mapping):
        raise WorldError(f"a world is a dict of arrays, got {type(world).__name__}")
    schema = required_fields(program)
    for key in world:
        if key.startswith("time.") and key not in TIME_FIELDS:
            raise WorldError(f"world field `{key}` is not a time field{did_you_mean(key, TIME_FIELDS)} "
                             f"(the time axis is {', '.join(f'`{k}`' for k in TIME_FIELDS)})")
        if key == "obj.id" and key not in schema:
            continue  # the objects' identities, read by temporal operators (checked below)
        if (key.startswith("ego.") or key.startswith("obj.")) and key not in schema:
            raise WorldError(f"world field `{key}` is not in the schema{did_you_mean(key, schema)}")
    wanted = {k: t for k, t in schema.items() if needed is None or k in needed or k == "obj.valid"}
    missing = [k for k in wanted if k not in world]
    if missing:
        raise WorldError(f"world is missing field(s): {', '.join(f'`{k}`' for k in missing)}")
    out: dict[str, Any] = {}
    valid = world["obj.valid"]
    use_torch = _is_torch(valid)
    if use_torch:
        import torch

        valid = torch.as_tensor(valid)
        if valid.dtype != torch.bool:
            raise WorldError(f"`obj.valid` must be bool, got {valid.dtype}")
    else:
        valid = np.asarray(valid)
        if valid.dtype != np.bool_:
            raise WorldError(f"`obj.valid` must be bool, got {valid.dtype}")
    if valid.ndim != 2:
        raise WorldError(f"`obj.valid` must have shape (N, M), got {tuple(valid.shape)}")
    n, m = valid.shape
    out["obj.valid"] = valid
    scales = field_scales(program)
    for key, ty in wanted.items():
        if key == "obj.valid":
            continue
        out[key] = _check_field(key, ty, world[key], (n,) if key.startswith("ego.") else (n, m), valid,
                                use_torch, check_finite)
        if key in scales:  # declared unit -> SI (a new array: the caller's stays as it was)
            out[key] = out[key] * scales[key]
    _time_axis(world, out, n, m, use_torch)
    return out


TIME_FIELDS = ("time.t", "time.episode")


def _time_axis(world: Mapping[str, Any], out: dict, n: int, m: int, use_torch: bool) -> None:
    """Copy and check the time axis (`time.t`, `time.episode`: temporal/timeline.py's layout, errors
    naming the field and the first bad row) and the objects' `obj.id` (N, M) ints, where the world has them."""
    if any(k in world for k in TIME_FIELDS):
        from rulebook.temporal.timeline import timeline_of

        timeline_of(world, n)
        for key in TIME_FIELDS:
            if key in world:
                out[key] = world[key]
    if "obj.id" in world and "obj.id" not in out:
        ids = world["obj.id"]
        if use_torch:
            import torch

            ids = torch.as_tensor(ids, device=out["obj.valid"].device)
            integral = not ids.dtype.is_floating_point and ids.dtype != torch.bool
        else:
            ids = np.asarray(ids)
            integral = ids.dtype.kind in "iu"
        if tuple(ids.shape) != (n, m):
            raise WorldError(f"`obj.id` must have shape {(n, m)}, got {tuple(ids.shape)}")
        if not integral:
            raise WorldError(f"`obj.id` must hold ints (one id per object), got {ids.dtype}")
        out["obj.id"] = ids


def _check_field(key: str, ty: ir.Type, value: Any, shape: tuple[int, ...], valid: Any, use_torch: bool,
                 check_finite: bool = True) -> Any:
    if use_torch:
        import torch

        arr: Any = torch.as_tensor(value, device=valid.device)  # a tensor or an ndarray: both duck-typed below
    else:
        arr = np.asarray(value)
    if tuple(arr.shape) != shape:
        raise WorldError(f"`{key}` must have shape {shape}, got {tuple(arr.shape)}")
    kind = _kind(arr, use_torch)
    if isinstance(ty, ir.BoolT):
        if kind != "b":
            raise WorldError(f"`{key}` must be bool, got {arr.dtype}")
        return arr
    if isinstance(ty, ir.EnumT):
        if kind == "U":
            codes = np.full(arr.shape, -1, dtype=np.int64)
            for i, member in enumerate(ty.members):
                codes[arr == member] = i
            arr = codes
            kind = "i"
        if kind not in ("i", "u"):
            raise WorldError(f"`{key}` must hold enum codes (ints) or member names, got {arr.dtype}")
        bad = (arr < 0) | (arr >= len(ty.members))
        if key.startswith("obj."):
            bad = bad & valid
        if bool(bad.any()):
            raise WorldError(f"`{key}` holds values outside {ty.members}")
        return arr
    if kind not in ("f", "i", "u"):
        raise WorldError(f"`{key}` must be numbers, got {arr.dtype}")
    if use_torch:
        import torch

        arr = arr.to(torch.float64)
        bad = ~torch.isfinite(arr)
        if key.startswith("obj."):
            bad = bad & valid
        if bool(bad.any()):
            where = tuple(int(i) for i in bad.nonzero()[0].tolist())
            raise WorldError(f"`{key}` holds NaN or inf (first at index {where})")
        return arr
    arr = arr.astype(np.float64, copy=False)
    if check_finite:
        check_finite_fields({key: arr, "obj.valid": valid}, (key,))
    return arr


def check_finite_fields(world: Mapping[str, np.ndarray], keys: Iterable[str]) -> None:
    """WorldError naming the first of `keys` that holds NaN or inf at a state (an ego field) or in a
    valid slot (an object field: padded slots may hold anything), and the index of its first bad value.
    One pass per field when every value is finite (a finite sum)."""
    for key in keys:
        arr = world[key]
        if np.isfinite(arr.sum()):
            continue
        bad = ~np.isfinite(arr)
        if key.startswith("obj."):
            bad = bad & world["obj.valid"]
        if bool(bad.any()):
            where = tuple(int(i) for i in np.argwhere(bad)[0].tolist())
            raise WorldError(f"`{key}` holds NaN or inf (first at index {where})")


def _kind(arr: Any, use_torch: bool) -> str:
    if not use_torch:
        return arr.dtype.kind
    import torch

    if arr.dtype == torch.bool:
        return "b"
    if arr.dtype.is_floating_point:
        return "f"
    return "i"
