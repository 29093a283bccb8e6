"""rules/repaired.rb is rules/paper.rb plus three marked repairs: everything else must stay the paper's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings

import rulebook
from rulebook.api import compile_file
from rulebook.errors import RulebookError
from tests.profiles import examples
from tests.rulebook.worlds import worlds

ROOT = Path(__file__).resolve().parents[2]
PAPER = compile_file(ROOT / "rules/paper.rb")
REPAIRED = compile_file(ROOT / "rules/repaired.rb")
REPAIR_PARAMS = {"d_0", "a_tol"}


def _param_text(program, name):
    p = program.param(name)
    return (p.default, p.dim, p.doc, p.unit_text)


def test_shared_parameters_and_world_are_the_papers():
    paper_names = [p.name for p in PAPER.params]
    assert [p.name for p in REPAIRED.params if p.name not in REPAIR_PARAMS] == paper_names
    for name in paper_names:
        assert _param_text(REPAIRED, name) == _param_text(PAPER, name), name
    assert [(f.name, f.ty) for f in REPAIRED.ego] == [(f.name, f.ty) for f in PAPER.ego]
    assert [(f.name, f.ty) for f in REPAIRED.objects] == [(f.name, f.ty) for f in PAPER.objects]
    assert [r.name for r in REPAIRED.rules] == [r.name for r in PAPER.rules]
    assert REPAIRED.priority.above == PAPER.priority.above


@settings(max_examples=examples(2), deadline=None)
@given(worlds(PAPER, max_states=6, max_objects=4).map(
    lambda w: {**w, "obj.a_brake": np.abs(w["obj.a_brake"]) + 0.5}))
def test_r1_to_r3_score_as_the_papers(world):
    """The unrepaired rules give identical scores on any world (objects brake at a positive rate)."""
    paper = rulebook.Rulebook(PAPER)
    repaired = rulebook.Rulebook(REPAIRED)
    a, b = paper.score(world), repaired.score(world)
    np.testing.assert_array_equal(a[:, :3], b[:, :3])


def test_repairs_change_what_they_say():
    paper, repaired = rulebook.Rulebook(PAPER), rulebook.Rulebook(REPAIRED)
    # A standing car 1.2 m ahead, ego at rest: the paper's CTRL creeps up to it, the repaired one holds
    # d_0 = 1 m (it may only close 0.2 m more).
    stand = {"ego.v": np.array([0.0]), "ego.a": np.array([0.0]), "obj.d": np.array([[1.2]]),
             "obj.v": np.array([[0.0]]), "obj.a_brake": np.array([[6.0]]), "obj.vehicle": np.array([[True]]),
             "obj.in_path": np.array([[True]]), "obj.valid": np.array([[True]])}
    assert paper.control(stand)[0] > 0
    v_next = repaired.control(stand)[0] * 0.1
    assert v_next ** 2 / (2 * 3.0) <= 0.2 + 1e-12
    # At v_lim with a far lead, the paper's CTRL accelerates past the limit; the repaired one does not.
    far = dict(stand, **{"ego.v": np.array([15.0]), "obj.d": np.array([[100.0]]), "obj.v": np.array([[15.0]])})
    assert paper.control(far)[0] > 0
    assert repaired.control(far)[0] <= 0
    # One ulp below the limit, braking: the paper's r4 explodes, the repaired one is not applied.
    brake = {"ego.v": np.array([np.nextafter(15.0, 0)]), "ego.a": np.array([-6.0]),
             "obj.d": np.zeros((1, 0)), "obj.v": np.zeros((1, 0)), "obj.a_brake": np.zeros((1, 0)),
             "obj.vehicle": np.zeros((1, 0), bool), "obj.in_path": np.zeros((1, 0), bool),
             "obj.valid": np.zeros((1, 0), bool)}
    assert paper.score(brake)[0, 3] > 1e12
    assert repaired.score(brake)[0, 3] == 0.0


def test_a_rulebook_in_the_including_file_is_the_programs(tmp_path):
    (tmp_path / "base.rb").write_text(
        "world { ego { v: float m/s } }\nrule a = max(0, ego.v)\nrule b = max(0, -ego.v)\n"
        "controller c1 = 0 [m/s^2]\nrulebook base { a > b }\n")
    (tmp_path / "top.rb").write_text('include "base.rb"\ncontroller c2 = 1 [m/s^2]\nrulebook top { b > a }\n')
    book = rulebook.load(tmp_path / "top.rb")
    assert book.program.priority.name == "top"
    assert book.program.priority.above["a"] == frozenset({"b"})
    world = {"ego.v": np.array([2.0]), "obj.valid": np.zeros((1, 0), bool)}
    assert book.control(world)[0] == 1.0  # the root file's controller is the default
    assert book.control(world, "c1")[0] == 0.0
    (tmp_path / "two.rb").write_text("world { ego { v: float m/s } }\nrule a = max(0, ego.v)\n"
                                     "rulebook x { a }\nrulebook y { a }\n")
    try:
        rulebook.load(tmp_path / "two.rb")
    except RulebookError as e:
        assert "only one rulebook per file" in str(e)
    else:
        raise AssertionError("two rulebooks in one file were accepted")
