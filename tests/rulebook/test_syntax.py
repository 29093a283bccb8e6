"""The parser: positions, carets, and no traceback for any input (fuzzed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark

import rulebook
from rulebook.syntax import _parser, parse_file, parse_text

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


@settings(max_examples=300)
@given(from_lark(GRAMMAR, start="start"))
def test_generated_programs_never_raise_a_traceback(text):
    """Programs drawn from the grammar itself parse, or are rejected with a positioned error."""
    _must_fail_cleanly(text)


REAL = [p.read_text() for p in sorted(Path("rules").rglob("*.rb"))]


@settings(max_examples=400)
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
