"""World validation: every problem names the field."""

from __future__ import annotations

import numpy as np
import pytest

import rulebook

BOOK = rulebook.load("rules/paper.rb")


def _world(n=3, m=2):
    return {"ego.v": np.full(n, 5.0), "ego.a": np.zeros(n), "obj.d": np.full((n, m), 30.0),
            "obj.v": np.zeros((n, m)), "obj.a_brake": np.full((n, m), 4.0), "obj.vehicle": np.ones((n, m), bool),
            "obj.in_path": np.ones((n, m), bool), "obj.valid": np.ones((n, m), bool)}


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda w: w.pop("obj.d"), "missing field(s): `obj.d`"),
        (lambda w: w.__setitem__("ego.v", np.zeros(4)), "`ego.v` must have shape (3,)"),
        (lambda w: w.__setitem__("obj.v", np.zeros((3, 3))), "`obj.v` must have shape (3, 2)"),
        (lambda w: w["obj.d"].__setitem__((1, 0), np.nan), "`obj.d` holds NaN or inf (first at index (1, 0))"),
        (lambda w: w["ego.v"].__setitem__(2, np.inf), "`ego.v` holds NaN or inf"),
        (lambda w: w.__setitem__("obj.vehicle", np.ones((3, 2))), "`obj.vehicle` must be bool"),
        (lambda w: w.__setitem__("obj.dd", np.ones((3, 2))), "did you mean `obj.d`"),
    ],
)
def test_bad_worlds_name_the_field(change, fragment):
    world = _world()
    change(world)
    with pytest.raises(rulebook.WorldError) as info:
        BOOK.score(world)
    assert fragment in str(info.value)


def test_padded_slots_may_hold_anything():
    world = _world()
    world["obj.valid"][:, 1] = False
    world["obj.d"][:, 1] = np.nan
    assert np.isfinite(BOOK.score(world)).all()


def test_chunking_does_not_change_scores():
    rng = np.random.default_rng(0)
    world = _world(n=1000, m=4)
    world["obj.d"] = rng.uniform(-1, 50, (1000, 4))
    world["ego.a"] = rng.uniform(-6, 2, 1000)
    np.testing.assert_array_equal(BOOK.score(world, chunk_size=7), BOOK.score(world, chunk_size=1 << 14))


def test_controller_does_not_need_ego_a():
    world = _world()
    world.pop("ego.a")
    assert BOOK.control(world).shape == (3,)
