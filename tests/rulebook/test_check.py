"""`rulebook check`: small lemmas with known answers, replays, falsification, errors, the JSON contract."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import z3

import rulebook
from rulebook.api import resolve_params
from rulebook.check.engine import LemmaEncoder
from rulebook.check.models import MODELS
from rulebook.check.program import step_program
from rulebook.check.run import check_file, verdict_ok
from rulebook.check.solver import solve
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
    # the replayed command is the controller's (a_brake is symbolic: the model's value)
    assert wrong["replay"]["ego.a"] in (0.0, -wrong["counterexample"]["param.a_brake"])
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


def _paper_lemma1_without_its_steps(tmp_path) -> str:
    """The paper's Lemma 1 as one obligation: proofs/paper.rb's statement without its `cite` line."""
    path = tmp_path / "lemma1_alone.rb"
    rules = os.path.relpath(Path("rules/paper.rb").resolve(), tmp_path)  # an include is relative
    path.write_text(f"""include "{rules}"
lemma lemma1 {{
  for o in O
  assume collision == 0 and clearance == 0
  assume all(p.acc >= -p.a_brake for p in O)
  assume all(p.a_brake >= a_brake for p in O)
  assume all(p.v >= 0 for p in O)
  assume eps == 0
  show next(collision) == 0 and next(clearance) == 0
}}
""")
    return str(path)


def test_too_hard_is_unknown_within_its_timeout(tmp_path):
    """Lemma 1 as one obligation under the exact model is beyond z3 in 1 s per case: UNKNOWN, never a pass;
    and a timed-out solver process is replaced, so the next query is answered."""
    row = check_file(_paper_lemma1_without_its_steps(tmp_path), "exact", timeout_s=1.0)[0]
    assert row["status"] == "unknown" and "timeout" in row["reason"]
    assert row["time_s"] < 1.6 * row["queries"] + 2
    assert not verdict_ok(row)
    s = z3.Solver()
    x = z3.Real("x")
    s.add(x * x < 0)
    assert solve(s, 5.0).status == "unsat"


def test_a_session_outlives_a_query_past_its_limit():
    """A query past its limit kills the solver process; the next query of the lemma forks a fresh one."""
    import time

    from rulebook.check.solver import Session

    x = z3.Real("x")

    def make(key):  # runs in the forked process: the slow query blocks it past any z3 timeout
        if key == "slow":
            time.sleep(30)
        return [x * x < 0]

    with Session(make) as session:
        slow = session.ask("slow", 0.2)
        assert slow.status == "unknown" and "timeout" in slow.reason
        assert session.ask("fast", 5.0).status == "unsat"


def test_a_hard_query_runs_the_whole_portfolio_within_its_time():
    """A query no strategy and seed settles is `unknown` after its time, naming what was tried; a query one
    of them settles is answered (the portfolio does not stop at the first strategy's timeout)."""
    import time

    from rulebook.check.solver import SEEDS, STRATEGIES, _answer

    x, y, z = z3.Ints("x y z")  # Fermat's cubic case: no solver here decides it
    t0 = time.perf_counter()
    hard = _answer([x > 0, y > 0, z > 0, x * x * x + y * y * y == z * z * z], 600)
    assert hard.status == "unknown" and time.perf_counter() - t0 < 3.0
    assert all(name in hard.reason for name in STRATEGIES) and f"seeds {SEEDS[0]}-{SEEDS[-1]}" in hard.reason
    r = z3.Real("r")
    assert _answer([r * r == 2, r > 0], 600).status == "sat"
    # the seeds are global z3 settings: the portfolio leaves them at their defaults
    assert [z3.get_param(p) for p in ("smt.random_seed", "sat.random_seed", "nlsat.seed")] == ["0", "0", "0"]


def test_a_fresh_process_gives_the_paper_lemmas_their_verdicts():
    """The verdicts must not depend on what the process solved before: gap_kept and lemma1 (exact model) were
    `unknown` in a fresh `rulebook check` and proved only after other checks had run in the same process,
    because one strategy's luck on their hardest case depends on the seed and on z3's term order."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "rulebook", "check", "proofs/paper.rb", "--model", "exact",
                           "--timeout", "10", "--json"], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    assert {r["lemma"] for r in rows} >= {"gap_kept", "lemma1"}
    assert [(r["lemma"], r["status"]) for r in rows if not verdict_ok(r)] == [], done.stderr[-2000:]
    assert done.returncode == 0


def test_paper_lemmas_have_their_expected_verdicts_under_every_model():
    """proofs/paper.rb: Lemma 1 is proved under the exact model from its cited steps, refuted (with a replayed
    counterexample) under the others; every row has its expected verdict."""
    rows = [r for m in MODELS for r in check_file("proofs/paper.rb", m, timeout_s=5.0)]
    assert [r["lemma"] for r in rows if not verdict_ok(r)] == []
    lemma1 = {r["model"]: r for r in rows if r["lemma"] == "lemma1"}
    assert lemma1["exact"]["status"] == "proved"
    assert lemma1["semi-implicit"]["status"] == lemma1["euler"]["status"] == "counterexample"
    # under semi-implicit Euler, lead_stop_point is refuted, so lemma1 does not cite it there
    assert any("lead_stop_point` is not proved" in a for a in lemma1["semi-implicit"]["assumptions"])


def test_a_lemma_cites_only_what_is_proved_under_the_model(tmp_path):
    """Citing a refuted lemma would prove anything that follows from it: such a cite is left out."""
    path = _write(tmp_path, """
lemma wrong "refuted: it brakes only near objects" expect counterexample { show ego.a <= -1 [m/s^2] }
lemma from_wrong "follows from `wrong` alone" expect counterexample { cite wrong show ego.a <= -1 [m/s^2] }
""")
    rows = {r["lemma"]: r for r in check_file(path, "exact")}
    assert rows["from_wrong"]["status"] == "counterexample" and rows["from_wrong"]["replay"]["confirmed"]
    assert any("not cited" in a for a in rows["from_wrong"]["assumptions"])


def test_travel_is_each_body_s_distance_over_the_step(tmp_path):
    """`ego.travel` / `o.travel` follow the model: v*dt is the travel under Euler only, and a counterexample
    about travel replays through the numpy model."""
    path = _write(tmp_path, """
lemma gap_moves_with_travel { for o in O  show next(o.d) == o.d + o.travel - ego.travel }
lemma euler_travel expect counterexample "exact" "semi-implicit" { show ego.travel == ego.v * dt }
""")
    for m in MODELS:
        rows = {r["lemma"]: r for r in check_file(path, m)}
        assert rows["gap_moves_with_travel"]["status"] == "proved"
        euler = rows["euler_travel"]
        assert euler["status"] == ("proved" if m == "euler" else "counterexample"), m
        assert verdict_ok(euler)


def test_a_citing_lemma_is_proved_by_the_lean_query(tmp_path, monkeypatch):
    """With a cite, each case is first tried without the nonlinear definitions (here: the stopping
    distances); the cite suffices, so every case takes one query, and none of them holds a definition."""
    from rulebook.check.solver import Session

    asked: list[tuple[tuple, str]] = []
    ask = Session.ask

    def recording(self, key, timeout_s):
        asked.append((key, z3.And(*self.make(key)).sexpr()))
        return ask(self, key, timeout_s)

    monkeypatch.setattr(Session, "ask", recording)
    path = _write(tmp_path, """
lemma static_gap { for o in O  assume o.v == 0 and o.acc == 0  show next(o.d) <= o.d }
lemma static_gap_cited { for o in O  cite static_gap  assume o.v == 0 and o.acc == 0  show next(o.d) <= o.d + 1 [m] }
""")
    rows = {r["lemma"]: r for r in check_file(path, "exact")}
    assert rows["static_gap"]["status"] == rows["static_gap_cited"]["status"] == "proved"
    assert rows["static_gap_cited"]["queries"] == rows["static_gap"]["queries"]
    asked = [(key, text) for key, text in asked if key[0] != "premises"]  # the satisfiability of the premises
    n = len(asked) // 2
    assert len(asked) == 2 * n and n > 0
    assert [lean for (_, lean, _), _ in asked] == [False] * n + [True] * n
    definition = "(* stop!"  # stop * (-2 a) = v^2, the stopping distance's definition
    assert all(definition in text for _, text in asked[:n]) and not any(definition in text for _, text in asked[n:])


def test_equal_quotients_and_carried_fields_are_one_symbol():
    """The encoder shares a quotient that occurs twice (rule and lemma) and the fields a step carries over."""
    program = step_program(rulebook.compile_file("proofs/paper.rb"))
    enc = LemmaEncoder(program, resolve_params(program, {}), 1, generic=True)
    obj = enc.objects[0]
    assert obj["next:a_brake"] is obj["a_brake"] and obj["next:vehicle"] is obj["vehicle"]
    q1 = enc.divide(obj["v"] * obj["v"], 2 * obj["a_brake"])
    q2 = enc.divide(obj["v"] * obj["v"], 2 * obj["a_brake"])
    assert q1.eq(q2) and not q1.eq(enc.divide(obj["next:v"] * obj["next:v"], 2 * obj["a_brake"]))
    assert len(enc.definitions) == 2  # quotients by a variable are nonlinear definitions; by a constant, not
    enc.divide(obj["v"], z3.RealVal(2))
    assert len(enc.definitions) == 2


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
        ("rule moved = ego.travel", "no field `travel`"),  # a step's quantity: lemmas only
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
    assert row["status"] == "counterexample"
    assert row["counterexample"]["ego.a"] in (0.0, -row["counterexample"]["param.a_brake"])
    fixture = json.loads((tmp_path / "cex" / "lemmas.always_brakes.exact.json").read_text())
    assert fixture["replay"]["confirmed"] is True
    assert "rounding" in row["arithmetic"]


def test_a_saved_counterexample_is_strict_json(tmp_path):
    """`check --save` writes inf/nan as strings, never the non-JSON tokens Infinity / NaN."""
    from rulebook.check.run import save_fixture

    row = {"counterexample": {"v_max": float("inf"), "x": float("nan")}, "exact": {}, "replay": {"d": -1.0}}
    path = save_fixture(str(tmp_path), "f.rb", "l", "exact", row, {"v_lim": 20.0})
    text = path.read_text()
    assert "Infinity" not in text and "NaN" not in text
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON token {c}"))
    assert data["counterexample"] == {"v_max": "inf", "x": "nan"}


# ---------------------------------------------------------------- a robust engine (issue 11)
PAPER = Path(__file__).resolve().parents[2] / "rules" / "paper.rb"


def _paper_lemmas(tmp_path, body: str) -> str:
    path = tmp_path / "paper_lemmas.rb"
    (tmp_path / "paper.rb").write_text(PAPER.read_text())  # includes are relative, under the file's directory
    path.write_text(f'include "paper.rb"\n{body}\n')
    return str(path)


def test_nested_aggregates_and_an_if_inside_an_aggregate_give_verdicts_not_errors(tmp_path):
    """Nested aggregates stop at the object budget (UNKNOWN, quickly); a controller whose first `if` is
    inside an aggregate is decided without a case split."""
    path = _paper_lemmas(tmp_path, """
controller odd = clip(sum(if o.d < 10 [m] then -1 [m/s^2] else 0 [m/s^2] for o in O), -a_min, a_max)
lemma nested { show min(min(p.d - o.d for p in O) for o in O) <= 0 [m] }
lemma odd_limit { using odd  assume all(p.a_brake >= a_brake for p in O)  show ego.a <= a_max }
""")
    rows = {r["lemma"]: r for r in check_file(path, "exact", timeout_s=3.0)}
    assert rows["nested"]["status"] != "proved" and rows["nested"]["time_s"] < 30
    assert rows["odd_limit"]["status"] == "proved"


def test_a_world_without_the_models_fields_is_refused_by_name(tmp_path):
    path = tmp_path / "speed.rb"
    path.write_text("""param dt = 0.1 s where dt > 0
world { ego { speed: float m/s  a: float m/s^2 } object { d: float m  v: float m/s } }
rule fast = max(0, ego.speed - 20 [m/s])
controller c = 0 [m/s^2]
lemma l { show ego.speed >= 0 [m/s] }
""")
    with pytest.raises(rulebook.errors.RulebookError, match="`ego.v`"):
        check_file(str(path), "exact")


def test_a_nan_in_a_replay_marks_its_row_and_the_run_goes_on(tmp_path):
    path = _paper_lemmas(tmp_path, """
lemma nan_v_max { show v_max - v_max == 0 [m/s] }
lemma after_it { show ego.v >= 0 [m/s] }
""")
    rows = {r["lemma"]: r for r in check_file(path, "exact", timeout_s=3.0)}
    assert rows["nan_v_max"]["status"] == "counterexample" and "undefined" in rows["nan_v_max"]["case"]
    assert rows["after_it"]["status"] == "proved"


def test_an_undefined_value_is_placed_at_the_line_and_column_of_its_declaration(tmp_path):
    """`undefined: x/0 ... at FILE:LINE:COL`: the lemma that writes it, or (inside a def) the declaration
    that uses the def, named."""
    path = _paper_lemmas(tmp_path, """rule r_div = max(0, (ego.v - ego.v) / (ego.v - ego.v))
lemma div_in_lemma { show (ego.v / (ego.v - ego.v)) * 0 == 0 }
lemma min_in_def { show v_max - v_max == 0 [m/s] }
lemma div_in_rule { show r_div >= 0 }
rulebook with_r_div { collision > clearance > unnecessary_brake, progress, r_div }""")
    rows = {r["lemma"]: r for r in check_file(path, "exact", timeout_s=3.0)}
    assert rows["div_in_lemma"]["case"].endswith(f"undefined: x/0 in `(ego.v / (ego.v - ego.v))` at {path}:3:1 "
                                                 "(lemma `div_in_lemma`)")
    assert rows["min_in_def"]["case"].endswith(f"at {path}:4:1 (def `v_max`, used in lemma `min_in_def`)")
    assert rows["div_in_rule"]["status"] == "counterexample"
    assert rows["div_in_rule"]["replay"]["confirmed"] and "not a number" in rows["div_in_rule"]["replay"]["note"]


def test_parameters_are_symbolic_unless_fixed_and_the_record_says_which(tmp_path):
    path = _paper_lemmas(tmp_path, "lemma tau_dt { show tau >= dt }")
    free = check_file(path, "exact", timeout_s=3.0)[0]
    cex = free["counterexample"]
    assert free["status"] == "counterexample" and cex["param.tau"] < cex["param.dt"]
    assert any(a.startswith("parameters symbolic") for a in free["assumptions"])
    fixed = check_file(path, "exact", timeout_s=3.0, params={"tau": 1.0, "dt": 0.1})[0]
    assert fixed["status"] == "proved"
    assert "parameter tau = 1 (fixed)" in fixed["assumptions"] and fixed["params"]["fixed"] == {"tau": 1.0, "dt": 0.1}


def test_check_takes_include_path_like_lint(tmp_path, capsys, monkeypatch):
    """`check --include-path DIR` lets an include resolve into DIR; without it the include is refused (exit 2)."""
    monkeypatch.chdir(tmp_path)
    shared = tmp_path.parent / f"{tmp_path.name}-rules"
    shared.mkdir(exist_ok=True)
    (shared / "paper.rb").write_text(PAPER.read_text())
    work = tmp_path / "work"
    work.mkdir()
    (work / "l.rb").write_text(f'include "../../{shared.name}/paper.rb"\nlemma v_nonneg {{ show ego.v >= 0 [m/s] }}\n')
    assert main(["check", str(work / "l.rb"), "--model", "exact"]) == 2
    assert "outside the include roots" in capsys.readouterr().err
    assert main(["check", "--include-path", str(shared), str(work / "l.rb"), "--model", "exact", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["status"] == "proved"


def test_falsify_without_hypothesis_is_a_clear_error(tmp_path, capsys, monkeypatch):
    """hypothesis is the [check] extra: without it `--falsify` says what to install (exit 2), not a traceback."""
    import sys

    path = _paper_lemmas(tmp_path, "lemma v_nonneg { show ego.v >= 0 [m/s] }")
    monkeypatch.setitem(sys.modules, "hypothesis", None)  # `import hypothesis` raises ImportError
    assert main(["check", path, "--model", "exact", "--falsify", "3"]) == 2
    assert "rulebook-av[check]" in capsys.readouterr().err
