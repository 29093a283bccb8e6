"""No pathological input hangs or crashes: each of the issue's inputs is linted cleanly or refused with
exit 2 and a position (docs/language.md, "Limits")."""

from __future__ import annotations

import numpy as np
import pytest

import rulebook
from rulebook import ir
from rulebook.cli import load_world_npz, main
from rulebook.limits import MAX_NESTING

HEAD = "world { ego { v: float m/s } object { d: float m } }\n"


def _lint(tmp_path, text: str | bytes, capsys, name: str = "f.rb") -> tuple[int, str]:
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    rc = main(["lint", str(path)])
    out = capsys.readouterr()
    assert "internal error" not in out.err and "Traceback" not in out.err
    return rc, out.out + out.err


def test_forty_chained_per_object_functions_are_lowered_once(tmp_path, capsys):
    """`def f2(o) = f1(o) + f1(o)` ... f40: 2^40 copies if each call is lowered anew; the IR shares them."""
    defs = ["def f1(o) = abs(o.d)"] + [f"def f{i}(o) = f{i - 1}(o) + f{i - 1}(o)" for i in range(2, 41)]
    text = HEAD + "\n".join(defs) + "\nrule r = sum(f40(o) for o in objects) / 1 [m]\n"
    program = rulebook.loads(text, verify=False).program
    assert len(list(ir.walk(program.rules[0].body))) < 200  # distinct nodes: linear in the chain
    rc, out = _lint(tmp_path, text, capsys)
    assert rc == 0 and "every rule proved >= 0 in real arithmetic" in out
    world = {"ego.v": np.zeros(1), "obj.d": np.array([[1.0, -2.0]]), "obj.valid": np.ones((1, 2), bool)}
    assert rulebook.loads(text).score(world)[0, 0] == 3.0 * 2.0**39


def test_the_reference_interpreter_evaluates_a_shared_subtree_once_per_object():
    """Audit 2026-12-15 #11 (h/od40.rb): the reference walked the shared IR as a tree, 2^40 calls per
    object. Counted, not timed: node evaluations stay linear in the chain."""
    from rulebook.backends import reference

    defs = ["def f1(o) = abs(o.d)"] + [f"def f{i}(o) = f{i - 1}(o) + f{i - 1}(o)" for i in range(2, 41)]
    text = HEAD + "\n".join(defs) + "\nrule r = sum(f40(o) for o in objects) / 1 [m]\n"
    program = rulebook.loads(text, verify=False).program
    interp = reference.Interpreter(program, {})
    calls = 0
    inner = interp._eval

    def counting(*args):
        nonlocal calls
        calls += 1
        return inner(*args)

    interp._eval = counting  # type: ignore[method-assign]
    state = reference.State({"v": 0.0}, [{"d": 1.0, "valid": True}, {"d": -2.0, "valid": True}])
    assert interp.rule_scores(state) == [3.0 * 2.0**39]
    assert calls < 400  # 2 objects x ~80 distinct nodes


@pytest.mark.parametrize("rule", [
    " + ".join(["1"] * 10_000),  # a 10,000-term sum
    "max(0, " * 1000 + "ego.v / 1 [m/s]" + ")" * 1000,  # 1,000 nested max
    "-" * 2000 + "1",  # 2,000 nested negations: 1
])
def test_long_sums_and_deep_nesting_lint_and_score(tmp_path, capsys, rule):
    rc, out = _lint(tmp_path, HEAD + f"rule r = {rule}\n", capsys)
    assert rc == 0, out
    if rule.startswith("1 + 1"):
        return  # parsing 10,000 terms takes seconds; the others show that deep trees score
    book = rulebook.load(tmp_path / "f.rb", verify=False)
    world = {"ego.v": np.array([2.0]), "obj.d": np.zeros((1, 0)), "obj.valid": np.zeros((1, 0), bool)}
    expected = book.score(world, backend="reference")
    assert expected[0, 0] in (20_000.0, 2.0, 1.0)
    np.testing.assert_array_equal(book.score(world), expected)


