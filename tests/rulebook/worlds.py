"""Hypothesis strategies for random worlds and parameters of any rule program (shared by tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from rulebook import ir
from rulebook.api import resolve_params
from rulebook.errors import ParamError

FLOATS = st.floats(-30, 60, allow_nan=False, allow_infinity=False, width=32).map(float)


def _field(ty: ir.Type, shape: tuple[int, ...]):
    n = int(np.prod(shape)) if shape else 1
    if isinstance(ty, ir.BoolT):
        return st.lists(st.booleans(), min_size=n, max_size=n).map(lambda xs: np.array(xs, dtype=bool).reshape(shape))
    if isinstance(ty, ir.EnumT):
        k = len(ty.members)
        return st.lists(st.integers(0, k - 1), min_size=n, max_size=n).map(
            lambda xs: np.array(xs, dtype=np.int64).reshape(shape))
    # a mix of "interesting" values (0, boundaries) and arbitrary ones
    value = st.one_of(FLOATS, st.sampled_from([0.0, 1.0, -1.0, 0.5, 3.0, 10.0]))
    return st.lists(value, min_size=n, max_size=n).map(lambda xs: np.array(xs, dtype=np.float64).reshape(shape))


@st.composite
def worlds(draw, program: ir.Program, max_states: int = 4, max_objects: int = 3):
    n = draw(st.integers(1, max_states))
    m = draw(st.integers(0, max_objects))
    world = {f"ego.{f.name}": draw(_field(f.ty, (n,))) for f in program.ego}
    world.update({f"obj.{f.name}": draw(_field(f.ty, (n, m))) for f in program.objects})
    world["obj.valid"] = draw(_field(ir.BoolT(), (n, m)))
    return world


@st.composite
def params(draw, program: ir.Program):
    """Parameter values near the defaults that satisfy every constraint."""
    values = {}
    for p in program.params:
        scale = draw(st.sampled_from([0.25, 0.5, 1.0, 1.0, 1.5, 3.0]))
        values[p.name] = p.default * scale if p.default != 0 else draw(st.sampled_from([0.0, 0.1, 1.0]))
    try:
        return resolve_params(program, values)
    except ParamError:
        return resolve_params(program, {})
