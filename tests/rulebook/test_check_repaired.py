"""proofs/repaired.rb: under the exact model Lemmas 1-3 and the corollary proved for the repaired
controller (rules/repaired.rb) with symbolic parameters; Lemma 1 with 0 < eps <= d_0 refuted; Lemma 2
refuted without its margin hypothesis; under semi-implicit Euler the corollary refuted by a trace."""

from __future__ import annotations

from pathlib import Path

from rulebook.check.run import check_file, verdict_ok

ROOT = Path(__file__).resolve().parents[2]


def test_repaired_lemmas_and_corollary_are_proved_under_the_exact_model():
    rows = {r["lemma"]: r for r in check_file(str(ROOT / "proofs" / "repaired.rb"), "exact", timeout_s=10.0)}
    assert [n for n, r in rows.items() if not verdict_ok(r)] == []
    for name in ("lemma1", "lemma2", "lemma3", "speed_limit_kept", "corollary"):
        assert rows[name]["status"] == "proved", (name, rows[name]["reason"])
        assert rows[name]["objects"] == "any number of objects"
        assert any(a.startswith("parameters symbolic") for a in rows[name]["assumptions"])
    assert rows["lemma1_eps_margin"]["status"] == "counterexample" and rows["lemma1_eps_margin"]["replay"]["confirmed"]


def test_lemma2_needs_the_margin_hypothesis(tmp_path):
    path = tmp_path / "lemma2_no_margin.rb"
    (tmp_path / "repaired.rb").write_text((ROOT / "rules" / "repaired.rb").read_text())  # includes are relative
    path.write_text('''include "repaired.rb"
lemma lemma2_no_margin {
  for o in O
  assume collision == 0 and clearance == 0
  assume ego.v <= v_lim
  assume tau >= dt
  assume all(p.a_brake >= a_brake for p in O)
  show unnecessary_brake == 0
}
''')
    row = check_file(str(path), "exact", timeout_s=5.0)[0]
    assert row["status"] == "counterexample" and row["replay"]["confirmed"]
    assert row["replay"]["unnecessary_brake"] > 0


def test_the_repaired_corollary_is_refuted_by_a_trace_under_semi_implicit_euler():
    """Lemma 1 fails under semi-implicit Euler, and so does the corollary: a state meeting `init` from which
    a rule is > 0 after one step. No world of 1-2 objects held it within the search's time; the abstraction's
    model (a lead vehicle and a standing object closer than it) replays as one."""
    rows = {r["lemma"]: r for r in check_file(str(ROOT / "proofs" / "repaired.rb"), "semi-implicit", timeout_s=10.0)}
    assert [n for n, r in rows.items() if not verdict_ok(r)] == []
    row = rows["corollary"]
    assert row["status"] == "counterexample" and row["replay"]["confirmed"]
    assert row["trace"][0]["rules"] and all(v == 0 for v in row["trace"][0]["rules"].values())
    assert any(v > 0 for v in row["trace"][1]["rules"].values())
