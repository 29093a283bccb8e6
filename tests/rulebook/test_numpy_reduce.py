"""The numpy backend's fast masked reductions equal the plain `where` + reduce they replace, including
on the values that force the fallback (a masked-out inf or NaN) and on broadcast shapes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rulebook.backends.numpy_backend import _reduce, _reduce_with_where
from tests.profiles import examples

# evaluate() silences floating-point warnings around these calls; inf * 0 is expected here too
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

SPECIAL = st.sampled_from([0.0, -0.0, 1.5, -2.0, 1e300, -1e300, np.inf, -np.inf, np.nan])
FLOATS = st.one_of(st.floats(-1e6, 1e6), SPECIAL)


def same(a, b) -> bool:
    return a.shape == b.shape and np.allclose(a, b, rtol=1e-12, atol=0, equal_nan=True)


def same_sum(a, b, values, mask) -> bool:
    """Equal up to the order of summation: the two forms add the same members in different orders, so
    finite results may differ by the rounding bound m * eps * sum|x| (1e300 - 1e300 + 1 is 0 or 1)."""
    bound = mask.shape[-1] * np.finfo(np.float64).eps * np.where(mask, np.abs(values), 0).sum(-1)
    finite = np.isfinite(a) & np.isfinite(b)
    return (a.shape == b.shape and bool(np.all(np.abs(a - b)[finite] <= bound[finite]))
            and np.array_equal(a[~finite], b[~finite], equal_nan=True))


@settings(max_examples=examples(4), deadline=None)
@given(data=st.data(), n=st.integers(1, 6), m=st.integers(0, 9), op=st.sampled_from(["sum", "min", "max"]))
def test_float_reductions_match_where_form(data, n, m, op):
    values = data.draw(arrays(np.float64, (n, m), elements=FLOATS))
    mask = data.draw(arrays(np.bool_, (n, m)))
    fast, plain = _reduce(op, values, mask), _reduce_with_where(op, values, mask)
    assert same_sum(fast, plain, values, mask) if op == "sum" else same(fast, plain)


@settings(max_examples=examples(2), deadline=None)
@given(data=st.data(), n=st.integers(1, 6), m=st.integers(0, 9), op=st.sampled_from(["all", "any", "count"]))
def test_bool_reductions_match_where_form(data, n, m, op):
    values = data.draw(arrays(np.bool_, (n, m)))
    mask = data.draw(arrays(np.bool_, (n, m)))
    assert same(_reduce(op, values, mask).astype(np.float64), _reduce_with_where(op, values, mask).astype(np.float64))
    assert same(_reduce(op, mask, mask).astype(np.float64), _reduce_with_where(op, mask, mask).astype(np.float64))


def test_broadcast_values_and_nested_axes():
    rng = np.random.default_rng(0)
    mask = rng.random((5, 1, 4)) < 0.5  # an aggregate over the inner object axis
    per_state = rng.normal(size=(5, 1, 1))  # a body that depends on the state only
    nested = rng.normal(size=(5, 3, 4))  # a body that depends on both object axes
    for op in ("sum", "min", "max"):
        for values in (per_state, nested, np.float64(2.5)):
            assert same(_reduce(op, values, mask), _reduce_with_where(op, values, mask))


def test_masked_out_infinity_takes_the_exact_path():
    values = np.array([[np.inf, 1.0], [-np.inf, 2.0]])
    mask = np.array([[False, True], [False, True]])
    assert _reduce("sum", values, mask).tolist() == [1.0, 2.0]  # inf * 0 would give NaN
    assert _reduce("max", values, mask).tolist() == [1.0, 2.0]
    assert _reduce("min", values, mask).tolist() == [1.0, 2.0]
    assert _reduce("min", values, np.zeros_like(mask)).tolist() == [np.inf, np.inf]


def test_masked_min_and_max_keep_the_sign_of_a_zero():
    """A member's value goes through the branch-free reduction bit for bit: -0.0 stays -0.0 (adding a
    +0.0 penalty made it +0.0, so 1 / min(...) was +inf in numpy and -inf in the reference)."""
    import rulebook

    book = rulebook.loads("world { ego { x: float 1 } object { f: float 1 } }\nrule r = 0\n"
                          "controller u = (1 / min(o.f for o in objects)) * 1 [m/s^2]\n"
                          "controller w = (1 / max(o.f for o in objects)) * 1 [m/s^2]\nrulebook { r }\n",
                          verify=False)
    world = {"ego.x": np.zeros(3), "obj.f": np.array([[-0.0, 5.0], [0.0, 3.0], [2.0, -1.0]]),
             "obj.valid": np.array([[True, False], [True, False], [False, True]])}
    for controller in ("u", "w"):
        expected = book.control(world, controller, backend="reference")
        np.testing.assert_array_equal(expected, [-np.inf, np.inf, -1.0])
        np.testing.assert_array_equal(book.control(world, controller, backend="numpy"), expected)


def _fold_one_column_at_a_time(f, x):
    out = np.array(x[..., 0], copy=True)
    for k in range(1, x.shape[-1]):
        f(out, x[..., k], out=out)
    return out


@settings(max_examples=examples(4), deadline=None)
@given(data=st.data(), shape=st.sampled_from([(1, 16), (3, 5), (2, 1, 7), (64, 3), (65, 3), (200, 4)]),
       f=st.sampled_from([np.minimum, np.maximum]))
def test_fold_columns_is_the_column_by_column_fold_bit_for_bit(data, shape, f):
    """Few rows take `accumulate` (the controller's one-state call), many the column loop: both give
    the bits of folding f one column at a time, signed zeros, infinities and NaN included."""
    from rulebook.backends.numpy_backend import _fold_columns

    x = data.draw(arrays(np.float64, shape, elements=SPECIAL))
    expected = _fold_one_column_at_a_time(f, x)
    got = _fold_columns(f, x)
    assert got.shape == expected.shape
    assert np.array_equal(got.view(np.uint64), expected.view(np.uint64))
    flags = data.draw(arrays(np.bool_, shape))
    assert np.array_equal(_fold_columns(np.logical_or, flags), _fold_one_column_at_a_time(np.logical_or, flags))
