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


def test_a_field_declared_in_km_per_h_is_converted_to_si_when_the_world_is_read():
    """The issue's world: a 50 km/h limit and ego.v = 60 (km/h) scores 10 km/h = 2.78 m/s, not 46.1."""
    import rulebook

    book = rulebook.loads("world { ego { v: float km/h } }\nparam v_lim = 50 km/h\n"
                          "rule speeding = max(0, ego.v - v_lim)\n")
    world = {"ego.v": np.array([60.0, 40.0]), "obj.valid": np.zeros((2, 0), bool)}
    for backend in ("numpy", "torch", "reference"):
        out = book.score(world, backend=backend)
        out = out.numpy() if hasattr(out, "numpy") else out
        np.testing.assert_allclose(out[:, 0], [10 / 3.6, 0.0], rtol=1e-12)
    assert world["ego.v"][0] == 60.0  # the caller's array is not changed


def test_object_fields_and_compound_units_are_converted():
    import rulebook

    book = rulebook.loads("world { object { d: float km  t: float min } }\n"
                          "rule far = sum(o.d / o.t for o in objects if o.t > 0 [s])\n", verify=False)
    world = {"obj.d": np.array([[1.0, 2.0]]), "obj.t": np.array([[1.0, 0.0]]), "obj.valid": np.ones((1, 2), bool)}
    assert book.score(world)[0, 0] == pytest.approx(1000 / 60)
    assert book.program.objects[0].unit_text == "km"


def test_g_is_refused_for_gram_or_gravity():
    import rulebook

    with pytest.raises(rulebook.UnitError, match="`gram`.*`g0`"):
        rulebook.loads("param a = 0.3 g\n")
    book = rulebook.loads("param a = 0.5 g0\nparam m = 1500 gram\n")
    assert book.params == {"a": pytest.approx(0.5 * 9.80665), "m": pytest.approx(1.5)}


def test_an_angle_is_not_a_plain_number():
    """Audit 2026-12-15 #18 (u/kmh.rb): `deg` was dimensionless, so `abs(ego.heading) > 30` with the
    heading in deg compared radians with 30 (45 deg is 0.785 rad: never > 30). Angles have their own
    dimension: the plain literal is a unit error; `30 [deg]` compares as written."""
    import numpy as np

    import rulebook

    head = "world { ego { heading: float deg } object { d: float m } }\n"
    with pytest.raises(rulebook.UnitError, match=r"cannot compare \[rad\] and \[1\]"):
        rulebook.loads(head + "rule turn = if abs(ego.heading) > 30 then 1 else 0")
    with pytest.raises(rulebook.UnitError):
        rulebook.loads(head + "rule turn = max(0, ego.heading - 1)")
    book = rulebook.loads(head + "rule turn = if abs(ego.heading) > 30 [deg] then 1 else 0\n"
                          "rule over = max(0, ego.heading - 0.5 [rad]) / 1 [rad]")
    world = {"ego.heading": np.array([45.0, 20.0, -31.0]), "obj.d": np.zeros((3, 0)),
             "obj.valid": np.zeros((3, 0), bool)}
    scores = book.score(world)
    assert scores[:, 0].tolist() == [1.0, 0.0, 1.0]
    assert scores[:, 1] == pytest.approx([np.pi / 4 - 0.5, 0.0, 0.0])
