"""Errors of the rulebook language: one root class, positions and a caret for everything in a file.

Every error that a user can cause derives from `RulebookError`. Errors about a place in a rule file
carry a `Span`; `str(error)` is then `file:line:col: message`, the source line and a caret, which is
what the CLI prints (it never prints a traceback).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Span:
    """A place in a source file (1-based line and column, as lark reports them)."""

    file: str
    line: int
    column: int
    end_line: int | None = None
    end_column: int | None = None

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


class RulebookError(Exception):
    """Root of every error a user can cause; `span` (may be None) says where."""

    def __init__(self, message: str, span: Span | None = None, source: str | None = None):
        super().__init__(message)
        self.message = message
        self.span = span
        self.source = source

    def __str__(self) -> str:
        if self.span is None:
            return self.message
        lines = [f"{self.span}: {self.message}"]
        text = self.source
        if text is None:
            text = _source_text(self.span.file)
        if text is not None:
            source_lines = text.splitlines()
            if 1 <= self.span.line <= len(source_lines):
                line = source_lines[self.span.line - 1].expandtabs(1)
                column = self.span.column
                width = 1
                if self.span.end_line == self.span.line and self.span.end_column:
                    width = max(1, self.span.end_column - self.span.column)
                if len(line) > _SHOWN_WIDTH:  # a window around the column, not a 100 kB line
                    start = max(0, column - 1 - _SHOWN_WIDTH // 2)
                    shown = line[start:start + _SHOWN_WIDTH]
                    prefix = "..." if start > 0 else ""
                    line = prefix + shown + ("..." if start + _SHOWN_WIDTH < len(line) else "")
                    column = column - start + len(prefix)
                    width = min(width, _SHOWN_WIDTH)
                lines.append("    " + line)
                lines.append("    " + " " * (column - 1) + "^" * width)
        return "\n".join(lines)


_SHOWN_WIDTH = 120  # characters of a source line an error shows


def _source_text(file: str) -> str | None:
    """The text of a rule file for a caret, or None: never a non-regular, huge or undecodable file."""
    try:
        path = Path(file)
        if not path.is_file() or path.stat().st_size > (1 << 20):
            return None
        return path.read_text(encoding="utf-8")
    except (OSError, ValueError):
        return None


class RuleSyntaxError(RulebookError, SyntaxError):
    """The text does not follow the grammar."""

    def __str__(self) -> str:  # SyntaxError has its own __str__; keep ours
        return RulebookError.__str__(self)


class RuleNameError(RulebookError, NameError):
    """An unknown or duplicate name."""


class RuleTypeError(RulebookError, TypeError):
    """A bool where a number is needed, a set where a value is needed, a wrong argument count..."""


class UnitError(RulebookError, ValueError):
    """Dimensional analysis failed (a length minus a speed)."""


class PriorityError(RulebookError, ValueError):
    """The rulebook's priority relation has a cycle or names an unknown rule."""


class ParamError(RulebookError, ValueError):
    """An unknown parameter, a bad override, or a value that breaks a constraint."""


class NonNegativityError(RulebookError, ValueError):
    """A rule's score can be negative: the message holds the counterexample."""


class WorldError(RulebookError, ValueError):
    """A world (dict of arrays) is missing a field, has a wrong shape or holds NaN/inf."""


class EvaluationError(RulebookError, ArithmeticError):
    """A rule evaluated to NaN on some state (e.g. 0/0 in a branch that was taken)."""


class BackendError(RulebookError, NotImplementedError):
    """A backend refuses an operation by name instead of compiling it wrongly."""


def did_you_mean(name: str, candidates: Iterable[object]) -> str:
    """' (did you mean `x`?)' for the closest candidate, or ''."""
    close = difflib.get_close_matches(name, sorted(str(c) for c in candidates), n=1, cutoff=0.6)
    return f" (did you mean `{close[0]}`?)" if close else ""
