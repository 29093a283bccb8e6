"""Parse tree -> syntax tree: frozen dataclasses that keep where each node came from.

`parse_file` reads a `.rb` file, resolves `include` relative to the including file, and returns the
declarations of all files in order. Nothing here knows types or units; `typecheck.py` does that.
A rule file can never run Python: the grammar has no escape hatch and nothing here evaluates text.
"""

from __future__ import annotations

import stat
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import lark
from lark import Lark, Token, Transformer, v_args

from rulebook.errors import RuleSyntaxError, Span
from rulebook.limits import MAX_NESTING, run_deep

# ---------------------------------------------------------------- units (syntax only)


@dataclass(frozen=True)
class UnitExpr:
    """A unit as written: factors (name, exponent); the name '1' is the dimensionless unit."""

    factors: tuple[tuple[str, int], ...]
    span: Span


# ---------------------------------------------------------------- expressions


@dataclass(frozen=True)
class Expr:
    span: Span


@dataclass(frozen=True)
class Number(Expr):
    value: float
    unit: UnitExpr | None = None


@dataclass(frozen=True)
class BoolLit(Expr):
    value: bool


@dataclass(frozen=True)
class StringLit(Expr):
    value: str


@dataclass(frozen=True)
class Name(Expr):
    id: str


@dataclass(frozen=True)
class Field(Expr):
    base: str
    name: str


@dataclass(frozen=True)
class Call(Expr):
    fn: str
    args: tuple[Expr, ...]


@dataclass(frozen=True)
class Aggregate(Expr):
    op: str
    body: Expr
    var: str
    set_name: str
    cond: Expr | None


@dataclass(frozen=True)
class Unary(Expr):
    op: str  # "neg" | "not"
    operand: Expr


@dataclass(frozen=True)
class Binary(Expr):
    op: str  # add sub mul div pow and or lt le gt ge eq ne
    left: Expr
    right: Expr


@dataclass(frozen=True)
class IfExpr(Expr):
    branches: tuple[tuple[Expr, Expr], ...]
    otherwise: Expr


@dataclass(frozen=True)
class Interval(Expr):
    """`[lo, hi]` of a temporal operator, as written (durations; checked by typecheck.py)."""

    lo: Expr
    hi: Expr


@dataclass(frozen=True)
class Windowed(Expr):
    """`once[a, b](phi)`, `historically[...]`, `eventually[...]`, `always[...]` (the op as written)."""

    op: str
    interval: Interval
    operand: Expr


@dataclass(frozen=True)
class TemporalBinary(Expr):
    """`p since[a, b] q`, `p until[a, b] q`; `interval` None where none is written."""

    op: str  # "since" | "until"
    left: Expr
    interval: Interval | None
    right: Expr


@dataclass(frozen=True)
class WindowAggregate(Expr):
    """`max(x over last 3 [s])`, `sum(x over next [a, b])`: `direction` "last" or "next"."""

    op: str
    body: Expr
    direction: str
    interval: Interval


# ---------------------------------------------------------------- declarations


@dataclass(frozen=True)
class Decl:
    span: Span


@dataclass(frozen=True)
class Include(Decl):
    path: str


@dataclass(frozen=True)
class ParamDecl(Decl):
    name: str
    doc: str | None
    default: float
    unit: UnitExpr | None
    constraint: Expr | None


@dataclass(frozen=True)
class FieldDecl(Decl):
    name: str
    kind: str  # "float" | "bool" | "enum"
    unit: UnitExpr | None = None
    members: tuple[str, ...] = ()


@dataclass(frozen=True)
class WorldDecl(Decl):
    ego: tuple[FieldDecl, ...]
    objects: tuple[FieldDecl, ...]


@dataclass(frozen=True)
class DefDecl(Decl):
    name: str
    doc: str | None
    param: str | None  # the object parameter of a per-object function, None for a state definition
    body: Expr


