"""Strict JSON for every report the toolkit writes (`score --json`, `check --json`, `check --save`):
finite floats as numbers, +-inf and NaN as the strings "inf", "-inf", "nan" (JSON has no such tokens,
and `json.dumps` would otherwise write them), numpy scalars as Python numbers."""

from __future__ import annotations

import json
from typing import Any


def json_number(x: float) -> float | str:
    """A float as strict JSON: finite values as numbers, +-inf and NaN as the strings "inf", "-inf", "nan"."""
    x = float(x)
    if x != x:
        return "nan"
    if x in (float("inf"), float("-inf")):
        return "inf" if x > 0 else "-inf"
    return x


def strict(value: object) -> object:
    """`value` with every float through json_number, recursively (dicts, lists, tuples, numpy scalars)."""
    if isinstance(value, dict):
        return {str(k): strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    if hasattr(value, "item"):  # a numpy scalar
        value = value.item()
    if isinstance(value, bool | int | str) or value is None:
        return value
    return json_number(value)  # type: ignore[arg-type]


def dumps(value: Any, **kwargs: Any) -> str:
    """json.dumps of strict(value); raises if anything non-strict is left."""
    return json.dumps(strict(value), allow_nan=False, **kwargs)
