"""The temporal soundness corpus: `rulebook check` over earlier states (prev, past windows) and lint's
non-negativity proof of rules with prev, against the red team's files in proofs/audit/ (audit of
2026-12-22). A lemma named `f_*` is false (marked `expect counterexample`): never proved, and a reported
counterexample replays as a violation; a lemma named `t_*` is true: never a counterexample (proved, or
unknown where the proof needs more than the checker has). Each false statement that the checker proves
is confirmed false by the reference scorer on a concrete realization below, and marked as a bug.
docs/check.md, "Earlier states".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rulebook
from rulebook.check.run import check_file
from rulebook.cli import main

AUDIT = Path(__file__).resolve().parents[2] / "proofs" / "audit"

# (file, fixed parameters): every call takes seconds under `exact` (z3's 10 s per query never reached)
FILES = [
    ("first_state.rb", {}),
    ("windows.rb", {"dt": 0.3}),  # 1 s / 0.3 s is not an integer: the last second holds k = 0..3
    ("history.rb", {"dt": 0.1, "w": 0.6}),
    ("invariants.rb", {}),
    ("sets.rb", {}),  # a set whose filter reads prev
    ("x0_fixed.rb", {}),  # with --param x0v=inf: refused by name (parameters are finite reals)
    ("ctrl_prev.rb", {"dt": 0.1}),  # controllers reading prev or a window
    ("step_quantities.rb", {}),  # prev(o.acc): the step into x_t
]
# were proved although false of a realization the scorers accept (the same-objects history): tested below
GAPS = {"f_lane_kept_cutin", "f_appeared"}


def _rows(name: str, params: dict) -> dict[str, dict]:
    return {r["lemma"]: r for r in check_file(str(AUDIT / name), "exact", timeout_s=10, params=params)}


@pytest.mark.parametrize("name, params", FILES + [("objects.rb", {})], ids=lambda x: str(x))
def test_false_statements_are_never_proved_and_true_ones_never_refuted(name, params):
    """f_*: not proved, a counterexample replays as a violation; t_*: no counterexample (a replayed
    "counterexample" of a true statement is not one)."""
    rows = _rows(name, params)
    assert rows, name
    for lemma, row in rows.items():
        if lemma.startswith("f_"):
            assert row["status"] != "proved", (lemma, row["reason"])
            if row["status"] == "counterexample":
                assert row["replay"]["confirmed"], (lemma, row["replay"])
        elif lemma.startswith("t_"):
            assert row["status"] != "counterexample", (lemma, row["replay"], row["counterexample"])
    # the verdicts the audit measured (docs: proofs/audit/*.rb's comments): a change shows here
    if name == "windows.rb":
        assert rows["t_four_samples"]["status"] == "proved"
        assert rows["f_three_samples"]["counterexample"]["time.pos"] >= 3  # needs the 4th sample
        assert rows["f_since_zero"]["counterexample"]["time.pos"] == 0


# ---------------------------------------------------------------------------- bug 1 (fixed in the audit)
def test_a_true_statement_past_the_history_limit_is_not_refuted():
    """SOUNDNESS BUG 1 (fixed, rulebook/check/replay.py): `prev` 17 states back (past MAX_HISTORY = 16,
    whose states are arbitrary in the query) of a speed, which is >= 0 at every state, was reported as a
    confirmed counterexample: z3 put ego.v = -1 at 17 states back, and the replay started its realization
    there. The replay now rejects a history that leaves the model's states (ego.v < 0)."""
    row = _rows("history.rb", {"dt": 0.1, "w": 0.6})["t_deep_17"]
    assert row["status"] != "counterexample", (row["replay"], row["counterexample"])
    assert row["status"] == "unknown" and "leaves the model's states" in row["reason"], row["reason"]


# ---------------------------------------------------------------------------- the same-objects gap
REF = """
param dt = 0.1 s where dt > 0
param vneg = -1.0 m/s where vneg < 0
param dneg = -1.0 m where dneg < 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
rule cutin "1 per o in O where prev(o.in_path) fails" = sum(if prev(o.in_path) then 0 else 1 for o in O)
rule appeared "1 per o in O meeting objects.rb's `appeared` assumptions and failing its conclusion" =
  if prev(ego.v, vneg) >= 0 [m/s] then
    sum(if o.d > 0 [m] and o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s] and not (prev(o.d, dneg) >= o.d)
        then 1 else 0 for o in O)
  else 0
"""


def _two_states(in_path: list[bool], valid: list[bool], d: list[float]) -> dict:
    """t = [0, 0.1], the ego at rest (brake commands -a_brake: an object is nearer than 30 m), object 0."""
    return {"time.t": np.array([0.0, 0.1]), "ego.v": np.zeros(2), "ego.a": np.full(2, -3.0),
            "obj.d": np.array(d)[:, None], "obj.v": np.zeros((2, 1)), "obj.in_path": np.array(in_path)[:, None],
            "obj.valid": np.array(valid)[:, None], "obj.id": np.zeros((2, 1), dtype=int)}