@dataclass(frozen=True)
class SetDecl(Decl):
    name: str
    doc: str | None
    var: str
    source: str
    filter: Expr | None


@dataclass(frozen=True)
class RuleDecl(Decl):
    name: str
    doc: str | None
    over: str  # aggregation over a realization: "sum" | "max"
    body: Expr
    unproved: bool = False  # `rule r unproved = ...`: accepted without a non-negativity proof


@dataclass(frozen=True)
class ControllerDecl(Decl):
    name: str
    doc: str | None
    body: Expr


@dataclass(frozen=True)
class RulebookDecl(Decl):
    name: str | None
    chains: tuple[tuple[tuple[tuple[str, Span], ...], ...], ...]  # chain -> groups -> (rule, span)


@dataclass(frozen=True)
class LemmaDecl(Decl):
    """A lemma (or, with kind "invariant", an induction over whole realizations) about a controller."""

    kind: str  # "lemma" | "invariant"
    name: str
    doc: str | None
    expect: tuple[str, tuple[str, ...]] | None  # ("counterexample", models or () for all) | None
    for_var: str | None
    for_set: str | None
    cites: tuple[tuple[str, Span], ...]
    assumptions: tuple[tuple[str | None, Expr], ...]
    show: Expr | None
    init: Expr | None
    using: str | None


# ---------------------------------------------------------------- parse tree -> syntax tree

_UNPROVED = object()  # the `unproved` marker of a rule, as the transformer passes it up
_COMPARE = {"<": "lt", "<=": "le", ">": "gt", ">=": "ge", "==": "eq", "!=": "ne"}


def _string(token: Token) -> str:
    # ESCAPED_STRING: strip the quotes and the two escapes that matter; no Python evaluation.
    return str(token)[1:-1].replace('\\"', '"').replace("\\\\", "\\")


