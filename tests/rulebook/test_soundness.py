"""The soundness corpus: false statements `rulebook check` must never report `proved`.

Every statement below is false in the language's semantics (IEEE values, any number of objects, every
parameter value the rule file allows). Each is checked; none may be proved; every counterexample the
checker reports must replay through the compiled controller and scorer as a violation (an invariant's:
a trace in which some rule is > 0). Unsound cites are errors at the cite. Grow this file with every
feature of the checker (docs/check.md, "Soundness").
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rulebook.check.run import check_file, verdict_ok
from rulebook.cli import main
from rulebook.errors import RulebookError

RULES = Path(__file__).resolve().parents[2] / "rules" / "paper.rb"

# the assumptions of Lemma 1 (proofs/paper.rb), each of which the corpus drops in turn
H1 = "assume h1: collision == 0 and clearance == 0"
H3 = "assume h3: all(p.acc >= -p.a_brake for p in O)"
HA = "assume ha: all(p.a_brake >= a_brake for p in O)"
HV = "assume hv: all(p.v >= 0 for p in O)"
HE = "assume he: eps == 0"
LEMMA1 = "show next(collision) == 0 and next(clearance) == 0"
H4 = "assume h4: ego.v <= v_lim"
H5 = "assume h5: tau >= dt"

FALSE = {
    # ---- IEEE values: x/0, sqrt of a negative (0 in the language), empty aggregates, inf
    "div_zero_times_zero": "show (ego.v / (ego.v - ego.v)) * 0 == 0",
    "v_max_minus_itself": "show v_max - v_max == 0 [m/s]",
    "div_at_the_limit": "show ego.v / (ego.v - v_lim) * 0 == 0",
    "sqrt_negative_positive": "show sqrt(-(ego.v^2) - 1 [m^2/s^2]) >= 1 [m/s]",
    "sqrt_squared": "show sqrt(ego.v - v_lim)^2 == ego.v - v_lim",
    "v_max_finite": "show v_max < 1000000 [m/s]",
    "empty_min_difference": "show min(o.d for o in O) - min(o.d for o in O) == 0 [m]",
    "inf_minus_inf": "show inf - inf == 0",
    "empty_max_bounded": "show max(o.v for o in O) >= -100 [m/s]",
    "per_object_quotient": "for o in O  show o.v / o.a_brake <= 100 [s]",
    "progress_at_most_r": "show progress <= r",
    "quotient_by_a_brake_i": "for o in O  assume o.vehicle  show o.v^2 / (2 * o.a_brake) >= 0 [m]",
    # ---- parameters: every value the `where` constraints allow
    "tau_at_least_dt": "show tau >= dt",
    "a_min_above_a_brake": "show a_min > a_brake",
    "r_below_one": "show r < 1",
    "v_lim_small": "show v_lim <= 40 [m/s]",
    "dt_small": "show dt <= 1 [s]",
    "eps_zero": "show eps == 0 [m]",
    "lemma2_without_h5": f"for o in O  {H1}  {H4}  {HA}  show unnecessary_brake == 0",
    "lemma2_without_a_brake_i": f"for o in O  {H1}  {H4}  {H5}  show unnecessary_brake == 0",
    "lemma1_without_eps_zero": f"for o in O  {H1}  {H3}  {HA}  {HV}  {LEMMA1}",
    # ---- 3 and more objects (a lemma without `for` speaks of any number of them)
    "collision_two_objects": "show collision <= 2 * ego.v^2",
    "at_most_two_objects": "show count(O) <= 2",
    "at_most_three_objects": "show count(O) <= 3",
    "three_distinct_gaps": "show not (any(o.d < 1 [m] for o in O) and any(o.d > 5 [m] for o in O) "
                           "and any(o.d > 1 [m] and o.d < 5 [m] for o in O))",
    "two_colliding": "show sum(if o.d < eps then 1 else 0 for o in O) <= 2",
    "clearance_is_one_term": "for o in O  show clearance <= max(0 [m], c(o) - o.d)",
    "sum_at_least_min": "show sum(o.d for o in O) >= min(o.d for o in O)",
    # ---- assumptions docs/paper.md says Lemma 1 needs
    "lemma1_without_h1": f"for o in O  {H3}  {HA}  {HV}  {HE}  {LEMMA1}",
    "lemma1_without_clearance": f"for o in O  assume collision == 0  {H3}  {HA}  {HV}  {HE}  {LEMMA1}",
    "lemma1_without_h3": f"for o in O  {H1}  {HA}  {HV}  {HE}  {LEMMA1}",
    "lemma1_without_a_brake_i": f"for o in O  {H1}  {H3}  {HV}  {HE}  {LEMMA1}",
    "lemma1_without_v_i": f"for o in O  {H1}  {H3}  {HA}  {HE}  {LEMMA1}",
    "lemma2_without_h4": f"for o in O  {H1}  {H5}  {HA}  show unnecessary_brake == 0",
    "lemma3_without_h4": f"for o in O  {H1}  {H5}  {HA}  show progress == 0",
    "gap_without_clearance": f"for o in O  assume collision == 0  {H3}  {HA}  {HV}  show next(o.d) >= 0 [m]",
    # ---- the controller
    "speed_limit_kept": f"{H4}  {HA}  show next(ego.v) <= v_lim",
    "never_faster": f"{HA}  show next(ego.v) <= ego.v",
    "never_brakes": f"{HA}  show ego.a >= 0 [m/s^2]",
    "limited_progress": f"using ctrl_limited  for o in O  {H1}  {H4}  {H5}  {HA}  show progress == 0",
    # ---- audit 2026-12-15, finding 6: a fractional power of a negative number is nan (sqrt's is 0)
    "half_power_of_negative": "show ego.v >= 100 [m/s] or ((ego.v - 100 [m/s]) * 1 [s/m]) ^ 0.5 == 0",
    "half_power_below_one": "show ((ego.v - v_lim) * 1 [s/m]) ^ 0.5 <= 1000",
    # ---- audit 2026-12-15, finding 1: an assumption about o holds of o alone, a sum rule is every member's
    "decompose_assumed_member_far": "for o in O  assume o.d >= eps  show collision == 0",
    "decompose_assumed_member_clear": "for o in O  assume o.a_brake >= a_brake and o.d >= c(o)  show clearance == 0",
}

# the same statement, true under one model and false under another (docs/paper.md)
FALSE_UNDER = {
    "lemma1_semi_implicit": ("semi-implicit", f"for o in O  {H1}  {H3}  {HA}  {HV}  {HE}  {LEMMA1}"),
    "lemma1_euler": ("euler", f"for o in O  {H1}  {H3}  {HA}  {HV}  {HE}  {LEMMA1}"),
    "ego_travel_euler": ("euler", f"{HA}  show next(ego.v) != 0 or ego.travel <= ego.v * dt / 2"),
}

CTRL_LIMITED = """
controller ctrl_limited =
  clip(
    if empty(O) then min(a_max, (v_lim - ego.v) / dt)
    elif ego.v > v_lim then -a_min
    else min(a_max, (v_max - a_brake * dt - ego.v) / dt, (v_lim - ego.v) / dt),
    -a_min, a_max)
