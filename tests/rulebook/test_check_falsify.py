"""check/falsify.py: an adversarial object brakes at its own drawn rate a_brake_i (the paper's
a_brake,i >= a_brake), also where the rule file declares no obj.a_brake field (it used 3.0 there)."""

import pytest

import rulebook
from rulebook.api import Rulebook, resolve_params
from rulebook.check.falsify import run_trajectory
from rulebook.check.models import model
from rulebook.check.program import step_program
from tests.rulebook.test_check import HEAD

# test_check's one-object world has no obj.a_brake field
NO_OBJECT_BRAKE_FIELD = HEAD + "lemma always_brakes expect counterexample { show ego.a <= -1 [m/s^2] }\n"


@pytest.mark.parametrize("a_brake_i", [3.0, 7.0])
def test_an_object_brakes_at_its_own_rate_without_an_a_brake_field(tmp_path, a_brake_i):
    """Full braking (u = -1) of an object drawn with a_brake_i accelerates it at -a_brake_i: -7 for 7,
    not the 3.0 the falsifier used whenever the file had no obj.a_brake."""
    path = tmp_path / "l.rb"
    path.write_text(NO_OBJECT_BRAKE_FIELD)
    program = rulebook.compile_file(path)
    sp = step_program(program)
    book = Rulebook(program, resolve_params(program, {}))
    far = {"d": 50.0, "v": 10.0, "a_brake": a_brake_i, "vehicle": True, "in_path": True}
    checked, failure = run_trajectory(book, sp, sp.lemmas[0], model("exact"), 5.0, [far], [[-1.0]])
    assert checked == 1 and failure is not None  # nothing within 30 m: the controller does not brake
    assert failure["acc"] == [-a_brake_i]
    assert failure["x_t+dt"]["obj.v"] == pytest.approx([10.0 - a_brake_i * 0.1])
