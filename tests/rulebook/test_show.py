"""`rulebook show` prints the scored formula: its display form evaluates to the reference's scores, and
its LaTeX parses with matplotlib's mathtext."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rulebook
from rulebook import ir
from rulebook.api import Rulebook
from rulebook.backends.reference import states_from_world
from rulebook.backends.sympy_backend import display, evaluate_display, latex
from rulebook.world import validate_world
from tests.profiles import examples
from tests.rulebook.worlds import params, worlds

RULE_FILES = sorted(str(p) for p in [*Path("rules").rglob("*.rb"), *Path("proofs").rglob("*.rb")])

# The issue's display bugs: each was printed as a different formula than the one scored.
SCHEMA = """world { ego { v: float m/s } object { d: float m  kind: enum(car, truck)  vru: bool } }
param d_zone = 5 m
set ahead = objects where o.d > 0 [m]
set vru = p in objects where p.vru
"""
ISSUE_RULES = {
    "filtered": 'rule filtered = if all(o.d > d_zone for o in ahead if o.kind == "truck") then 0 else 1',
    "nested": "rule nested = sum(min(abs(p.d - o.d) for p in vru) for o in ahead) / 1 [m]",
    "chain": "rule chain = if ego.v > 3 [m/s] then 1 elif ego.v > 1 [m/s] then 2 else 0",
    "shadow": "rule shadow = sum(sum(o.d - 1 [m] for o in ahead) for o in vru) / 1 [m] + 100",
    "under_score": "rule under_score = count(o.d < 2 [m] for o in objects if not o.vru) + count(ahead)",
    "order": "rule order = max(0, 3 - (2 - ego.v / 1 [m/s]) - 1 + 2 ^ 3 ^ 0.5)",
}
ISSUE_FILE = (SCHEMA + "\n".join(ISSUE_RULES.values())
              + "\nrulebook { filtered > nested, shadow; chain > order, under_score }\n")


def _programs():
    out = {path: rulebook.compile_file(path) for path in RULE_FILES}
    out["<issue>"] = rulebook.loads(ISSUE_FILE, verify=False).program
    return out


PROGRAMS = _programs()


def _reads_other_states(program, root) -> bool:
    """A temporal operator in the root or a definition it uses: its display form has no one-state value
    (evaluate_display refuses it by name; tests/rulebook/test_temporal_language.py)."""
    return any(isinstance(n, ir.TEMPORAL_KINDS) for n in ir.walk_with_defs(root, program))


def _agree(program, book, world) -> None:
    roots = [*(r.body for r in program.rules), *(c.body for c in program.controllers)]
    roots = [r for r in roots if not _reads_other_states(program, r)]
    shown = [display(program, root) for root in roots]
    for state in states_from_world(validate_world(program, world), program):
        for root, form in zip(roots, shown):
            expected = float(book._reference.eval(root, state))
            got = float(evaluate_display(program, form, book.params, state))
            assert (math.isnan(expected) and math.isnan(got)) or got == pytest.approx(expected, rel=1e-12,
                                                                                       abs=1e-12), form


@pytest.mark.parametrize("path", sorted(PROGRAMS))
def test_the_display_form_of_every_rule_evaluates_to_the_scored_value(path):
    """Every rule and controller of every shipped file (and the issue's rules): the display form, computed
    from the sympy tree alone, equals the reference interpreter on random worlds and parameters."""
    program = PROGRAMS[path]

    @settings(max_examples=examples(0.6), deadline=None)
    @given(data=st.data())
    def check(data):
        book = Rulebook(program, data.draw(params(program)))
        _agree(program, book, data.draw(worlds(program, max_states=3, max_objects=3)))

    check()


def test_the_issue_displays_keep_filters_variables_and_branches():
    program = PROGRAMS["<issue>"]
    shown = {r.name: latex(program, r.body) for r in program.rules}
    assert r"\mathrm{kind}_{o} = \mathrm{truck}" in shown["filtered"]  # the filter is there
    assert r"\left|d_{p} - d_{o}\right|" in shown["nested"]  # two variables, not one
    assert shown["chain"].count(r"\mathrm{if}") == 2 and r"\mathrm{otherwise}" in shown["chain"]
    assert "o'" in shown["shadow"]  # a shadowing variable is told apart
    assert r"\neg \mathrm{vru}_{o}" in shown["under_score"]


def _mathtext_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line and not line.startswith("%")]


@pytest.mark.parametrize("path", RULE_FILES)
def test_show_latex_parses_with_mathtext(path, capsys):
    from matplotlib.mathtext import MathTextParser

    from rulebook.cli import main

    assert main(["show", path, "--latex"]) == 0
    lines = _mathtext_lines(capsys.readouterr().out)
    assert lines
    parser = MathTextParser("agg")
    for line in lines:
        assert "_" not in line.replace(r"\_", "").replace("_{", ""), line  # names escaped
        parser.parse(f"${line}$")


def test_issue_latex_parses_and_priority_chains_stay_apart(tmp_path, capsys):
    from matplotlib.mathtext import MathTextParser

    from rulebook.cli import main

    path = tmp_path / "issue.rb"
    path.write_text(ISSUE_FILE)
    assert main(["show", str(path), "--latex"]) == 0
    parser = MathTextParser("agg")
    for line in _mathtext_lines(capsys.readouterr().out):
        parser.parse(f"${line}$")
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "filtered > nested, shadow; chain > order, under_score" in out


def test_show_of_forty_chained_per_object_defs_is_short_and_says_it_is_not_printed(tmp_path, capsys):
    """Audit 2026-12-15 #11 (h/od40.rb): the inlined formula has 2^40 terms; `show` printed it
    (exponential time and output). It now says the formula is too long instead of printing it."""
    from rulebook.cli import main

    defs = ["def f0(o) = o.d"] + [f"def f{i}(o) = f{i - 1}(o) + f{i - 1}(o)" for i in range(1, 41)]
    path = tmp_path / "od40.rb"
    path.write_text("world { ego { v: float m/s } object { d: float m } }\n" + "\n".join(defs)
                    + "\nrule r = max(0, sum(f40(o) for o in objects)) / 1 [m]\n")
    for flags in ([], ["--latex"]):
        assert main(["show", *flags, str(path)]) == 0
        out = capsys.readouterr().out
        assert len(out) < 5_000 and "not printed" in out and "od40.rb" in out


def test_show_prints_parameters_in_their_declared_unit_and_every_named_set(capsys):
    """Audit 2026-12-15 #17 (s/kmh_show.rb): `gap | 100 | km` for 0.1 km, and sets never printed."""
    from rulebook.cli import main

    assert main(["show", "docs/audit/2026-12-15/s/kmh_show.rb"]) == 0
    out = capsys.readouterr().out
    rows = {line.split("│")[1].strip(): [c.strip() for c in line.split("│")[2:5]]
            for line in out.splitlines() if line.startswith("│")}
    assert rows["gap"] == ["0.1", "km", "100"]
    assert rows["v_lim"] == ["50", "km/h", "13.8889"]
    assert "set FAR = o in objects where o.d > 5 and o.d > 2*gap" in out
    assert "numbers in the formulas below are SI" in out and "[km/h]" in out