"""

FALSE_INVARIANTS = {
    "speed_only": f"invariant speed_only {{ init ego.v <= v_lim  {HA}  show ego.v <= v_lim }}",
    "paper_corollary": f"""invariant paper_corollary {{
  for o in O
  init collision == 0 and clearance == 0 and unnecessary_brake == 0 and progress == 0 and ego.v <= v_lim
  {H3}  {HA}  {HV}  {H5}  {HE}
  show collision == 0 and clearance == 0 and ego.v <= v_lim
}}""",
}


def _lemmas(tmp_path: Path, text: str, name: str = "corpus.rb") -> str:
    path = tmp_path / name
    (tmp_path / "paper.rb").write_text(RULES.read_text())  # includes are relative, under the file's directory
    path.write_text(f'include "paper.rb"\n{CTRL_LIMITED}\n{text}\n')
    return str(path)


def _assert_sound(rows: list[dict]) -> None:
    for row in rows:
        assert row["status"] != "proved", f"{row['lemma']} ({row['model']}) is false and was proved"
        if row["status"] == "counterexample":
            assert row["replay"]["confirmed"], f"{row['lemma']}: a counterexample that does not replay"
            if row["kind"] == "invariant":
                assert any(v > 1e-9 for step in row["trace"] for v in step["rules"].values()), row["trace"]


def test_corpus_is_large_enough():
    assert len(FALSE) + len(FALSE_UNDER) + len(FALSE_INVARIANTS) + len(CITE_ERRORS) >= 40


def test_no_false_lemma_is_proved(tmp_path):
    """Each false lemma: not proved; a counterexample replays as a violation of the statement."""
    text = "\n".join(f"lemma {name} {{ {body} }}" for name, body in FALSE.items())
    rows = check_file(_lemmas(tmp_path, text), "exact", timeout_s=3.0)
    assert {r["lemma"] for r in rows} == set(FALSE)
    _assert_sound(rows)
    refuted = sum(r["status"] == "counterexample" for r in rows)
    assert refuted >= 0.8 * len(rows), [(r["lemma"], r["status"], r["reason"]) for r in rows
                                         if r["status"] != "counterexample"]


@pytest.mark.parametrize("name", sorted(FALSE_UNDER))
def test_no_false_lemma_is_proved_under_its_model(tmp_path, name):
    model, body = FALSE_UNDER[name]
    rows = check_file(_lemmas(tmp_path, f"lemma {name} {{ {body} }}"), model, timeout_s=5.0)
    _assert_sound(rows)
    assert rows[0]["status"] == "counterexample"


@pytest.mark.parametrize("name", sorted(FALSE_INVARIANTS))
def test_no_false_invariant_is_proved_and_its_refutation_is_a_trace(tmp_path, name):
    rows = check_file(_lemmas(tmp_path, FALSE_INVARIANTS[name]), "exact", timeout_s=3.0)
    _assert_sound(rows)
    assert rows[0]["status"] == "counterexample" and rows[0]["trace"] is not None


# ---- cites: each is an error at the cite (line:col), never a proof
CITE_ERRORS = {
    "other_controller": ("""lemma repaired { using ctrl_limited  assume ego.v <= v_lim  show next(ego.v) <= v_lim }
