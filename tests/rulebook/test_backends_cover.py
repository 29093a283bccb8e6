"""Every array backend's table covers every IR op (autodidax-style)."""

from __future__ import annotations

import pytest

from rulebook import ir
from rulebook.backends import reference, z3_backend
from rulebook.backends.numpy_backend import NUMPY_OPS
from rulebook.backends.torch_backend import TORCH_OPS


@pytest.mark.parametrize("ops", [NUMPY_OPS, TORCH_OPS], ids=["numpy", "torch"])
def test_array_tables_cover_every_op(ops):
    assert set(ops.unary) == set(ir.UNARY_OPS)
    assert set(ops.binary) == set(ir.BINARY_OPS)
    assert set(ops.call) == set(ir.CALL_OPS)


def test_reference_and_z3_cover_every_op():
    assert set(reference.UNARY) == set(ir.UNARY_OPS)
    assert set(reference.BINARY) | {"and", "or"} == set(ir.BINARY_OPS)
    assert set(reference.CALL) == set(ir.CALL_OPS)
    assert set(reference.AGGREGATE) == set(ir.AGGREGATE_OPS)
    assert set(z3_backend.BINARY) | {"div", "pow"} == set(ir.BINARY_OPS)
    assert set(z3_backend.CALLS) == set(ir.CALL_OPS)