@v_args(meta=True)
class _ToSyntax(Transformer):
    def __init__(self, file: str):
        super().__init__()
        self.file = file

    def _span(self, meta) -> Span:
        if getattr(meta, "empty", True):
            return Span(self.file, 1, 1)
        return Span(self.file, meta.line, meta.column, meta.end_line, meta.end_column)

    def _tok_span(self, tok: Token) -> Span:
        # Tokens come from lark's lexer, which always sets their line and column.
        assert tok.line is not None and tok.column is not None
        return Span(self.file, tok.line, tok.column, tok.end_line, tok.end_column)

    # -- units
    def unit(self, meta, children):
        return children[0]

    def unit_name(self, meta, children):
        return UnitExpr(((str(children[0]), 1),), self._span(meta))

    def unit_power(self, meta, children):
        return UnitExpr(((str(children[0]), int(children[1])),), self._span(meta))

    def unit_one(self, meta, children):
        if float(children[0]) != 1.0:
            raise RuleSyntaxError("a number in a unit can only be 1 (as in `1/s`)", self._tok_span(children[0]))
        return UnitExpr((), self._span(meta))

    def unit_mul(self, meta, children):
        return UnitExpr(children[0].factors + children[1].factors, self._span(meta))

    def unit_div(self, meta, children):
        inverted = tuple((n, -e) for n, e in children[1].factors)
        return UnitExpr(children[0].factors + inverted, self._span(meta))

    # -- expressions
    def number(self, meta, children):
        return Number(self._span(meta), float(children[0]))

    def quantity(self, meta, children):
        return Number(self._span(meta), float(children[0]), children[1])

    def infinity(self, meta, children):
        return Number(self._span(meta), float("inf"))

    def true(self, meta, children):
        return BoolLit(self._span(meta), True)

    def false(self, meta, children):
        return BoolLit(self._span(meta), False)

    def string(self, meta, children):
        return StringLit(self._span(meta), _string(children[0]))

    def name(self, meta, children):
        return Name(self._span(meta), str(children[0]))

    def field(self, meta, children):
        return Field(self._span(meta), str(children[0]), str(children[1]))

    def call(self, meta, children):
        args = tuple(c for c in children[1:] if c is not None)
        return Call(self._span(meta), str(children[0]), args)

    def aggregate(self, meta, children):
        op, body, var, set_name, cond = (list(children) + [None])[:5]
        return Aggregate(self._span(meta), str(op), body, str(var), str(set_name), cond)

    def interval(self, meta, children):
        return Interval(self._span(meta), children[0], children[1])

    def window_upto(self, meta, children):  # `over last d` is [0, d]
        span = self._span(meta)
        return Interval(span, Number(span, 0.0), children[0])

    def window(self, meta, children):
        return children[0]

    def windowed(self, meta, children):
        return Windowed(self._span(meta), str(children[0]), children[1], children[2])

    def window_aggregate(self, meta, children):
        op, body, direction, interval = children
        if str(direction) not in ("last", "next"):
            raise RuleSyntaxError(f"expected `over last` or `over next` (a past or future window), got `over "
                                  f"{direction}`", self._tok_span(direction))
        return WindowAggregate(self._span(meta), str(op), body, str(direction), interval)

    def since(self, meta, children):
        return self._temporal_binary("since", meta, children)

    def until(self, meta, children):
        return self._temporal_binary("until", meta, children)

    def _temporal_binary(self, op, meta, children):
        left, *rest = children
        interval = rest[0] if len(rest) == 2 else None
        return TemporalBinary(self._span(meta), op, left, interval, rest[-1])

    def _binary(self, op, meta, children):
        return Binary(self._span(meta), op, children[0], children[1])

    def add(self, meta, children):
        return self._binary("add", meta, children)

    def sub(self, meta, children):
        return self._binary("sub", meta, children)

    def mul(self, meta, children):
        return self._binary("mul", meta, children)

    def div(self, meta, children):
        return self._binary("div", meta, children)

    def pow(self, meta, children):
        return self._binary("pow", meta, children)

    def and_(self, meta, children):
        return self._binary("and", meta, children)

    def or_(self, meta, children):
        return self._binary("or", meta, children)

    def compare(self, meta, children):
        return Binary(self._span(meta), _COMPARE[str(children[1])], children[0], children[2])

    def neg(self, meta, children):
        return Unary(self._span(meta), "neg", children[0])

    def not_(self, meta, children):
        return Unary(self._span(meta), "not", children[0])

    def elif_part(self, meta, children):
        return (children[0], children[1])

    def if_expr(self, meta, children):
        branches = [(children[0], children[1]), *children[2:-1]]
        return IfExpr(self._span(meta), tuple(branches), children[-1])

    # -- declarations
    def start(self, meta, children):
        return list(children)

    def doc(self, meta, children):
        return _string(children[0])

    def constraint(self, meta, children):
        return children[0]

    def pos_number(self, meta, children):
        return float(children[0])

    def neg_number(self, meta, children):
        return -float(children[0])

    def pos_inf(self, meta, children):
        return float("inf")

    def include_decl(self, meta, children):
        return Include(self._span(meta), _string(children[0]))

    def param_decl(self, meta, children):
        name, rest = str(children[0]), list(children[1:])
        doc = rest.pop(0) if rest and isinstance(rest[0], str) else None
        default = rest.pop(0)
        unit = rest.pop(0) if rest and isinstance(rest[0], UnitExpr) else None
        constraint = rest.pop(0) if rest else None
        return ParamDecl(self._span(meta), name, doc, default, unit, constraint)

    def float_type(self, meta, children):
        return ("float", children[0], ())

    def bool_type(self, meta, children):
        return ("bool", None, ())

    def enum_type(self, meta, children):
        return ("enum", None, tuple(str(c) for c in children))

    def field_decl(self, meta, children):
        kind, unit, members = children[1]
        return FieldDecl(self._span(meta), str(children[0]), kind, unit, members)

    def ego_part(self, meta, children):
        return ("ego", tuple(children))

    def object_part(self, meta, children):
        return ("object", tuple(children))

    def world_decl(self, meta, children):
        ego = tuple(f for part, fields in children if part == "ego" for f in fields)
        objects = tuple(f for part, fields in children if part == "object" for f in fields)
        return WorldDecl(self._span(meta), ego, objects)

    def state_def(self, meta, children):
        name, *rest = children
        doc = rest[0] if len(rest) == 2 else None
        return DefDecl(self._span(meta), str(name), doc, None, rest[-1])

    def object_def(self, meta, children):
        name, param, *rest = children
        doc = rest[0] if len(rest) == 2 else None
        return DefDecl(self._span(meta), str(name), doc, str(param), rest[-1])

    def set_bound(self, meta, children):
        name, *rest = children
        doc = rest.pop(0) if isinstance(rest[0], str) and not isinstance(rest[0], Token) else None
        var, source = str(rest[0]), str(rest[1])
        filt = rest[2] if len(rest) > 2 else None
        return SetDecl(self._span(meta), str(name), doc, var, source, filt)

    def set_default(self, meta, children):
        name, *rest = children
        doc = rest.pop(0) if isinstance(rest[0], str) and not isinstance(rest[0], Token) else None
        source = str(rest[0])
        filt = rest[1] if len(rest) > 1 else None
        return SetDecl(self._span(meta), str(name), doc, "o", source, filt)

    def unproved(self, meta, children):
        return _UNPROVED

    def rule_decl(self, meta, children):
        name, *rest = children
        unproved = _UNPROVED in rest
        rest = [c for c in rest if c is not _UNPROVED]
        doc = rest.pop(0) if isinstance(rest[0], str) and not isinstance(rest[0], Token) else None
        over = "sum"
        if isinstance(rest[0], Token):
            over = str(rest.pop(0))
            if over not in ("sum", "max"):
                raise RuleSyntaxError(
                    f"a rule aggregates over a realization with `sum` or `max`, not `{over}`",
                    self._tok_span(children[1 if doc is None else 2]),
                )
        return RuleDecl(self._span(meta), str(name), doc, over, rest[0], unproved)

    def controller_decl(self, meta, children):
        name, *rest = children
        doc = rest[0] if len(rest) == 2 else None
        return ControllerDecl(self._span(meta), str(name), doc, rest[-1])

    def expectation(self, meta, children):
        word = str(children[0])
        if word not in ("proved", "counterexample"):
            raise RuleSyntaxError(f"`expect` takes `proved` or `counterexample`, not `{word}`",
                                  self._tok_span(children[0]))
        models = tuple(_string(t) for t in children[1:])
        return ("expect", (word, models))

    def lemma_for(self, meta, children):
        return ("for", (str(children[0]), str(children[1])))

    def lemma_cite(self, meta, children):
        return ("cite", tuple((str(t), self._tok_span(t)) for t in children))

    def lemma_assume_named(self, meta, children):
        return ("assume", (str(children[0]), children[1]))

    def lemma_assume(self, meta, children):
        return ("assume", (None, children[0]))

    def lemma_show(self, meta, children):
        return ("show", children[0])

    def lemma_init(self, meta, children):
        return ("init", children[0])

    def lemma_using(self, meta, children):
        return ("using", str(children[0]))

    def _lemma(self, kind, meta, children):
        name, *rest = children
        doc = rest.pop(0) if rest and isinstance(rest[0], str) and not isinstance(rest[0], Token) else None
        items: dict[str, list] = {}
        for key, value in rest:
            items.setdefault(key, []).append(value)
        span = self._span(meta)
        for key in ("for", "show", "init", "using", "expect"):
            if len(items.get(key, [])) > 1:
                raise RuleSyntaxError(f"a {kind} has at most one `{key}`", span)
        one = {k: (v[0] if v else None) for k, v in items.items()}
        for_var, for_set = one.get("for") or (None, None)
        cites = tuple(c for group in items.get("cite", []) for c in group)
        return LemmaDecl(span, kind, str(name), doc, one.get("expect"), for_var, for_set, cites,
                         tuple(items.get("assume", [])), one.get("show"), one.get("init"), one.get("using"))

    def lemma_decl(self, meta, children):
        return self._lemma("lemma", meta, children)

    def invariant_decl(self, meta, children):
        return self._lemma("invariant", meta, children)

    def group(self, meta, children):
        return tuple((str(t), self._tok_span(t)) for t in children)

    def chain(self, meta, children):
        return tuple(children)

    def rulebook_decl(self, meta, children):
        name = None
        if children and isinstance(children[0], Token):
            name = str(children[0])
            children = children[1:]
        return RulebookDecl(self._span(meta), name, tuple(children))


