"""Every backend equals the reference interpreter on random well-typed programs (tests/rulebook/programs.py).

Backends come from lists: the array backends from `rulebook.api.BACKENDS` (a new backend there is
compared here without a change), the symbolic ones from SYMBOLIC below. Example counts come from the
hypothesis profile that programs.py selects (`RULEBOOK_PROGRAMS=dev|ci|full`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import rulebook
from rulebook.api import BACKENDS, Rulebook
from rulebook.backends import sympy_backend, z3_backend
from rulebook.backends.reference import Interpreter, states_from_world
from rulebook.world import validate_world
from tests.rulebook.programs import program_settings, rule_files
from tests.rulebook.worlds import params, worlds

ARRAY_BACKENDS = [b for b in BACKENDS if b != "reference"]
# Shares of the profile's examples (1,000 programs under `ci`): 1,150 programs in all, about two minutes.
# fused compiles each program with numba (1-3 s each): a small share (30 programs under `ci`).
SHARE = {"numpy": 0.6, "sympy": 0.05, "display": 0.2, "z3": 0.1, "fused": 0.03}
OTHER_ARRAY_SHARE = 0.2  # torch, and any backend added to rulebook.api.BACKENDS
TOL = dict(rtol=1e-9, atol=1e-9)


def _book(data) -> Rulebook:
    program = rulebook.loads(data.draw(rule_files(), label="program"), verify=False, name="random.rb").program
    return Rulebook(program, data.draw(params(program), label="params"))


def _roots(program):
    return [*(r.body for r in program.rules), *(c.body for c in program.controllers)]


def _reference_values(book: Rulebook, si_world) -> np.ndarray:
    """(N, rules + controllers) from the oracle, unchecked (NaN, inf and negatives stay)."""
    interp = Interpreter(book.program, book.params)
    states = states_from_world(si_world, book.program)
    roots = _roots(book.program)
    return np.array([[float(interp.eval(root, s)) for root in roots] for s in states]).reshape(len(states),
                                                                                           len(roots))


def _array(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=float)


@pytest.mark.parametrize("backend", ARRAY_BACKENDS)
def test_array_backends_equal_the_reference_on_random_programs(backend):
    """Scores (with their NaN/negative errors) and controller commands equal the oracle's, state by state."""

    @program_settings(SHARE.get(backend, OTHER_ARRAY_SHARE))
    @given(data=st.data())
    def check(data):
        book = _book(data)
        world = data.draw(worlds(book.program, max_states=3, max_objects=3), label="world")
        try:
            expected = book.score(world, backend="reference")
        except rulebook.EvaluationError:
            with pytest.raises(rulebook.EvaluationError):
                book.score(world, backend=backend)
        else:
            np.testing.assert_allclose(_array(book.score(world, backend=backend)), expected, **TOL)
        for name in book.controller_names:
            np.testing.assert_allclose(_array(book.control(world, name, backend=backend)),
                                       book.control(world, name, backend="reference"), equal_nan=True, **TOL)

    check()


def _lambdified(book, si_world, m):
    fns = [sympy_backend.lambdify_rule(book.program, root, m) for root in _roots(book.program)]
    return np.stack([f(si_world, book.params) for f in fns], axis=1)


def _display(book, si_world, m):
    forms = [sympy_backend.display(book.program, root) for root in _roots(book.program)]
    states = states_from_world(si_world, book.program)
    return np.array([[float(sympy_backend.evaluate_display(book.program, f, book.params, s)) for f in forms]
                     for s in states])


# name -> (values on a validated (SI) world, objects at most)
SYMBOLIC = {"sympy": (_lambdified, 3), "display": (_display, 3)}


@pytest.mark.parametrize("backend", sorted(SYMBOLIC))
def test_symbolic_backends_equal_the_reference_on_random_programs(backend):
    """sympy's lambdified expansion and the display form of `show` compute the oracle's values where the
    oracle's are finite (sympy folds `x - x` to 0 where IEEE says inf - inf is NaN)."""
    values, max_objects = SYMBOLIC[backend]

    @program_settings(SHARE[backend])
    @given(data=st.data())
    def check(data):
        book = _book(data)
        world = data.draw(worlds(book.program, max_states=2, max_objects=max_objects), label="world")
        si_world = validate_world(book.program, world)
        expected = _reference_values(book, si_world)
        with np.errstate(all="ignore"):
            got = values(book, si_world, world["obj.valid"].shape[1])
        finite = np.isfinite(expected)
        np.testing.assert_allclose(got[finite], expected[finite], **TOL)

    check()


def test_z3_terms_equal_the_reference_on_random_programs():
    """z3's terms, solved with every input fixed, have the oracle's values wherever they are determined
    and the oracle's are finite."""

    @program_settings(SHARE["z3"])
    @given(data=st.data())
    def check(data):
        book = _book(data)
        world = data.draw(worlds(book.program, max_states=1, max_objects=2), label="world")
        si_world = validate_world(book.program, world)
        expected = _reference_values(book, si_world)[0]
        state = states_from_world(si_world, book.program)[0]
        try:
            got, _ = z3_backend.evaluate_state(book.program, book.params, _roots(book.program), state.ego,
                                               list(state.objects), timeout_ms=2000)
        except rulebook.RulebookError as e:  # refused by name (a power z3 cannot state), never wrong
            assert "z3 backend" in str(e)
            return
        for e, g in zip(expected, got):
            if g is not None and math.isfinite(e):
                assert math.isclose(float(g), e, rel_tol=1e-9, abs_tol=1e-9), (g, e)

    check()