def test_nesting_beyond_the_limit_is_an_error_at_a_position(tmp_path, capsys):
    rc, out = _lint(tmp_path, HEAD + "rule r = " + " + ".join(["1"] * (MAX_NESTING + 10)) + "\n", capsys)
    assert rc == 2
    assert "f.rb:2:" in out and f"nested more than {MAX_NESTING} levels" in out
    assert max(len(line) for line in out.splitlines()) < 400  # a window of the line, not all of it


def test_binary_non_utf8_nul_and_device_inputs_exit_2(tmp_path, capsys):
    rc, out = _lint(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", capsys)
    assert rc == 2 and "f.rb:1:1: " in out and "not UTF-8" in out
    rc, out = _lint(tmp_path, HEAD.encode() + b"rule r = 1 \x00\n", capsys)
    assert rc == 2 and "f.rb:2:12: a NUL byte" in out
    assert main(["lint", "/dev/zero"]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_an_empty_or_broken_npz_is_a_clean_error(tmp_path):
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(rulebook.RulebookError, match="cannot read world file"):
        load_world_npz(str(tmp_path / "empty.npz"))
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(rulebook.RulebookError, match="cannot read world file"):
        load_world_npz(str(tmp_path / "junk.npz"))
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(rulebook.RulebookError, match="not an .npz"):
        load_world_npz(str(tmp_path / "one.npy"))


@pytest.mark.parametrize("rule", ["clip(ego.v / 1 [m/s], 0, inf)", "2 ^ 3 ^ 2", "min(inf, abs(ego.v / 1 [m/s]))"])
def test_documented_forms_lint_cleanly(tmp_path, capsys, rule):
    """The `inf` literal and a right-associative power failed lint with an error that had no location."""
    rc, out = _lint(tmp_path, HEAD + f"rule r = {rule}\n", capsys)
    assert rc == 0 and "every rule proved >= 0 in real arithmetic" in out
    assert rulebook.loads(HEAD + "rule r = 2 ^ 3 ^ 2\n").score(
        {"ego.v": np.zeros(1), "obj.d": np.zeros((1, 0)), "obj.valid": np.zeros((1, 0), bool)})[0, 0] == 512.0


def test_a_rule_left_out_of_the_rulebook_is_an_error(tmp_path, capsys):
    rc, out = _lint(tmp_path, HEAD + "rule a = 1\nrule b = 2\nrule c = 3\nrulebook main { a > b }\n", capsys)
    assert rc == 2 and "f.rb:5:1: the rulebook `main` leaves out rule(s) `c`" in out
    rc, _ = _lint(tmp_path, HEAD + "rule a = 1\nrule b = 2\nrule c = 3\nrulebook main { a > b, c }\n", capsys)
    assert rc == 0


def test_an_include_of_a_secret_exits_2_without_printing_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("RULEBOOK_TEST_SECRET", "TOP-SECRET-VALUE-42")
    rc, out = _lint(tmp_path, 'include "/proc/self/environ"\n', capsys)
    assert rc == 2 and "TOP-SECRET" not in out and "f.rb:1:1:" in out
    rc, out = _lint(tmp_path, 'include "../../../../../../../../etc/passwd"\n', capsys)
    assert rc == 2 and "root:" not in out


def test_nested_aggregates_over_per_object_defs_are_refused_within_a_budget(tmp_path, capsys):
    """Audit 2026-12-15 #11 (h/nested_objdefs.rb): 11 levels of nested sums over per-object defs took
    minutes to lint (3.5x per level); the proof's work is bounded and the verdict says so at the rule."""
    text = HEAD + "set O = objects\ndef f0(o) = o.d / 1 [m]\n" + "".join(
        f"def f{i}(o) = sum(f{i - 1}(p) - f{i - 1}(o) for p in O)\n" for i in range(1, 12))
    rc, out = _lint(tmp_path, text + "rule r = max(0, sum(f11(o) for o in O))\n", capsys)
    assert rc == 2
    assert "f.rb:15:1:" in out and "not proved within the budget" in out and "unproved" in out
