"""Every backend equals the reference interpreter on random worlds and parameters, for every rule file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rulebook
from rulebook import ir
from rulebook.api import Rulebook
from rulebook.backends import sympy_backend, z3_backend
from rulebook.backends.reference import states_from_world
from tests.profiles import examples
from tests.rulebook.worlds import params, worlds

RULE_FILES = sorted(str(p) for p in Path("rules").rglob("*.rb"))
# The paper's rules get ten times the profile's examples per backend (1,000 under `ci`); the examples
# fewer, to keep CI short (tests/profiles.py).
WEIGHTS = {f: 10 if f.endswith("paper.rb") else 1.5 for f in RULE_FILES}


def _run(path, test):
    settings(max_examples=examples(WEIGHTS[path]))(given(data=st.data())(test))()
PROGRAMS = {f: rulebook.compile_file(f) for f in RULE_FILES}
# Files with temporal operators (rules/examples/interstate.rb) read other states: the symbolic backends
# below refuse them by name (tests/rulebook/test_temporal_language.py checks that), so they take only
# the one-state files; the array backends take every file, on worlds given a time axis and object ids.
TEMPORAL_FILES = {f for f, p in PROGRAMS.items()
                  if any(ir.is_temporal(n) for n in [*(r.body for r in p.rules), *(b for _, b in p.defs)])}
ONE_STATE_FILES = [f for f in RULE_FILES if f not in TEMPORAL_FILES]


def _timed(path, world):
    """A temporal file's world as one realization sampled every 0.25 s, each slot one object throughout."""
    if path not in TEMPORAL_FILES:
        return world
    n, m = world["obj.valid"].shape
    return {**world, "time.t": np.arange(n) * 0.25, "obj.id": np.tile(np.arange(m), (n, 1))}
TOL = dict(rtol=1e-9, atol=1e-9)


def _reference(book: Rulebook, world) -> np.ndarray:
    return book.score(world, backend="reference")


def _close(a, b) -> None:
    np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True, **TOL)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
@pytest.mark.parametrize("path", RULE_FILES)
def test_array_backend_equals_reference(path, backend):
    """numpy and torch scores (and controller commands) equal the oracle's, state by state."""

    def check(data):
        program = PROGRAMS[path]
        book = Rulebook(program, data.draw(params(program)))
        _check_backend(book, _timed(path, data.draw(worlds(program))), backend)

    _run(path, check)


def _check_backend(book, world, backend):
    try:
        expected = _reference(book, world)
    except (rulebook.EvaluationError, rulebook.WorldError) as e:  # WorldError: a window on a one-state world
        with pytest.raises(type(e)):
            book.score(world, backend=backend)
        return
    got = book.score(world, backend=backend)
    got = got.numpy() if hasattr(got, "numpy") else got
    _close(got, expected)
    for name in book.controller_names:
        ref = book.control(world, name, backend="reference")
        out = book.control(world, name, backend=backend)
        _close(out.numpy() if hasattr(out, "numpy") else out, ref)


_LAMBDIFIED: dict = {}


@pytest.mark.parametrize("path", ONE_STATE_FILES)
def test_lambdified_sympy_equals_reference(path):
    _run(path, lambda data: _test_lambdified_sympy_equals_reference(path, data))


def _test_lambdified_sympy_equals_reference(path, data):
    """sympy's lambdified forms (3 objects) equal the oracle's."""
    program = PROGRAMS[path]
    book = Rulebook(program, data.draw(params(program)))
    world = data.draw(worlds(program, max_objects=3))
    m = world["obj.valid"].shape[1]
    key = (path, m)
    if key not in _LAMBDIFIED:
        _LAMBDIFIED[key] = [sympy_backend.lambdify_rule(program, r.body, m) for r in program.rules]
    with np.errstate(all="ignore"):
        expected = book.score(world, backend="reference") if _finite_ok(book, world) else None
    if expected is None:
        return
    got = np.stack([f(world, book.params) for f in _LAMBDIFIED[key]], axis=1)
    _close(got, expected)


def _finite_ok(book, world) -> bool:
    try:
        book.score(world, backend="reference")
        return True
    except rulebook.EvaluationError:
        return False


@pytest.mark.parametrize("path", ONE_STATE_FILES)
def test_z3_terms_equal_reference(path):
    _run(path, lambda data: _test_z3_terms_equal_reference(path, data))


def _test_z3_terms_equal_reference(path, data):
    """z3 terms, solved with every input fixed, have the oracle's values (where they are determined)."""
    program = PROGRAMS[path]
    book = Rulebook(program, data.draw(params(program)))
    world = data.draw(worlds(program, max_states=1, max_objects=2))
    state = states_from_world(world, program)[0]
    interp = book._reference
    expected = [interp.eval(r.body, state) for r in program.rules]
    got, through_infinity = z3_backend.evaluate_state(program, book.params, [r.body for r in program.rules], state.ego,
                                    list(state.objects))
    divides_by_zero = _divides_by_zero(program, book.params, world)
    for e, g in zip(expected, got):
        if g is not None:
            assert math.isclose(g, e, rel_tol=1e-9, abs_tol=1e-9)
        else:
            # z3 has only real numbers: a value through +-inf or x/0 is left undetermined, nothing else
            explained = not math.isfinite(e) or divides_by_zero or through_infinity
            assert explained, "z3 left a finite rule value undetermined"


def _divides_by_zero(program, values, world) -> bool:
    """Does evaluating this world divide by zero or make an inf anywhere (taken branch or not)?"""
    from rulebook.backends import numpy_backend

    ev = numpy_backend.compile_program(program, values)
    roots = [*ev.rules]
    try:
        with np.errstate(divide="raise", invalid="raise", over="raise"):
            ev.evaluate(roots, world, len(world["obj.valid"]))
    except FloatingPointError:
        return True
    return any(not np.isfinite(v).all() for v in ev.evaluate(roots, world, len(world["obj.valid"])))