@lru_cache(maxsize=1)
def _parser() -> Lark:
    grammar = (Path(__file__).parent / "grammar.lark").read_text()
    return Lark(grammar, parser="lalr", propagate_positions=True, maybe_placeholders=True)


# What a user should read instead of lark's terminal names.
_TERMINAL_WORDS = {
    "NAME": "a name", "NUMBER": "a number", "STRING": "a string", "SIGNED_INT": "an integer",
    "COMPARE": "a comparison", "LPAR": "`(`", "RPAR": "`)`", "LBRACE": "`{`", "RBRACE": "`}`",
    "LSQB": "`[`", "RSQB": "`]`", "COMMA": "`,`", "COLON": "`:`", "EQUAL": "`=`", "PLUS": "`+`",
    "MINUS": "`-`", "STAR": "`*`", "SLASH": "`/`", "CIRCUMFLEX": "`^`", "DOT": "`.`", "MORETHAN": "`>`",
    "SEMICOLON": "`;`", "$END": "end of file",
}


def _describe_expected(expected: set[str]) -> str:
    words = sorted({_TERMINAL_WORDS.get(t, f"`{t.lower()}`" if t.isupper() else t) for t in expected})
    if len(words) > 8:
        words = words[:8] + ["..."]
    return ", ".join(words)