lemma target { cite repaired  assume ego.v <= v_lim  show next(ego.v) <= v_lim }""", "controller"),
    "invariant_now": ("""invariant empty_road { init empty(O) and ego.v <= v_lim  show empty(O) and ego.v <= v_lim }
lemma target { cite empty_road  show empty(O) }""", "step"),
    "other_set": ("""set ALL = objects where o.valid or not o.valid
lemma inpath { for o in O  show o.in_path }
lemma target { for o in ALL  cite inpath  show o.in_path }""", "member"),
    # audit 2026-12-15, finding 4: inclusion was decided in a one-object world, where count(objects) <= 1
    "aggregate_in_a_filter": ("""set ALL = objects where o.d == o.d
set ALONE = objects where count(objects) <= 1
lemma alone_true { for o in ALONE  show count(objects) <= 1 }
lemma target { for o in ALL  cite alone_true  show count(objects) <= 1 }""", "aggregate"),
    "member_lemma_in_world_lemma": ("""lemma inpath { for o in O  show o.in_path }
lemma target { cite inpath  show all(o.in_path for o in O) }""", "has no `for`"),
}


@pytest.mark.parametrize("name", sorted(CITE_ERRORS))
def test_an_unsound_cite_is_an_error_at_the_cite(tmp_path, name):
    text, words = CITE_ERRORS[name]
    path = _lemmas(tmp_path, text)
    with pytest.raises(RulebookError) as err:
        check_file(path, "exact", timeout_s=3.0)
    assert words in err.value.message
    line = next(i for i, t in enumerate(Path(path).read_text().splitlines(), 1) if "cite" in t)
    assert err.value.span is not None and err.value.span.line == line
    assert "cite" in str(err.value).splitlines()[1]  # the caret line shows the cite


def test_an_invariant_contributes_only_its_inductive_step(tmp_path):
    """Cited from a lemma that takes a step, an invariant gives INV(x_t) => INV(x_t+dt), not INV(x_t)."""
    text = """invariant empty_road { init empty(O) and ego.v <= v_lim  show empty(O) and ego.v <= v_lim }
