"""The typed intermediate representation: the one thing every backend consumes.

A handful of immutable node types, produced and type-checked once by `typecheck.py`. Names are
resolved (a `Param` is a parameter, an `ObjField` a field of a bound object), per-object functions
are inlined, sets are flattened into the filter conditions of each `Aggregate`, and every node carries
its type. Backends are tables from `Node.op` to an implementation and one `visit_<Node>` method per
node kind (see backends/); `NODE_KINDS` lists the kinds, `Visitor` dispatches on them and refuses a kind
its backend has no method for, by name. `map_children` is the one structural rewrite every pass shares.
"""

from __future__ import annotations

import operator
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Generic, TypeVar, get_args, get_origin

from rulebook.errors import BackendError, Span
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
    # the structural hash, computed on first use (_cached_hash); not an argument, not compared, not copied
    # by `replace` (a rewritten node has other content)
    _hash: int | None = field(default=None, init=False, compare=False, repr=False)

    def children(self) -> tuple[Node, ...]:
        """The direct subexpressions, in field order (a Piecewise's cases flattened, then `otherwise`)."""
        return _CHILDREN[type(self)](self)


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


@dataclass(frozen=True)
class Binary(Node):
    op: str
    left: Node
    right: Node


@dataclass(frozen=True)
class Call(Node):
    fn: str
    args: tuple[Node, ...]


@dataclass(frozen=True)
class Piecewise(Node):
    """`if c1 then v1 elif c2 then v2 else v3`: the first true condition wins."""

    cases: tuple[tuple[Node, Node], ...]
    otherwise: Node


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


# ---------------------------------------------------------------- temporal nodes (docs/language.md "Time")
# Interval bounds are children (a Const or a Param of dimension time, in seconds) so that a parameter
# override moves the window; each backend turns them into sample offsets on the world's time axis
# (rulebook/temporal/timeline.py) and evaluates the operator with rulebook/temporal/stl.py's semantics.

TEMPORAL_OPS = ("prev", "next", "once", "historically", "since", "eventually", "always", "until")
PAST_TEMPORAL_OPS = ("prev", "once", "historically", "since")
WINDOW_OPS = ("max", "min", "sum")


@dataclass(frozen=True)
class Temporal(Node):
    """A temporal operator on conditions: `op(args)` over [lo, hi] seconds (bool).

    `prev`/`next` (one arg, weak: true where there is no previous/next sample; lo = hi = 0, unused),
    `once`/`historically`/`eventually`/`always` (one arg), `since`/`until` (left, right). hi may be
    inf for the past operators only (the typechecker refuses an unbounded future)."""

    op: str
    args: tuple[Node, ...]
    lo: Node
    hi: Node


@dataclass(frozen=True)
class PrevValue(Node):
    """`prev(x)` (hold: x itself at the first sample) or `prev(x, initial)`: x at the previous sample."""

    operand: Node
    initial: Node  # a Const or Param; unused when `hold`
    hold: bool


@dataclass(frozen=True)
class WindowAggregate(Node):
    """`op(x over last [lo, hi])` (past) or `op(x over next [lo, hi])` (future, `future`): max/min/sum
    over the window's samples that exist (-inf / +inf / 0 when none does)."""

    op: str
    operand: Node
    lo: Node
    hi: Node
    future: bool


@dataclass(frozen=True)
class Robustness(Node):
    """`robustness(phi)`: the signed STL robustness of a condition built from comparisons `< <= > >=`,
    and/or/not and temporal operators (float, the comparisons' dimension)."""

    formula: Node


TEMPORAL_KINDS: tuple[type[Node], ...] = (Temporal, PrevValue, WindowAggregate, Robustness)

# Every node kind. A backend covers each one (a `visit_<Node>` method) or refuses it by name;
# tests/rulebook/test_backends_cover.py checks this list against Node's subclasses and every backend.
NODE_KINDS: tuple[type[Node], ...] = (Const, Param, EgoField, ObjField, DefRef, Unary, Binary, Call, Piecewise,
                                      Aggregate, *TEMPORAL_KINDS)
_HASHED: dict[type[Node], tuple[str, ...]] = {
    cls: tuple(f.name for f in fields(cls) if f.compare) for cls in NODE_KINDS}
for _cls in NODE_KINDS:
    # mypy forbids assigning to a method; a frozen dataclass's generated __hash__ is replaced on purpose here.
    _cls.__hash__ = lambda self: _cached_hash(self)  # type: ignore[method-assign, arg-type]  # noqa: B023 (the same function for every class)


# ---------------------------------------------------------------- children, from the fields' types
# A field holds children when its declared type is Node, tuple[Node, ...] or tuple[tuple[Node, Node], ...]
# (Piecewise's cases): `children` and `map_children` read this one layout, so a new node kind declares
# its children by its fields' types and nothing else.