def _check_nesting(tree: lark.Tree, file: str, text: str) -> None:
    """The parse tree is at most MAX_NESTING levels deep (an iterative walk), else an error at the
    deepest place: every later stage walks the tree recursively (limits.py)."""
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_NESTING:
            meta = node.meta
            span = Span(file, getattr(meta, "line", 1), getattr(meta, "column", 1))
            raise RuleSyntaxError(f"expressions nested more than {MAX_NESTING} levels deep (a limit of the "
                                  "language; split the expression into definitions)", span, text)
        stack.extend((c, depth + 1) for c in node.children if isinstance(c, lark.Tree))


def parse_text(text: str, file: str = "<string>") -> list[Decl]:
    """Parse one file's text (includes are NOT resolved). Raises RuleSyntaxError with a position."""
    if len(text) > MAX_FILE_BYTES:
        raise RuleSyntaxError(f"{file} has {len(text)} characters; a rule file may have at most {MAX_FILE_BYTES}",
                              Span(file, 1, 1), "")
    nul = text.find("\0")
    if nul >= 0:
        line = text.count("\n", 0, nul) + 1
        col = nul - (text.rfind("\n", 0, nul) + 1) + 1
        raise RuleSyntaxError("a NUL byte: a rule file is text", Span(file, line, col), text)
    try:
        tree = _parser().parse(text)
    except lark.exceptions.UnexpectedCharacters as e:
        span = Span(file, e.line, e.column)
        pos = e.pos_in_stream
        found = text[pos] if pos is not None and 0 <= pos < len(text) else "?"
        allowed = _describe_expected(set(e.allowed or ()))
        msg = f"unexpected character {found!r}" + (f"; expected {allowed}" if allowed else "")
        raise RuleSyntaxError(msg, span, text) from None
    except lark.exceptions.UnexpectedEOF as e:
        lines = text.splitlines() or [""]
        span = Span(file, len(lines), len(lines[-1]) + 1)
        raise RuleSyntaxError(
            f"unexpected end of file; expected {_describe_expected(set(e.expected))}", span, text
        ) from None
    except lark.exceptions.UnexpectedToken as e:
        tok = e.token
        if tok.type == "$END":
            lines = text.splitlines() or [""]
            span = Span(file, len(lines), len(lines[-1]) + 1)
            found = "end of file"
        else:
            span = Span(file, tok.line, tok.column, tok.end_line, tok.end_column)
            found = f"`{tok}`"
        raise RuleSyntaxError(
            f"unexpected {found}; expected {_describe_expected(set(e.expected))}", span, text
        ) from None
    _check_nesting(tree, file, text)
    try:
        return run_deep(lambda: _ToSyntax(file).transform(tree))
    except lark.exceptions.VisitError as e:  # unwrap errors raised inside Transformer callbacks
        if isinstance(e.orig_exc, RuleSyntaxError):
            e.orig_exc.source = text
            raise e.orig_exc from None
        raise


