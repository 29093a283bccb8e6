"""The typed intermediate representation: the one thing every backend consumes.

A handful of immutable node types, produced and type-checked once by `typecheck.py`. Names are
resolved (a `Param` is a parameter, an `ObjField` a field of a bound object), per-object functions
are inlined, sets are flattened into the filter conditions of each `Aggregate`, and every node carries
its type. Backends are tables from `Node.op` to an implementation (see backends/).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from rulebook.errors import Span
from rulebook.units import Dim

# ---------------------------------------------------------------- types


@dataclass(frozen=True)
class FloatT:
    """A real number; `dim` None means any dimension (the literals 0 and inf)."""

    dim: Dim | None

    def __str__(self) -> str:
        return "float" if self.dim is None else f"float [{self.dim}]"


@dataclass(frozen=True)
class BoolT:
    def __str__(self) -> str:
        return "bool"


@dataclass(frozen=True)
class EnumT:
    members: tuple[str, ...]

    def __str__(self) -> str:
        return f"enum({', '.join(self.members)})"


Type = FloatT | BoolT | EnumT

# ---------------------------------------------------------------- expression nodes

# The op names a backend must implement (or refuse by name). tests/rulebook/test_backends_cover.py
# checks every backend against this list.
UNARY_OPS = ("neg", "not")
BINARY_OPS = ("add", "sub", "mul", "div", "pow", "lt", "le", "gt", "ge", "eq", "ne", "and", "or")
CALL_OPS = ("sqrt", "abs", "min", "max", "clip")
AGGREGATE_OPS = ("sum", "min", "max", "all", "any", "count")


@dataclass(frozen=True)
class Node:
    ty: Type

    def children(self) -> tuple[Node, ...]:
        return ()


@dataclass(frozen=True)
class Const(Node):
    value: float | bool | int  # an enum constant is its member's index


@dataclass(frozen=True)
class Param(Node):
    name: str


@dataclass(frozen=True)
class EgoField(Node):
    name: str


@dataclass(frozen=True)
class ObjField(Node):
    var: str  # a variable bound by an enclosing Aggregate
    name: str


@dataclass(frozen=True)
class DefRef(Node):
    """A state-level definition (`def v_max = ...`), evaluated once per state and shared."""

    name: str


@dataclass(frozen=True)
class Unary(Node):
    op: str
    operand: Node

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)


@dataclass(frozen=True)
class Binary(Node):
    op: str
    left: Node
    right: Node

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)


@dataclass(frozen=True)
class Call(Node):
    fn: str
    args: tuple[Node, ...]

    def children(self) -> tuple[Node, ...]:
        return self.args


@dataclass(frozen=True)
class Piecewise(Node):
    """`if c1 then v1 elif c2 then v2 else v3`: the first true condition wins."""

    cases: tuple[tuple[Node, Node], ...]
    otherwise: Node

    def children(self) -> tuple[Node, ...]:
        return tuple(x for case in self.cases for x in case) + (self.otherwise,)


@dataclass(frozen=True)
class Aggregate(Node):
    """`op(body for var in set if cond)`: members are the valid objects satisfying every cond.

    Empty-set identities: sum 0, min +inf, max -inf, all true, any false, count 0.
    """

    op: str
    var: str
    set_name: str  # for display only; the membership test is `conds`
    conds: tuple[Node, ...]
    body: Node
    # For display only (not compared: equal computations stay equal nodes): the variable as written,
    # and how many of `conds` are the set's own definition (the rest are the `if` filter).
    written_var: str = field(default="", compare=False)
    set_conds: int = field(default=0, compare=False)

    def children(self) -> tuple[Node, ...]:
        return (*self.conds, self.body)


_NODE_TYPES = (Const, Param, EgoField, ObjField, DefRef, Unary, Binary, Call, Piecewise, Aggregate)
_HASHED: dict[type[Node], tuple[str, ...]] = {
    cls: tuple(f.name for f in fields(cls) if f.compare) for cls in _NODE_TYPES}
for _cls in _NODE_TYPES:
    # mypy forbids assigning to a method; a frozen dataclass's generated __hash__ is replaced on purpose here.
    _cls.__hash__ = lambda self: _cached_hash(self)  # type: ignore[method-assign, arg-type]  # noqa: B023 (the same function for every class)


NEXT = "next:"  # prefix of a field or definition at x_{t+dt} (lemmas only)
STEP_QUANTITIES = ("acc", "travel")  # lemma-only fields of the step itself: `o.acc`, `o.travel`, `ego.travel`


def to_next(node: Node) -> Node:
    """The same expression evaluated at the next state: fields and definitions get the `next:` prefix.

    `o.acc` (an object's acceleration during the step) and `travel` (the distance a body covers during
    the step) belong to the step, not to a state: unchanged.
    """
    if isinstance(node, EgoField | ObjField) and node.name in STEP_QUANTITIES:
        return node
    if isinstance(node, EgoField | ObjField | DefRef):
        return replace(node, name=_next(node.name))
    changes: dict[str, Any] = {}
    for f in fields(node):
        value = getattr(node, f.name)
        if isinstance(value, Node):
            changes[f.name] = to_next(value)
        elif isinstance(value, tuple) and value and isinstance(value[0], Node):
            changes[f.name] = tuple(to_next(v) for v in value)
        elif isinstance(value, tuple) and value and isinstance(value[0], tuple):
            changes[f.name] = tuple(tuple(to_next(v) for v in pair) for pair in value)
    return replace(node, **changes) if changes else node


def _next(name: str) -> str:
    if name.startswith(NEXT):
        raise ValueError("next(next(...)) is two steps ahead; lemmas speak of one step")
    return NEXT + name


def walk(node: Node) -> Iterator[Node]:
    """Every distinct node of a tree, parents first (iterative; a subtree shared by several parents,
    as an inlined per-object function makes them, is visited once)."""
    stack, seen = [node], set()
    while stack:
        n = stack.pop()
        if id(n) in seen:
            continue
        seen.add(id(n))
        yield n
        stack.extend(reversed(n.children()))


def max_depth(roots: Iterable[Node]) -> int:
    """The deepest path below any root (iterative, each shared subtree once): what a recursive walk
    of these trees needs in stack (limits.run_deep)."""
    depth: dict[int, int] = {}
    for root in roots:
        stack = [(root, False)]
        while stack:
            n, done = stack.pop()
            if id(n) in depth:
                continue
            kids = n.children()
            if done or not kids:
                depth[id(n)] = 1 + max((depth[id(c)] for c in kids), default=0)
            else:
                stack.append((n, True))
                stack.extend((c, False) for c in kids if id(c) not in depth)
    return max((depth[id(r)] for r in roots), default=0) if depth else 0


def _cached_hash(self: Node) -> int:
    """A node's hash, computed once: the generated one rehashes the whole subtree at every call, which
    is exponential on the shared subtrees of inlined functions and deep on long sums."""
    h = self.__dict__.get("_hash")
    if h is None:
        h = hash((type(self).__name__, *(getattr(self, name) for name in _HASHED[type(self)])))
        object.__setattr__(self, "_hash", h)
    return h


def fields_read(nodes: Iterable[Node], defs: Mapping[str, Node]) -> set[str]:
    """Every world field (`ego.v`, `obj.d`, ...) the expressions read, through definitions."""
    stack, seen, out = list(nodes), set(), set()
    while stack:
        for n in walk(stack.pop()):
            if isinstance(n, EgoField):
                out.add(f"ego.{n.name}")
            elif isinstance(n, ObjField):
                out.add(f"obj.{n.name}")
            elif isinstance(n, DefRef) and n.name not in seen:
                seen.add(n.name)
                stack.append(defs[n.name])
    return out


# ---------------------------------------------------------------- declarations


@dataclass(frozen=True)
class ParamInfo:
    name: str
    default: float  # SI
    dim: Dim
    doc: str | None
    unit_text: str  # the unit as the file wrote it, for documentation
    constraint: Node | None
    span: Span


@dataclass(frozen=True)
class FieldInfo:
    name: str
    ty: Type
    span: Span
    scale: float = 1.0  # SI value of one declared unit (km/h: 1/3.6): world arrays are multiplied on read
    unit_text: str = ""  # the unit as the file wrote it


@dataclass(frozen=True)
class RuleIR:
    name: str
    doc: str | None
    over: str  # "sum" | "max" over the states of a realization
    body: Node
    span: Span
    unproved: bool = False  # declared `unproved`: accepted if the non-negativity proof is unknown


@dataclass(frozen=True)
class ControllerIR:
    name: str
    doc: str | None
    body: Node
    span: Span


@dataclass(frozen=True)
class Priority:
    """A strict partial order on rules: `above[r]` is every rule of strictly higher priority."""

    name: str | None
    above: dict[str, frozenset[str]] = field(default_factory=dict)
    levels: tuple[tuple[str, ...], ...] = ()  # groups as declared, for display
    chains: tuple[tuple[tuple[str, ...], ...], ...] = ()  # `a > b; c > d`: each chain's groups, for display


@dataclass(frozen=True)
class LemmaIR:
    """A lemma about one step of a controller, or (kind "invariant") an induction over realizations."""

    kind: str
    name: str
    doc: str | None
    expect: tuple[str, tuple[str, ...]]  # (verdict, the models it applies to; () = all); else "proved"
    for_var: str | None  # the generic member `o` of `for o in SET` (IR variable "o1"), or None
    for_set: str | None
    member: tuple[Node, ...]  # conditions (over "o1") of the generic member's set
    cites: tuple[str, ...]
    assumptions: tuple[tuple[str, Node], ...]
    show: Node | None
    init: Node | None
    controller: str
    span: Span
    cite_spans: tuple[Span, ...] = ()  # where each cite is written (errors about a cite point there)


def expected_verdict(lemma: LemmaIR, model: str) -> str:
    verdict, models = lemma.expect
    return verdict if not models or model in models else ("proved" if verdict == "counterexample" else
                                                          "counterexample")


@dataclass(frozen=True)
class Program:
    params: tuple[ParamInfo, ...]
    ego: tuple[FieldInfo, ...]
    objects: tuple[FieldInfo, ...]
    defs: tuple[tuple[str, Node], ...]  # dependency order: a def only refers to earlier ones
    rules: tuple[RuleIR, ...]
    controllers: tuple[ControllerIR, ...]
    priority: Priority
    source: str  # the root file
    lemmas: tuple[LemmaIR, ...] = ()

    def param(self, name: str) -> ParamInfo:
        return next(p for p in self.params if p.name == name)

    def def_body(self, name: str) -> Node:
        return dict(self.defs)[name]