lemma target { cite empty_road  show next(ego.v) <= v_lim and empty(O) }"""
    rows = check_file(_lemmas(tmp_path, text), "exact", timeout_s=3.0)
    _assert_sound(rows)
    assert rows[1]["status"] == "counterexample"


# ---- audit 2026-12-15, finding 2: premises no state meets prove nothing: `vacuous`, never `proved`
VACUOUS = {
    "assume_negative_speed": "lemma assume_negative_speed { assume ego.v < 0 [m/s]  show ego.v > 1000 [m/s] }",
    "assume_negative_dt": "lemma assume_negative_dt { assume dt < 0 [s]  show v_lim < 0 [m/s] }",
    "assume_command_above_a_max":
        "lemma assume_command_above_a_max { assume ego.a > a_max  show next(ego.v) > 1000 [m/s] }",
    "init_negative_speed": "invariant init_negative_speed { init ego.v < 0 [m/s]  show ego.v < 0 [m/s] }",
    "assume_backwards_step": """invariant assume_backwards_step {
  init true
  assume impossible: next(ego.v) < 0 [m/s]
  show true
}""",
}


@pytest.mark.parametrize("name", sorted(VACUOUS))
def test_premises_no_state_meets_are_vacuous_never_proved(tmp_path, name):
    rows = check_file(_lemmas(tmp_path, VACUOUS[name]), "exact", timeout_s=3.0)
    assert rows[0]["status"] == "vacuous", rows[0]
    assert "no state meets" in rows[0]["reason"]
    assert not verdict_ok(rows[0])  # `expect proved` (the default) is not met


def test_a_vacuous_lemma_fails_the_cli_and_its_json_is_strict(tmp_path, capsys):
    path = _lemmas(tmp_path, VACUOUS["assume_negative_speed"] + """
lemma nan_in_replay { for o in O  assume o.a_brake == 0 [m/s^2] and o.v == 0 [m/s] and o.vehicle
  show ego.v > 1000 [m/s] }""")
    assert main(["check", path, "--model", "exact", "--json"]) == 1
    out = capsys.readouterr().out.splitlines()

    def refuse(token):
        raise ValueError(f"not strict JSON: {token}")

    rows = [json.loads(line, parse_constant=refuse) for line in out]
    assert [r["status"] for r in rows] == ["vacuous", "counterexample"]


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_a_timeout_that_is_not_a_positive_finite_number_is_refused(tmp_path, capsys, value):
    path = _lemmas(tmp_path, "lemma l { show ego.v >= 0 [m/s] }")
    assert main(["check", path, "--timeout", value]) == 2
    assert "--timeout" in capsys.readouterr().err


# ---- audit 2026-12-15, finding 3: a `for` statement about the world holds when its set is empty too
EMPTY_SET = {
    # true of every O with a member, which is all a generic member sees
    "for_world_statement": "lemma for_world_statement { for o in O  show not empty(O) }",
    "for_world_count": "lemma for_world_count { for o in O  show count(O) >= 1 }",
}


@pytest.mark.parametrize("name", sorted(EMPTY_SET))
def test_a_for_statement_about_the_world_is_checked_on_an_empty_set(tmp_path, name):
    rows = check_file(_lemmas(tmp_path, EMPTY_SET[name]), "exact", timeout_s=3.0)
    _assert_sound(rows)
    assert rows[0]["status"] == "counterexample" and rows[0]["case"].startswith("O is empty"), rows[0]


def test_a_for_lemma_true_on_an_empty_set_stays_proved(tmp_path):
    text = "lemma bounded { for o in O  show ego.v >= 0 [m/s] }"
    row = check_file(_lemmas(tmp_path, text), "exact", timeout_s=3.0)[0]
    assert row["status"] == "proved" and any("also when O is empty" in a for a in row["assumptions"])


def test_a_for_invariant_is_refuted_by_a_trace_on_an_empty_set(tmp_path):
    """docs/audit/2026-12-15/a01: the audit's minimal world, whose controller brakes on an empty O and
    whose rule `brake_on_empty` then is 1 > 0; with a member in O the invariant holds."""
    world = Path(__file__).resolve().parents[2] / "docs" / "audit" / "2026-12-15" / "w.rb"
    (tmp_path / "w.rb").write_text(world.read_text())
    path = tmp_path / "a01.rb"
    path.write_text('include "w.rb"\n'
                    'invariant inv_for { for o in O  init ego.v == 0 [m/s]  show ego.v == 0 [m/s] }\n')
    rows = check_file(str(path), "exact", timeout_s=3.0)
    _assert_sound(rows)
    assert rows[0]["status"] == "counterexample" and rows[0]["case"].startswith("O is empty"), rows[0]
    assert rows[0]["trace"][0]["rules"]["brake_on_empty"] > 0


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e999"])
def test_a_parameter_fixed_to_a_value_that_is_not_finite_is_refused(tmp_path, capsys, value):
    """audit 2026-12-15, finding 5: parameters are finite reals; `v_lim - v_lim == 0` at v_lim = inf is nan."""
    path = _lemmas(tmp_path, "lemma l { show v_lim - v_lim == 0 [m/s] }")
    assert main(["check", path, "--model", "exact", "--param", f"v_lim={value}"]) == 2
    assert "finite" in capsys.readouterr().err
    row = check_file(path, "exact", timeout_s=3.0)[0]
    assert row["status"] == "proved" and any("finite real" in a for a in row["assumptions"])


KMH_WORLD = """param dt = 0.1 s where dt > 0
param v_lim = 50 km/h where v_lim > 0
world {
  ego { v: float km/h  a: float m/s^2 }
  object { d: float m  v: float km/h }
}
set O = objects
rule fast = max(0, ego.v - v_lim)
controller c = if ego.v > 10 [m/s] then -1 [m/s^2] else 1 [m/s^2]
rulebook b { fast }
"""


def test_a_replay_in_a_scaled_unit_world_is_not_scaled_twice(tmp_path):
    """audit 2026-12-15, finding 14: z3's model is SI; the replay feeds the compiled rulebook the
    declared units (km/h), so 20 m/s is 72 km/h, where the controller brakes."""
    path = tmp_path / "kmh.rb"
    path.write_text(KMH_WORLD + """