def test_objects_may_appear_leave_and_change_lane_between_earlier_states():
    """SOUNDNESS BUG 3 (fixed by the lead, rulebook/check/engine.py `_earlier_const`, `_History.connect`,
    replay.py `_history`, and `present` in the z3 encoders): the history was held to "the same objects at
    every state, every other field held", so proofs/audit/objects.rb's `f_lane_kept_cutin` (`for o in O
    show prev(o.in_path)`) and `f_appeared` were proved, yet the reference scorer finds each false on a
    two-state realization: a cut-in (in_path false, then true), and an object that appears at x_t. Now an
    earlier state's presence and fields are its own (only speeds and gaps follow the step, for an object
    present at both states), and both are refuted by replayed realizations."""
    book = rulebook.loads(REF, verify=False)
    cut_in = book.score(_two_states([False, True], [True, True], [10.0, 10.0]), backend="reference")
    appeared = book.score(_two_states([True, True], [False, True], [0.0, 5.0]), backend="reference")
    names = list(book.rule_names)
    assert cut_in[1, names.index("cutin")] == 1.0  # the statement is false at t = 0.1
    assert appeared[1, names.index("appeared")] == 1.0
    rows = _rows("objects.rb", {})
    for lemma in sorted(GAPS):
        assert rows[lemma]["status"] == "counterexample", (lemma, rows[lemma]["reason"])
        assert rows[lemma]["replay"]["confirmed"], rows[lemma]["replay"]


# ---------------------------------------------------------------------------- lint
def test_lint_never_calls_a_prev_rule_that_can_be_negative_nonnegative(tmp_path):
    """Each rule of proofs/audit/lint_prev.rb is negative at some state of some realization (its comment
    gives one): alone in a file, lint exits 2; proofs/audit/lint_prev_ok.rb's rules are >= 0: exit 0."""
    lines = (AUDIT / "lint_prev.rb").read_text().splitlines()
    head = [x for x in lines if not x.startswith("rule ")]
    rules = [x for x in lines if x.startswith("rule ")]
    assert len(rules) == 6
    for rule in rules:
        path = tmp_path / "one.rb"
        path.write_text("\n".join([*head, rule]) + "\n")
        assert main(["lint", str(path)]) == 2, rule
    assert main(["lint", str(AUDIT / "lint_prev_ok.rb")]) == 0


def test_a_window_that_is_not_a_whole_number_of_steps_has_the_scorers_samples():
    """`over last 1 [s]` at dt = 0.3 s: the reference scorer sums 4 samples (k dt <= 1 s, k = 0..3), as
    the checker's t_four_samples (proved) and f_three_samples (refuted at time.pos >= 3) say; `last 0.3 [s]`
    at dt = 0.1 s (0.3 / 0.1 = 2.9999999999999996 in floats) holds 4 samples too."""
    book = rulebook.loads("""
world { ego { v: float m/s  a: float m/s^2 } object { d: float m } }
rule one_second = sum(ego.v over last 1 [s]) / 1 [m/s]
rule three_tenths = sum(ego.v over last 0.3 [s]) / 1 [m/s]
""", verify=False)
    n = 8
    for dt, expected in ((0.3, [1111.0, 11.0]), (0.1, [11111111.0, 1111.0])):
        world = {"time.t": np.arange(n) * dt, "ego.v": 10.0 ** np.arange(n - 1, -1, -1), "ego.a": np.zeros(n),
                 "obj.d": np.zeros((n, 0)), "obj.valid": np.zeros((n, 0), bool)}
        assert book.score(world, backend="reference")[-1].tolist() == expected, dt


def test_lint_of_a_narrow_window_rule_is_not_proved_at_its_line(capsys):
    """BUG 2 (fixed, rulebook/nonneg.py `_search`): proofs/audit/lint_window.rb's rule is negative only
    where a speed in (3.14159, 3.1416) m/s lies in its window [0.1 s, 1 s] (the reference scorer raises on
    t = [0, 0.1], ego.v = [3.141595, 0]: -1 at state 1). z3's candidate was replayed on one state without
    time.t and raised `a duration needs the step of the world's time.t` with no place; now it is not
    proved, at the rule's line:column, and lint exits 2 (never ok)."""
    path = AUDIT / "lint_window.rb"
    book = rulebook.loads(path.read_text(), verify=False)
    world = {"time.t": np.array([0.0, 0.1]), "ego.v": np.array([3.1416 - 5e-6, 0.0]), "ego.a": np.zeros(2),
             "obj.d": np.zeros((2, 0)), "obj.valid": np.zeros((2, 0), bool)}
    with pytest.raises(rulebook.RulebookError, match=r"-1 < 0 at state 1"):
        book.score(world, backend="reference")
    capsys.readouterr()
    assert main(["lint", str(path)]) == 2
    err = capsys.readouterr().err
    assert "lint_window.rb:7:1" in err and "not proved" in err, err