def _node_depth(hint: Any) -> int | None:
    """0 for a Node, 1 for a tuple of Nodes, 2 for a tuple of tuples of Nodes; None for anything else."""
    if isinstance(hint, type) and issubclass(hint, Node):
        return 0
    if get_origin(hint) is tuple:
        inner = {_node_depth(a) for a in get_args(hint) if a is not Ellipsis}
        if len(inner) == 1 and None not in inner:
            return 1 + inner.pop()  # type: ignore[operator]  # the one element is an int
    return None


def child_fields(cls: type[Node]) -> tuple[tuple[str, int], ...]:
    """(field name, nesting depth) of every field of `cls` that holds children, in field order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in fields(cls):
        depth = _node_depth(hints[f.name]) if f.name != "ty" else None
        if depth is not None:
            out.append((f.name, depth))
    return tuple(out)


def _children_getter(layout: tuple[tuple[str, int], ...]) -> Callable[[Node], tuple[Node, ...]]:
    if not layout:
        return lambda node: ()
    if all(depth == 0 for _, depth in layout):  # the common kinds: a tuple of attributes, read in C
        names = [name for name, _ in layout]
        if len(names) == 1:
            name = names[0]
            return lambda node: (getattr(node, name),)
        getter = operator.attrgetter(*names)
        return lambda node: getter(node)
    if layout == ((layout[0][0], 1),):
        name = layout[0][0]
        return lambda node: getattr(node, name)

    def children(node: Node) -> tuple[Node, ...]:
        out: list[Node] = []
        for name, depth in layout:
            value = getattr(node, name)
            if depth == 0:
                out.append(value)
            elif depth == 1:
                out.extend(value)
            else:
                out.extend(x for group in value for x in group)
        return tuple(out)

    return children


class _ChildrenTable(dict):
    """type -> its children getter, built on first use (also for a node kind outside NODE_KINDS)."""

    def __missing__(self, cls: type[Node]) -> Callable[[Node], tuple[Node, ...]]:
        getter = self[cls] = _children_getter(child_fields(cls))
        return getter


_CHILDREN: dict[type[Node], Callable[[Node], tuple[Node, ...]]] = _ChildrenTable()
_LAYOUT: dict[type[Node], tuple[tuple[str, int], ...]] = {}


def map_children(node: Node, fn: Callable[[Node], Node]) -> Node:
    """`node` with every child c replaced by fn(c), the other fields kept (display-only ones too);
    `node` itself when every fn(c) is c. The one structural rewrite: to_next, interning, lemma rewrites."""
    cls = type(node)
    layout = _LAYOUT.get(cls)
    if layout is None:
        layout = _LAYOUT[cls] = child_fields(cls)
    changes: dict[str, Any] = {}
    for name, depth in layout:
        value = getattr(node, name)
        if depth == 0:
            new = fn(value)
            if new is not value:
                changes[name] = new
        elif depth == 1:
            items = tuple(fn(v) for v in value)
            if any(a is not b for a, b in zip(items, value)):
                changes[name] = items
        else:
            groups = tuple(tuple(fn(v) for v in group) for group in value)
            if any(a is not b for g, h in zip(groups, value) for a, b in zip(g, h)):
                changes[name] = groups
    return replace(node, **changes) if changes else node


# ---------------------------------------------------------------- dispatch on node kinds

Result = TypeVar("Result")


class Visitor(Generic[Result]):
    """One `visit_<Node>(node, *args)` method per node kind: `visit` finds it by the node's class (once
    per class) and refuses a kind without one by name (BackendError "<backend>: no rule for node kind
    `<Kind>`"), never a silent default. `backend` names the backend in that error.

    A backend with more than one semantics (z3: the term and its definedness) names each method family
    in `semantics` and dispatches with `dispatch(prefix, node, ...)`; the cover test checks every
    family of every backend against NODE_KINDS."""

    backend: str = "a backend"
    semantics: tuple[str, ...] = ("visit",)
    # (prefix, node class) -> the unbound method, per visitor class: found once, then one dict lookup
    _methods: dict[tuple[str, type], Callable[..., Any]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._methods = {}

    def visit(self, node: Node, *args: Any) -> Result:
        method = self._methods.get(("visit", type(node)))
        if method is None:
            method = self._resolve("visit", type(node))
        return method(self, node, *args)

    def dispatch(self, prefix: str, node: Node, *args: Any) -> Any:
        """`<prefix>_<Kind>(node, *args)`: the semantics `prefix` of this backend (see `semantics`)."""
        method = self._methods.get((prefix, type(node)))
        if method is None:
            method = self._resolve(prefix, type(node))
        return method(self, node, *args)

    def _resolve(self, prefix: str, kind: type[Node]) -> Callable[..., Any]:
        method = getattr(type(self), f"{prefix}_{kind.__name__}", None)
        if method is None:
            raise unsupported(self.backend, kind)
        self._methods[(prefix, kind)] = method
        return method


def unsupported(backend: str, kind: type[Node] | str) -> BackendError:
    """The error of a backend that has no rule for a node kind (a class) or an op (`what` and its name,
    as `rule_for` words it)."""
    if isinstance(kind, str):
        return BackendError(f"{backend}: no rule for {kind}")
    return BackendError(f"{backend}: no rule for node kind `{kind.__name__}`")


Impl = TypeVar("Impl")


def rule_for(table: Mapping[str, Impl], op: str, backend: str, what: str) -> Impl:
    """`table[op]`, or BackendError naming the backend and the op (`what` says which kind: "the
    binary op", "the function", "the aggregate")."""
    try:
        return table[op]
    except KeyError:
        raise unsupported(backend, f"{what} `{op}`") from None


NEXT = "next:"  # prefix of a field or definition at x_{t+dt} (lemmas only)
STEP_QUANTITIES = ("acc", "travel")  # lemma-only fields of the step itself: `o.acc`, `o.travel`, `ego.travel`


def to_next(node: Node) -> Node:
    """The same expression evaluated at the next state: fields and definitions get the `next:` prefix.

    `o.acc` (an object's acceleration during the step) and `travel` (the distance a body covers during
    the step) belong to the step, not to a state: unchanged. `prev(x)` and `prev(c)` at x_{t+dt} are x and
    c at x_t: in the checker's step model x_{t+dt} always has x_t before it, with the same objects (so
    neither the first-state value nor an object's absence applies). Inside another temporal node (a
    window) fields are shifted and prev is kept: such a node reads `next:` fields, by which the z3
    encoder knows it is at x_{t+dt} (and refuses it by name).
    """
    if isinstance(node, PrevValue):
        return node.operand
    if isinstance(node, Temporal) and node.op == "prev":
        return node.args[0]
    if isinstance(node, TEMPORAL_KINDS):  # inside a window, prev is read at the window's samples: kept
        return map_children(node, _shifted)
    return _shifted(node, to_next)


def _shifted(node: Node, inner: Callable[[Node], Node] | None = None) -> Node:
    """`node` with its fields and definitions at the next state (`next:`), its children by `inner`."""
    if isinstance(node, EgoField | ObjField) and node.name in STEP_QUANTITIES:
        return node
    if isinstance(node, EgoField | ObjField | DefRef):
        return replace(node, name=_next(node.name))
    return map_children(node, inner or _shifted)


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
    h = self._hash
    if h is None:
        h = hash((type(self).__name__, *(getattr(self, name) for name in _HASHED[type(self)])))
        object.__setattr__(self, "_hash", h)  # frozen: the one write, to the declared field
    return h


def is_temporal(node: Node) -> bool:
    """Does the expression read any state other than the current one?"""
    return any(isinstance(n, TEMPORAL_KINDS) for n in walk(node))


def walk_with_defs(root: Node, program: Program) -> Iterator[Node]:
    """Every node of `root` and of every definition it uses, directly or through other definitions (each
    definition's body once; a DefRef to a rule or a controller is not followed)."""
    defs = dict(program.defs)
    stack, seen = [root], set()
    while stack:
        for n in walk(stack.pop()):
            yield n
            if isinstance(n, DefRef) and n.name in defs and n.name not in seen:
                seen.add(n.name)
                stack.append(defs[n.name])


def temporal_rules(program: Program) -> list[str]:
    """The rules that read other states (a temporal operator in the rule or in a def it uses)."""
    return [r.name for r in program.rules
            if any(isinstance(n, TEMPORAL_KINDS) for n in walk_with_defs(r.body, program))]


def free_object_vars(node: Node) -> set[str]:
    """The object variables an expression reads that no aggregate inside it binds."""
    out: set[str] = set()
    bound_below: dict[int, set[str]] = {}

    def visit(n: Node) -> set[str]:
        hit = bound_below.get(id(n))
        if hit is not None:
            return hit
        if isinstance(n, ObjField):
            free = {n.var}
        else:
            free = set().union(*(visit(c) for c in n.children())) if n.children() else set()
            if isinstance(n, Aggregate):
                free = free - {n.var}
        bound_below[id(n)] = free
        return free

    out |= visit(node)
    return out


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

    def __hash__(self) -> int:  # `above` is a dict: hashed as its sorted items (equality is the dataclass's)
        return hash((self.name, tuple(sorted(self.above.items())), self.levels, self.chains))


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
    # content-based identity: equal programs (built apart, from the same text) are equal and hash alike,
    # so a memo keyed by a Program is keyed by what it says, never by id(); the hash is computed once
    _hash: int | None = field(default=None, init=False, compare=False, repr=False)

    def __hash__(self) -> int:
        h = self._hash
        if h is None:
            h = hash((self.params, self.ego, self.objects, self.defs, self.rules, self.controllers, self.priority,
                      self.source, self.lemmas))
            object.__setattr__(self, "_hash", h)
        return h

    def param(self, name: str) -> ParamInfo:
        return next(p for p in self.params if p.name == name)

    def def_body(self, name: str) -> Node:
        return dict(self.defs)[name]