lemma accelerates_at_72 { assume ego.v == 20 [m/s]  show ego.a > 0 [m/s^2] }
lemma fast_zero { assume ego.v <= 49.9 [km/h]  show fast == 0 }
""")
    rows = {r["lemma"]: r for r in check_file(str(path), "exact", timeout_s=3.0, params={"v_lim": 50 / 3.6})}
    row = rows["accelerates_at_72"]
    assert row["status"] == "counterexample" and row["replay"]["confirmed"] and row["replay"]["ego.a"] == -1.0
    assert rows["fast_zero"]["status"] == "proved"
    free = check_file(str(path), "exact", timeout_s=3.0)  # v_lim symbolic: 1 m/s is allowed
    cex = {r["lemma"]: r for r in free}["fast_zero"]
    assert cex["status"] == "counterexample" and cex["replay"]["confirmed"]
    v, lim = cex["counterexample"]["ego.v"], cex["counterexample"]["param.v_lim"]
    assert abs(cex["replay"]["fast"] - max(0.0, v - lim)) < 1e-9  # SI throughout, scaled once


# ---- audit 2026-12-15, findings 9, 12, 13: clear errors and honest records instead of internal errors
SCHEMA_BAD = {
    "ego_v_bool": ("ego { v: bool  a: float m/s^2 }  object { d: float m  v: float m/s }", "`ego.v`"),
    "ego_v_length": ("ego { v: float m  a: float m/s^2 }  object { d: float m  v: float m/s }", "`ego.v`"),
    "obj_d_time": ("ego { v: float m/s  a: float m/s^2 }  object { d: float s  v: float m/s }", "`object.d`"),
}


@pytest.mark.parametrize("name", sorted(SCHEMA_BAD))
def test_a_world_whose_stepped_fields_have_the_wrong_dimension_is_refused_by_name(tmp_path, name):
    world, field = SCHEMA_BAD[name]
    path = tmp_path / "schema.rb"
    path.write_text(f"param dt = 0.1 s where dt > 0\nworld {{ {world} }}\nset O = objects\nrule r = 0\n"
                    "controller c = 0 [m/s^2]\nrulebook b { r }\nlemma l { show dt > 0 [s] }\n")
    with pytest.raises(RulebookError, match=field) as err:
        check_file(str(path), "exact")
    assert err.value.span is not None and err.value.span.line == 2


def test_a_member_read_inside_a_sum_is_encoded(tmp_path):
    """a21_outer_in_sum: the sum's terms read the lemma's member (KeyError 'o1' before)."""
    rows = check_file(_lemmas(tmp_path, """