# Limits on what a rule file may be (docs/language.md, "Limits"): a rule file is text a person writes.
MAX_FILE_BYTES = 1 << 20  # 1 MiB per file
MAX_INCLUDED_FILES = 256  # files in one program, the root included


def read_rule_text(path: Path, shown: str | None = None) -> str:
    """The text of one rule file: a regular file of at most MAX_FILE_BYTES, UTF-8, without NUL bytes.

    Errors never quote the file's bytes (an include of a secret must not print it); a decoding error
    or a NUL byte is reported at its line:col.
    """
    from rulebook.errors import RulebookError

    shown = shown or str(path)
    try:
        info = path.stat()
    except OSError as e:
        raise RulebookError(f"cannot read rule file {shown}: {e.strerror or e}") from None
    if not stat.S_ISREG(info.st_mode):
        raise RulebookError(f"{shown} is not a regular file; a rule file is a plain .rb file")
    if info.st_size > MAX_FILE_BYTES:
        raise RulebookError(f"{shown} has {info.st_size} bytes; a rule file may have at most {MAX_FILE_BYTES}")
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise RulebookError(f"cannot read rule file {shown}: {e.strerror or e}") from None
    if len(data) > MAX_FILE_BYTES:
        raise RulebookError(f"{shown} has more than {MAX_FILE_BYTES} bytes; a rule file may have at most that")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line, col = _line_col(data, e.start)
        raise RuleSyntaxError(f"{shown} is not UTF-8 text (byte 0x{data[e.start]:02x} at line {line}, "
                              f"column {col})", Span(shown, line, col), "") from None
    nul = data.find(b"\0")
    if nul >= 0:
        line, col = _line_col(data, nul)
        raise RuleSyntaxError("a NUL byte: a rule file is text", Span(shown, line, col), text)
    return text


def _line_col(data: bytes, offset: int) -> tuple[int, int]:
    """1-based line and column (in characters of the decodable prefix) of a byte offset."""
    before = data[:offset]
    line = before.count(b"\n") + 1
    last = before[before.rfind(b"\n") + 1:]
    return line, len(last.decode("utf-8", errors="replace")) + 1


def include_roots(main: str | Path, include_paths: Iterable[str | Path] = ()) -> tuple[Path, ...]:
    """The directories an include may resolve into: the working directory, the directory of the file
    being compiled, and each `--include-path` (symlinks resolved)."""
    roots = [Path.cwd(), Path(main).parent, *(Path(p) for p in include_paths)]
    out: list[Path] = []
    for r in roots:
        resolved = r.resolve()
        if resolved not in out:
            out.append(resolved)
    return tuple(out)


