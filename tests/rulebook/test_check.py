"""`rulebook check`: small lemmas with known answers, replays, falsification, errors, the JSON contract."""

from __future__ import annotations

import json

import pytest

import rulebook
from rulebook.check.run import check_file, verdict_ok
from rulebook.cli import main

# A one-object world and a controller that brakes hard whenever something is within 30 m.
HEAD = """
param a_brake = 3.0 m/s^2 where a_brake > 0
param dt = 0.1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
rule too_fast = max(0, ego.v - 20 [m/s])
rule stopped_close = sum(if o.d < 1 [m] then 1 else 0 for o in O)
controller brake = if any(o.d < 30 [m] for o in O) then -a_brake else 0
"""


def _write(tmp_path, body: str):
    path = tmp_path / "lemmas.rb"
    path.write_text(HEAD + body)
    return str(path)


def test_true_lemma_is_proved_and_false_one_refuted_with_a_confirmed_replay(tmp_path):
    path = _write(tmp_path, """
lemma never_speeds_up "the command never accelerates" { show ego.a <= 0 }
lemma speed_drops "the speed does not grow over a step" { show next(ego.v) <= ego.v }
lemma always_brakes "wrong: it brakes only near objects" expect counterexample { show ego.a <= -1 [m/s^2] }
lemma far_object_gets_closer "per object: gaps to static objects shrink or stay" {
  for o in O
  assume o.v == 0 and o.acc == 0
  show next(o.d) <= o.d
}
""")
    rows = {r["lemma"]: r for r in check_file(path, "exact", timeout_s=10)}
    assert rows["never_speeds_up"]["status"] == "proved"
    assert rows["speed_drops"]["status"] == "proved"
    assert rows["far_object_gets_closer"]["status"] == "proved"
    wrong = rows["always_brakes"]
    assert wrong["status"] == "counterexample" and wrong["replay"]["confirmed"]
    assert wrong["replay"]["ego.a"] == 0.0  # the replayed command is the controller's
    assert all(verdict_ok(r) for r in rows.values())


def test_next_speed_bound_holds_under_exact_and_euler(tmp_path):
    """The same bound on the next speed holds under the exact and the Euler model (the models differ in
    distance, not in the clipped next speed); the distance difference is what refutes lemma1_pedestrian."""
    path = _write(tmp_path, """
lemma short_travel {
  assume ego.v <= 1 [m/s]
  show next(ego.v) * dt <= 1 [m/s] * dt
}
""")
    assert check_file(path, "exact")[0]["status"] == "proved"
    assert check_file(path, "euler")[0]["status"] == "proved"


def test_too_hard_is_unknown_within_its_timeout():
    """The paper's Lemma 1 under the exact model is beyond z3 in 1 s per case: UNKNOWN, never a pass."""
    rows = check_file("proofs/paper.rb", "exact", timeout_s=1.0)
    row = next(r for r in rows if r["lemma"] == "lemma1")
    assert row["status"] == "unknown" and "timeout" in row["reason"]
    assert row["time_s"] < 1.6 * row["queries"] + 2
    assert not verdict_ok(row)


def test_falsification_finds_no_failure_where_z3_proves(tmp_path):
    path = _write(tmp_path, "lemma speed_drops { show next(ego.v) <= ego.v }\n")
    row = check_file(path, "exact", falsify_n=30)[0]
    assert row["status"] == "proved" and row["falsify"]["failure"] is None
    assert row["falsify"]["steps_checked"] > 0


def test_falsification_refutes_a_false_lemma(tmp_path):
    from rulebook.api import Rulebook, resolve_params
    from rulebook.check.falsify import falsify
    from rulebook.check.models import model
    from rulebook.check.program import step_program

    path = _write(tmp_path, "lemma always_brakes expect counterexample { show ego.a <= -1 [m/s^2] }\n")
    program = rulebook.compile_file(path)
    sp = step_program(program)
    f = falsify(Rulebook(program, resolve_params(program, {})), sp, sp.lemmas[0], model("exact"), 50)
    assert f.failure is not None and f.failure["x_t"]["ego.a"] == 0.0


@pytest.mark.parametrize(
    "body, fragment",
    [
        ("lemma l { show ego.v }", "needs a condition"),
        ("lemma l { assume ego.vv > 0 show ego.a <= 0 }", "did you mean `v`"),
        ("lemma l { cite m show ego.a <= 0 }", "only earlier lemmas"),
        ("lemma l expect maybe { show ego.a <= 0 }", "`proved` or `counterexample`"),
        ('lemma l expect counterexample "rk4" { show ego.a <= 0 }', "unknown model"),
        ("lemma l { assume next(next(ego.v)) > 0 show ego.a <= 0 }", "one step"),
        ("lemma l { show ego.a <= 0 ", "expected"),
    ],
)
def test_malformed_lemma_files_are_rejected_with_a_position(tmp_path, body, fragment, capsys):
    path = _write(tmp_path, body)
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert f"{path}:" in err and fragment in err


def test_json_contract(tmp_path, capsys):
    path = _write(tmp_path, "lemma always_brakes expect counterexample { show ego.a <= -1 [m/s^2] }\n")
    assert main(["check", path, "--model", "exact", "--json", "--save", str(tmp_path / "cex")]) == 0
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    for key in ("lemma", "model", "status", "expected", "time_s", "assumptions", "counterexample", "replay"):
        assert key in row
    assert row["status"] == "counterexample" and row["counterexample"]["ego.a"] == 0.0
    fixture = json.loads((tmp_path / "cex" / "lemmas.always_brakes.exact.json").read_text())
    assert fixture["replay"]["confirmed"] is True