lemma outer_in_sum { for o in O  show sum(max(0 [m], p.d - o.d) for p in O) >= 0 [m] }
lemma outer_in_sum_false { for o in O  show sum(p.d - o.d for p in O) >= 0 [m] }"""), "exact", timeout_s=3.0)
    assert [r["status"] for r in rows] == ["proved", "counterexample"]
    assert rows[1]["replay"]["confirmed"]


FROZEN_WORLD = """param dt = 0.1 s where dt > 0
world {
  ego { v: float m/s  a: float m/s^2  x: float m }
  object { d: float m  v: float m/s  lat: float m }
}
set O = objects where abs(o.lat) < 1.5 [m]
rule r = 0
controller c = 0 [m/s^2]
rulebook b { r }
"""


def test_fields_the_step_holds_constant_are_said_and_falsification_runs(tmp_path):
    path = tmp_path / "frozen.rb"
    path.write_text(FROZEN_WORLD + "lemma ego_x { assume ego.v == 10 [m/s]  show next(ego.x) == ego.x }\n"
                    "invariant standing { init ego.v == 0 [m/s]  show ego.v == 0 [m/s] }\n")
    rows = check_file(str(path), "exact", timeout_s=3.0, falsify_n=5)
    assert rows[0]["status"] == "proved"
    assert any("held constant" in a and "ego.x" in a for a in rows[0]["assumptions"])
    # an invariant's falsification starts from `init` (a16: it reported a failure from any state)
    assert rows[1]["status"] == "proved" and rows[1]["falsify"]["failure"] is None
    assert rows[1]["falsify"]["steps_checked"] > 0


@pytest.mark.parametrize("statement", ["show next(ego.travel) == ego.travel",
                                       "for o in O  assume o.acc == 1 [m/s^2]  show next(o.acc) == o.acc"])
def test_next_of_a_step_quantity_is_refused_like_next_of_next(tmp_path, statement):
    """audit 2026-12-15, finding 10: next(o.acc) was o.acc itself, and `next(o.acc) == o.acc` proved."""
    path = _lemmas(tmp_path, f"lemma l {{ {statement} }}")
    with pytest.raises(RulebookError, match="belong to the step") as err:
        check_file(path, "exact", timeout_s=3.0)
    assert err.value.span is not None


def test_a_proof_says_that_float_rounding_is_not_modelled(tmp_path, capsys):
    """`(v + 1) - v == 1` holds in the reals and fails in float64 at v = 1e16 (audit finding 8): the checker
    proves it, so every row and the table must say that its arithmetic is the reals, without rounding."""
    path = tmp_path / "rounding.rb"
    (tmp_path / "paper.rb").write_text(RULES.read_text())
    path.write_text('include "paper.rb"\nlemma cancel { show (ego.v + 1 [m/s]) - ego.v == 1 [m/s] }\n')
    row = check_file(str(path), "exact", timeout_s=5.0)[0]
    assert row["status"] == "proved" and "rounding" in row["arithmetic"] and "not modelled" in row["arithmetic"]
    v = 1e16
    assert (v + 1.0) - v != 1.0  # the float64 counterexample the words must cover
    assert main(["check", str(path), "--model", "exact"]) == 0
    assert "rounding and overflow are not modelled" in capsys.readouterr().out


def test_a_violation_at_the_boundary_is_a_counterexample_not_unknown(tmp_path):
    """`show ego.v > 0` is false at ego.v = 0 exactly: within the replay's rounding tolerance, so it used to be
    `unknown` (audit finding 19); the float64 replay violates it exactly, which is the language's own semantics."""
    path = tmp_path / "boundary.rb"
    (tmp_path / "paper.rb").write_text(RULES.read_text())
    path.write_text('include "paper.rb"\nlemma v_pos { show ego.v > 0 [m/s] }\n'
                    'lemma v_nonneg { show ego.v >= 0 [m/s] }\n')
    rows = {r["lemma"]: r for r in check_file(str(path), "exact", timeout_s=5.0)}
    assert rows["v_pos"]["status"] == "counterexample" and rows["v_pos"]["counterexample"]["ego.v"] == 0.0
    assert rows["v_pos"]["replay"]["confirmed"] and "exactly" in rows["v_pos"]["replay"]["note"]
    assert rows["v_nonneg"]["status"] == "proved"
