"""The parser: positions, carets, and no traceback for any input (fuzzed)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark

import rulebook
from rulebook.syntax import _parser, parse_file, parse_text
from tests.profiles import examples

POSITION = re.compile(r"^\S+:\d+:\d+: ", re.M)


@pytest.mark.parametrize(
    "text, line, col, expected",
    [
        ("rule x = (1 +", 1, 14, "expected"),
        ("rule x = 1 $ 2", 1, 12, "unexpected character"),
        ("param a = 3 m/s^2 where", 1, 24, "end of file"),
        ("world { ego { v: float } }", 1, 24, "unexpected"),
        ("rule x over mean = 1", 1, 13, "`sum` or `max`"),
        ("\n\nrule = 3", 3, 6, "expected a name"),
    ],
)
def test_syntax_errors_have_position_and_caret(text, line, col, expected):
    """A syntax error names file:line:col, shows the line and a caret under the column."""
    with pytest.raises(rulebook.RuleSyntaxError) as info:
        parse_text(text, "f.rb")
    message = str(info.value)
    assert message.startswith(f"f.rb:{line}:{col}: ")
    assert expected in message
    caret_line = message.splitlines()[-1]
    assert caret_line.index("^") == 4 + col - 1


def test_include_is_relative_to_the_including_file(tmp_path):
    """`include` resolves next to the file that includes it, not the working directory."""
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "schema.rb").write_text("world { ego { v: float m/s } }\n")
    (tmp_path / "sub" / "main.rb").write_text('include "schema.rb"\nrule fast = max(0, ego.v - 10 [m/s])\n')
    book = rulebook.load(tmp_path / "sub" / "main.rb")
    assert book.rule_names == ("fast",)


def test_include_cycle_and_missing_file_are_errors(tmp_path):
    (tmp_path / "a.rb").write_text('include "b.rb"\n')
    (tmp_path / "b.rb").write_text('include "a.rb"\n')
    with pytest.raises(rulebook.RuleSyntaxError, match="include cycle"):
        parse_file(tmp_path / "a.rb")
    (tmp_path / "c.rb").write_text('include "nope.rb"\n')
    with pytest.raises(rulebook.RuleSyntaxError, match="not found"):
        parse_file(tmp_path / "c.rb")


def _must_fail_cleanly(text: str) -> None:
    try:
        rulebook.loads(text, verify=False, name="fuzz.rb")
    except rulebook.RulebookError as e:
        message = str(e)
        # every rejection of program text names a place, except whole-program facts
        if isinstance(e, rulebook.RuleSyntaxError | rulebook.RuleNameError | rulebook.RuleTypeError
                      | rulebook.UnitError | rulebook.PriorityError):
            assert POSITION.match(message), message


GRAMMAR = _parser()


@settings(max_examples=examples(3))
@given(from_lark(GRAMMAR, start="start"))
def test_generated_programs_never_raise_a_traceback(text):
    """Programs drawn from the grammar itself parse, or are rejected with a positioned error."""
    _must_fail_cleanly(text)


REAL = [p.read_text() for p in sorted(Path("rules").rglob("*.rb"))]


@settings(max_examples=examples(4))
@given(st.sampled_from(REAL), st.data())
def test_mutated_rule_files_never_raise_a_traceback(source, data):
    """Real rule files with characters deleted, inserted or swapped: errors, never tracebacks."""
    text = source
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, max(0, len(text) - 1)))
        kind = data.draw(st.sampled_from(["delete", "insert", "swap", "cut"]))
        if kind == "delete":
            text = text[:i] + text[i + 1:]
        elif kind == "insert":
            piece = data.draw(st.sampled_from([*'()+-*/^<>=,.{}[]#"x0 \n', "if", "sum", "o."]))
            text = text[:i] + piece + text[i:]
        elif kind == "swap" and i + 1 < len(text):
            text = text[:i] + text[i + 1] + text[i] + text[i + 2:]
        else:
            text = text[:i]
    _must_fail_cleanly(text)


# ---------------------------------------------------------------- includes are confined

SECRET = "TOP-SECRET-VALUE-42"


def _refused_without_content(main: Path, fragment: str, include_paths=()) -> str:
    with pytest.raises(rulebook.RulebookError) as info:
        parse_file(main, include_paths)
    message = str(info.value)
    assert fragment in message, message
    assert SECRET not in message
    return message


def test_absolute_and_escaping_includes_are_refused_without_printing_the_file(tmp_path, monkeypatch):
    """`include "/proc/self/environ"` and `../../etc/passwd` are refused; nothing of the target is shown."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RULEBOOK_TEST_SECRET", SECRET)
    (tmp_path / "a.rb").write_text('include "/proc/self/environ"\n')
    _refused_without_content(tmp_path / "a.rb", "absolute path")
    (tmp_path / "b.rb").write_text('include "../../../../../../etc/passwd"\n')
    _refused_without_content(tmp_path / "b.rb", "only `.rb`")
    outside = tmp_path.parent / f"{tmp_path.name}-outside"
    outside.mkdir()
    (outside / "secret.rb").write_text(SECRET + "\n")
    (tmp_path / "c.rb").write_text(f'include "../{outside.name}/secret.rb"\n')
    _refused_without_content(tmp_path / "c.rb", "outside the include roots")
    # --include-path makes the directory a root: then the file is read (and its syntax error shown)
    with pytest.raises(rulebook.RuleSyntaxError):
        parse_file(tmp_path / "c.rb", [outside])