def _under(path: Path, roots: tuple[Path, ...]) -> bool:
    return any(path == root or root in path.parents for root in roots)


def _include_target(decl: Include, including: Path, roots: tuple[Path, ...], text: str) -> Path:
    """The resolved file an include names, or a RuleSyntaxError at the include (never its content)."""
    written = decl.path
    if not written or "\0" in written:
        raise RuleSyntaxError("an include needs a file name", decl.span, text)
    if Path(written).is_absolute() or written.startswith("~"):
        raise RuleSyntaxError(f"include `{written}`: an include is relative to the including file, not an "
                              "absolute path", decl.span, text)
    if not written.endswith(".rb"):
        raise RuleSyntaxError(f"include `{written}`: only `.rb` rule files can be included", decl.span, text)
    target = including.parent / written
    try:
        resolved = target.resolve(strict=True)
    except (OSError, RuntimeError):
        raise RuleSyntaxError(f"included file `{written}` not found next to {including}", decl.span,
                              text) from None
    if not _under(resolved, roots):
        shown = ", ".join(str(r) for r in roots)
        raise RuleSyntaxError(f"include `{written}` resolves outside the include roots ({shown}); add a "
                              "root with --include-path (or include_paths=)", decl.span, text)
    if resolved.suffix != ".rb":
        raise RuleSyntaxError(f"include `{written}` is a link to a file that is not a `.rb` rule file",
                              decl.span, text)
    if not resolved.is_file():
        raise RuleSyntaxError(f"include `{written}` is not a regular file", decl.span, text)
    return resolved


def parse_file(path: str | Path, include_paths: Iterable[str | Path] = ()) -> list[Decl]:
    """Parse a file and, recursively, the files it includes (relative to the including file).

    Each include must resolve (symlinks followed) under one of `include_roots(path, include_paths)`,
    name a regular `.rb` file, and is read once: a file included again (a shared schema included by
    two files) adds nothing the second time. A file that includes itself, directly or not, is a cycle.
    """
    path = Path(path)
    roots = include_roots(path, include_paths)
    decls: list[Decl] = []
    done: set[Path] = set()
    # Iterative (an explicit stack of files being read), so include depth costs no Python stack.
    stack: list[tuple[Path, Path, str, list[Decl]]] = []

    def open_file(real: Path, shown: Path) -> None:
        text = read_rule_text(shown if not stack else real, str(shown))
        stack.append((real, shown, text, list(reversed(parse_text(text, str(shown))))))

    try:
        main_real = path.resolve()
    except (OSError, RuntimeError):
        main_real = path.absolute()
    # The named file may be a link (an untrusted checkout can hold `rules/x.rb -> /proc/self/environ`):
    # its target must lie under the roots too, or its own directory as named.
    if main_real != path.absolute() and not _under(main_real, (*roots, path.absolute().parent.resolve())):
        from rulebook.errors import RulebookError

        raise RulebookError(f"{path} is a link to a file outside the include roots; name the file itself, "
                            "or add its directory with --include-path")
    open_file(main_real, path)
    while stack:
        real, shown, text, pending = stack[-1]
        if not pending:
            done.add(real)
            stack.pop()
            continue
        decl = pending.pop()
        if not isinstance(decl, Include):
            decls.append(decl)
            continue
        target = _include_target(decl, shown, roots, text)
        if any(target == r for r, *_ in stack):
            raise RuleSyntaxError(f"include cycle: `{decl.path}` includes itself", decl.span, text)
        if target in done:
            continue  # a diamond: the file's declarations are already in
        if len(done) + len(stack) >= MAX_INCLUDED_FILES:
            raise RuleSyntaxError(f"more than {MAX_INCLUDED_FILES} files included", decl.span, text)
        open_file(target, shown.parent / decl.path)
    return decls