def test_symlinks_out_non_regular_and_non_rb_files_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    outside = tmp_path.parent / f"{tmp_path.name}-out2"
    outside.mkdir()
    (outside / "secret.rb").write_text(SECRET + "\n")
    (tmp_path / "link.rb").symlink_to(outside / "secret.rb")
    (tmp_path / "a.rb").write_text('include "link.rb"\n')
    _refused_without_content(tmp_path / "a.rb", "outside the include roots")
    (tmp_path / "secret.txt").write_text(SECRET)
    (tmp_path / "txt.rb").symlink_to(tmp_path / "secret.txt")
    (tmp_path / "b.rb").write_text('include "txt.rb"\n')
    _refused_without_content(tmp_path / "b.rb", "not a `.rb`")
    (tmp_path / "dir.rb").mkdir()
    (tmp_path / "c.rb").write_text('include "dir.rb"\n')
    _refused_without_content(tmp_path / "c.rb", "not a regular file")
    os.mkfifo(tmp_path / "fifo.rb")
    (tmp_path / "d.rb").write_text('include "fifo.rb"\n')
    _refused_without_content(tmp_path / "d.rb", "not a regular file")


def test_a_shared_schema_included_twice_is_read_once(tmp_path):
    """A diamond: two files include the same schema; the program has one world and both rules."""
    (tmp_path / "schema.rb").write_text("world { ego { v: float m/s } }\n")
    (tmp_path / "fast.rb").write_text('include "schema.rb"\nrule fast = max(0, ego.v - 10 [m/s])\n')
    (tmp_path / "slow.rb").write_text('include "schema.rb"\nrule slow = max(0, 1 [m/s] - ego.v)\n')
    (tmp_path / "main.rb").write_text('include "fast.rb"\ninclude "slow.rb"\ninclude "fast.rb"\n')
    book = rulebook.load(tmp_path / "main.rb")
    assert book.rule_names == ("fast", "slow")


def test_the_paper_proof_file_includes_its_rules_from_the_working_directory():
    """proofs/paper.rb includes ../rules/paper.rb: inside the working directory (the repo root)."""
    program = rulebook.compile_file("proofs/paper.rb")
    assert "collision" in [r.name for r in program.rules]


# ---------------------------------------------------------------- what a rule file may be


def test_non_utf8_and_nul_bytes_are_errors_at_line_and_column(tmp_path):
    (tmp_path / "latin1.rb").write_bytes(b"# ok\nrule r = 1 # caf\xe9\n")
    with pytest.raises(rulebook.RuleSyntaxError) as info:
        parse_file(tmp_path / "latin1.rb")
    assert str(info.value).startswith(f"{tmp_path / 'latin1.rb'}:2:17: ")
    assert "not UTF-8" in str(info.value)
    (tmp_path / "nul.rb").write_bytes(b"rule r = 1\nrule s\x00 = 2\n")
    with pytest.raises(rulebook.RuleSyntaxError) as info:
        parse_file(tmp_path / "nul.rb")
    assert str(info.value).startswith(f"{tmp_path / 'nul.rb'}:2:7: a NUL byte")
    with pytest.raises(rulebook.RuleSyntaxError, match="NUL"):
        parse_text("rule r = 1 # \x00\n")


def test_a_file_over_the_size_limit_and_a_device_are_refused(tmp_path):
    from rulebook.syntax import MAX_FILE_BYTES

    (tmp_path / "big.rb").write_text("#" * (MAX_FILE_BYTES + 1))
    with pytest.raises(rulebook.RulebookError, match="at most"):
        parse_file(tmp_path / "big.rb")
    with pytest.raises(rulebook.RulebookError, match="not a regular file"):
        parse_file("/dev/zero")


def test_a_named_rule_file_that_links_out_is_refused_without_its_content(tmp_path, monkeypatch):
    """`rulebook lint rules/*.rb` on a checkout where rules/x.rb links to /proc/self/environ."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RULEBOOK_TEST_SECRET", SECRET)
    (tmp_path / "rules").mkdir()
    (tmp_path / "rules" / "x.rb").symlink_to("/proc/self/environ")
    _refused_without_content(tmp_path / "rules" / "x.rb", "a link to a file outside")
    (tmp_path / "rules" / "real.rb").write_text("rule r = 1\n")
    (tmp_path / "rules" / "alias.rb").symlink_to(tmp_path / "rules" / "real.rb")  # a link inside: fine
    assert len(parse_file(tmp_path / "rules" / "alias.rb")) == 1
