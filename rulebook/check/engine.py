"""The z3 engine: a lemma -> z3 queries (one per case) -> PROVED / COUNTEREXAMPLE / UNKNOWN.

Every proof holds for any number of objects and for every parameter valuation the rule file's `where`
constraints allow (unless `--param` fixes a value; the report says so). A lemma `for o in S` is proved
for a *generic member* o of S; a lemma without `for` speaks of the world as a whole. Either way the
only symbolic objects are that member and *witnesses*: every aggregate becomes a fresh symbol that
keeps only what must hold of it in every world (min <= body(o) at every symbolic member and = body at
its argmin witness, all -> P(o), a sum of non-negative terms >= each member's term...), and a
conclusion `sum(t for o in S) == 0` or `all(P for o in S)` of a `for` lemma is proved term by term.

The language's values are IEEE doubles (x/0 = +-inf, 0/0 = nan, an empty min = +inf); z3's reals have
no such values, so every goal carries its definedness (Z3Encoder.defined): a state where the statement,
or the controller's command, is not a finite number is a counterexample `undefined: ...`.

Facts of every query: parameter constraints (and the fixed values); the one-step model (ego and
objects, with each body's `travel`); ego.a = the controller at x_t and next(ego.a) = the controller at
x_{t+dt} (ground-truth perception); the set of objects is the same at t and t+dt; cited lemmas (proved
earlier under the same model, the same controller, over a superset) as hypotheses; the assumptions.
Cases: the branches of the controller's `if` at x_t and at x_{t+dt}, and whether the ego stops inside
the step, each case its own query. A citing lemma's case is first tried as a *lean* query, without the
nonlinear definitions (Query).

An invariant is proved by induction (init => INV, INV => every rule is 0, INV and a step => next(INV));
it is refuted only by a trace: a state satisfying `init` from which a rule is > 0 at x_0 or after one
step (bounded model checking to depth 1). A failed induction step with no such trace is UNKNOWN.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Collection, Hashable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import z3

from rulebook import ir
from rulebook.backends.z3_backend import AT, Z3Encoder, level, text
from rulebook.backends.z3_real import AbstractEncoder, param_symbols, solve
from rulebook.check.models import StepModel
from rulebook.check.program import STEP_FIELDS, empty_case, free_vars
from rulebook.check.solver import Answer, Session
from rulebook.errors import RulebookError
from rulebook.temporal.timeline import Timeline
from rulebook.units import LENGTH, TIME

EGO_MOVING = ("v", "a")  # the ego's fields a step changes (next(ego.a) is the controller's next command)
MAX_OBJECTS = 24  # symbolic objects (member and witnesses) one encoding may create: nested aggregates stop here
SEARCH_OBJECTS = (1, 2, 3, 4)  # concrete worlds searched when a model of the abstraction does not replay
MOVED_FIELDS = (ir.NEXT + "d", ir.NEXT + "v", "travel")  # an object's fields that the step defines
# The worlds in which an invariant's trace is searched: concrete worlds of 1 and 2 objects (exact
# aggregates: a model is a world), then the abstraction (any number of objects: the witnesses become the
# replayed world's objects; a model that does not replay is no trace). The repaired corollary's trace
# under semi-implicit Euler needs a lead vehicle and a standing object closer than it (proofs/repaired.rb):
# no 1- or 2-object search found it within its time, the abstraction in 0.3 s.
BMC_OBJECTS: tuple[int | None, ...] = (1, 2, None)
BMC_TIMEOUT_S = 2.0  # per case of the trace search: a trace z3 finds at all, it finds fast (2 s: a margin for load)
NEEDED_FIELDS = (("ego", "v"), ("ego", "a"), ("object", "d"), ("object", "v"))  # what the one-step model moves
# Earlier states (`prev`) more steps before x_t than this are left arbitrary: a controller that reads
# prev would otherwise need the state before every earlier state, without end (sound: fewer facts).
MAX_HISTORY = 16
MAX_WINDOW = 16  # a past window of more states (window/dt) is refused by name: each is a copy of the state
_SPEED = LENGTH / TIME
NEEDED_DIMS = {("ego", "v"): (_SPEED, "a speed (m/s)"), ("ego", "a"): (_SPEED / TIME, "an acceleration (m/s^2)"),
               ("object", "d"): (LENGTH, "a length (m)"), ("object", "v"): (_SPEED, "a speed (m/s)")}


class _SetWithAggregate(Exception):
    """A set filter reads an aggregate: inclusion is not decided object by object (check_cites)."""


class EncodingLimit(Exception):
    """The encoding ran past its deadline or its object budget: the lemma is UNKNOWN."""


@dataclass
class Query:
    """What the z3 side of one lemma needs, with the symbols a counterexample is read from.

    `definitions` are the nonlinear facts that define fresh symbols (a square root, a quotient by a
    variable, a stopping distance). A lemma that cites others is first tried without them: the cited
    lemmas say what the proof needs of those symbols, and z3 is fast on the small problem that remains.
    Leaving facts out can only make a proof harder, so `unsat` there is a proof; anything else falls
    back to the whole query."""

    solver_facts: list
    goal: z3.BoolRef
    cases: list[tuple[str, z3.BoolRef]]
    assumptions: list[str]
    definitions: list = field(default_factory=list)
    cites: int = 0  # how many cited lemmas the facts hold
    statement: z3.BoolRef | None = None  # the goal without its definedness
    definedness: z3.BoolRef | None = None  # the goal's definedness (and the command's)
    hazards: list = field(default_factory=list)

    def facts(self, lean: bool = False) -> list:
        return self.solver_facts if lean else [*self.solver_facts, *self.definitions]

    def assertions(self, key: Any) -> list:
        """Query (case i, lean?, which goal): its facts, the case, and the negated goal: the statement
        (goal 0) and its definedness (goal 1) are asked apart, two small problems instead of one."""
        i, lean, g = key
        goal = self.goal if g is None else (self.statement, self.definedness)[g]
        return [*self.facts(lean), self.cases[i][1], z3.Not(goal)]


@dataclass
class EngineResult:
    status: str  # "proved" | "counterexample" | "unknown" | "vacuous" (no state meets the premises)
    reason: str = ""
    model: dict | None = None
    case: str | None = None
    queries: int = 0
    assumptions: list[str] = field(default_factory=list)
    part: str = "step"  # the obligation a counterexample refutes (an invariant's "bmc": a trace)
    objects: str = "any number of objects"
    lemma: ir.LemmaIR | None = None  # the statement a counterexample is of, when not the lemma's own (its empty case)


class LemmaEncoder(Z3Encoder):
    """Z3Encoder over the step program; in generic mode aggregates are abstracted around symbolic members.

    Generic mode: object 0 is the lemma's generic member (when it has one). A `min`/`max` over a non-empty
    set equals its body at a *witness*, a fresh symbolic object that is a member (any real world has
    one: the argmin), and is <= (>=) its body at every symbolic member. `all`/`any` hold of every
    symbolic member. A sum is object 0's term plus the others' (>= 0 when every term is). The
    definedness of the aggregates over one set is one symbol with a *counter-witness*: if some member's
    term is not finite, the counter-witness is such a member. These facts hold in every world with any
    number of objects, so a proof from them does too.
    """

    def __init__(self, program: ir.Program, params: Mapping, n_objects: int, generic: bool,
                 deadline: float | None = None, has_member: bool = True):
        self._shared: dict[tuple, z3.ArithRef] = {}
        self._alive: list = []
        self.definitions: list[z3.BoolRef] = []  # nonlinear facts that define a fresh symbol (Query.definitions)
        self.deadline = deadline
        self._calls = 0
        self.moving: set[int] = set()  # objects whose motion the encoding reads (only they take the step)
        super().__init__(program, params, n_objects)
        self.generic = generic
        self.has_member = has_member and n_objects > 0
        self._quantified: list[tuple[ir.Aggregate, dict, z3.ExprRef]] = []  # facts for every member
        self.empty_sets: list[frozenset] = []  # sets known empty (a for-lemma's empty case)
        self._done: set[tuple[int, int]] = set()
        self._nonnegative_sums: set[int] = set()
        self._nonempty: dict[tuple, z3.BoolRef] = {}
        # definedness of the aggregates over one set: [D, witness, aggs]
        self._groups: dict[tuple, list[list[Any]]] = {}
        for name in carried(program.ego, EGO_MOVING):
            self.ego[ir.NEXT + name] = self.ego[name]

    def encode(self, node: ir.Node, env=None) -> z3.ExprRef:
        self._calls += 1
        if self.deadline is not None and self._calls % 64 == 0 and time.perf_counter() > self.deadline:
            raise EncodingLimit("the encoding ran past the timeout")
        return super().encode(node, env)

    def _encode(self, node: ir.Node, env) -> z3.ExprRef:
        if isinstance(node, ir.ObjField) and node.name in MOVED_FIELDS and level(env) == 0:
            self.moving.add(env[node.var])
        return super()._encode(node, env)

    def window_offsets(self, node: ir.Temporal | ir.WindowAggregate) -> tuple[int, int]:
        """A past window's samples: k with lo <= k dt <= hi, dt the control period (the realization's step,
        as the scorers read a window from the world's step); dt and the bounds must be numbers (fixed
        parameters), so that the window is a fixed number of states."""
        what = f"`{text(node)}`"

        def number(bound: ir.Node, name: str) -> float:
            value = bound.value if isinstance(bound, ir.Const) else self.params.get(getattr(bound, "name", ""))
            if isinstance(value, z3.ExprRef) or value is None:
                raise ir.unsupported(self.backend, f"{what} (a window of earlier states is window/dt states: fix "
                                     f"{name} with --param, so that it is a fixed number)")
            return float(value)

        dt = number(ir.Param(ir.FloatT(TIME), "dt"), "dt")
        lo, hi = number(node.lo, "its bounds"), number(node.hi, "its bounds")
        if math.isinf(hi):
            raise ir.unsupported(self.backend, f"{what} (an unbounded past window reads every earlier state)")
        try:
            k_lo, k_hi = Timeline(np.array([0, 2], dtype=np.int64), dt).samples(lo, hi, what)
        except RulebookError as e:
            raise ir.unsupported(self.backend, f"{what} ({e.message})") from None
        assert k_hi is not None  # hi is finite
        if k_hi > MAX_WINDOW:
            raise ir.unsupported(self.backend, f"{what} (a window of {k_hi} states at dt = {dt:g} s: more than "
                                 f"{MAX_WINDOW})")
        return k_lo, k_hi

    def _earlier_const(self, at: int, who: str | int, name: str) -> z3.ExprRef:
        """An earlier state's field: always a fresh symbol. The history is not held to the one-step model's
        "same objects, other fields carried": objects may appear, leave, change lane (a cut-in) or class
        between earlier states, as in the realizations the scorers accept; only the ego's speed and each
        object's gap and speed are linked by the model, where the object is present at both states
        (`_History.connect`). (Carrying them proved `prev(o.in_path)` for o in O, false for a cut-in:
        docs/audit/2026-12-22, finding 2.)"""
        return super()._earlier_const(at, who, name)

    def add_object(self) -> int:
        """A symbolic object whose carried fields (class, lane, a_brake...) are one symbol at t and t+dt:
        the step keeps them, and one symbol instead of two equal ones spares z3 the equations."""
        if len(self.objects) >= MAX_OBJECTS:
            raise EncodingLimit(f"the encoding needs more than {MAX_OBJECTS} symbolic objects (nested aggregates)")
        j = super().add_object()
        obj = self.objects[j]
        for name in (*carried(self.program.objects, STEP_FIELDS), "valid"):
            obj[ir.NEXT + name] = obj[name]
        return j

    def divide(self, a, b) -> z3.ArithRef:
        """Equal quotients are one symbol: `v^2 / (2 a_brake)` in a rule and in a cited lemma are then the
        same term, so facts about one are facts about the other without nonlinear reasoning."""
        return self._share("quot", (a, b), lambda: self._quotient(a, b))

    def sqrt(self, e) -> z3.ArithRef:
        return self._share("sqrt", (e,), lambda: self._root(e))

    def _quotient(self, a, b) -> z3.ArithRef:
        q = self.fresh("quot")
        fact = z3.Implies(b != 0, q * b == a)
        (self.side if z3.is_rational_value(z3.simplify(b)) else self.definitions).append(fact)  # q*3 = a is linear
        return q

    def _root(self, e) -> z3.ArithRef:
        y = self.fresh("sqrt")
        self.side.append(y >= 0)
        self.definitions += [z3.Implies(e >= 0, y * y == e), z3.Implies(e < 0, y == 0)]
        return y

    def _share(self, op: str, args: tuple, make) -> z3.ArithRef:
        simple = [z3.simplify(x) for x in args]
        key = (op, *(x.get_id() for x in simple))  # z3 hash-conses terms: equal terms, equal ids ...
        if key not in self._shared:
            self._shared[key] = make()
            self._alive.append(simple)  # ... while they live: a freed term's id can be reused
        return self._shared[key]

    def member(self, node: ir.Aggregate, env, j: int) -> z3.BoolRef:
        inner = {**env, node.var: j}
        return z3.And(self.present(j, env), *(self.encode(c, inner) for c in node.conds))

    def _aggregate(self, node: ir.Aggregate, env):
        if not self.generic:
            return super()._aggregate(node, env)
        self._fresh += 1
        if node.op in ("all", "any"):
            value = z3.Bool(f"{node.op}!{self._fresh}")
        else:
            value = z3.Real(f"{node.op}!{self._fresh}")
        # an aggregate over (a subset of) a set known to be empty takes its empty-set identity; the set is
        # empty at x_t and x_t+dt, not at an earlier state (a filter such as o.d < 30 m may hold there)
        empty = node.var == "o1" and level(env) == 0 and any(s <= set(node.conds) for s in self.empty_sets)
        if empty and node.op in ("sum", "count"):
            self.side.append(value == 0)
        elif empty and node.op in ("all", "any"):
            self.side.append(value == (node.op == "all"))
        if node.op in ("min", "max"):
            w = self.add_object()
            nonempty = z3.Bool(f"nonempty!{self._fresh}")
            self._nonempty[value.get_id()] = nonempty
            self.side.append(nonempty == self.member(node, env, w))  # w is a member iff the set is not empty
            if empty:
                self.side.append(z3.Not(nonempty))
            self.side.append(z3.Implies(nonempty, value == self.encode(node.body, {**env, node.var: w})))
            if self.has_member:
                self.side.append(z3.Implies(self.member(node, env, 0), nonempty))
        if node.op == "any":  # a true `any` has a member that makes it true: its witness
            w = self.add_object()
            self.side.append(z3.Implies(value, z3.And(self.member(node, env, w),
                                                      self.encode(node.body, {**env, node.var: w}))))
        if node.op == "sum":
            rest = z3.Real(f"rest!{self._fresh}")
            if self.has_member:
                member = self.member(node, env, 0)
                body = self.encode(node.body, {**env, node.var: 0})
                self.side.append(value == z3.If(member, body, 0) + rest)
            else:
                self.side.append(value == rest)
            if _terms_nonnegative(self.program, node):
                self.side.append(rest >= 0)
                self._nonnegative_sums.add(id(node))
        elif node.op == "count":
            self.side.append(value >= 0)
        self._quantified.append((node, dict(env), value))
        return value

    def _defined_aggregate(self, node: ir.Aggregate, env) -> z3.BoolRef:
        if not self.generic:
            return super()._defined_aggregate(node, env)
        value = self.encode(node, env)
        bound = tuple(sorted(env.items()))
        key = (node.conds, bound)
        generations = self._groups.setdefault(key, [])
        if not generations or generations[-1][1] is not None:  # the last one is closed: open another
            self._fresh += 1
            generations.append([z3.Bool(f"defined!{self._fresh}"), None, []])
        group = generations[-1]
        if all(a is not node for a in group[2]):
            group[2].append(node)
        out = group[0]
        if node.op in ("min", "max"):
            nonempty = self._nonempty[value.get_id()]
            self.hazards.append((z3.Not(nonempty), f"empty {node.op} in `{text(node)}`"))
            out = z3.And(out, nonempty)
        return out

    def close(self) -> None:
        """Facts of every quantified aggregate at every symbolic member (witnesses included), and each
        definedness group's counter-witness."""
        changed = True
        while changed:
            changed = False
            for k, (node, env, value) in enumerate(list(self._quantified)):
                for j in range(len(self.objects)):
                    if (k, j) in self._done or (node.op == "sum" and id(node) not in self._nonnegative_sums):
                        continue
                    self._done.add((k, j))
                    changed = True
                    member = self.member(node, env, j)
                    body = self.encode(node.body, {**env, node.var: j})
                    if node.op == "all":
                        self.side.append(z3.Implies(z3.And(value, member), body))
                    elif node.op == "any":
                        self.side.append(z3.Implies(z3.And(member, body), value))
                    elif node.op in ("min", "max"):
                        nonempty = self._nonempty[value.get_id()]
                        bound = value <= body if node.op == "min" else value >= body
                        self.side.append(z3.Implies(member, z3.And(nonempty, bound)))
                    elif node.op == "count":
                        self.side.append(z3.Implies(z3.And(member, body), value >= 1))
                    elif node.op == "sum":  # terms >= 0: each member's term is at most the sum
                        self.side.append(z3.Implies(member, value >= body))
            for (_, bound), generations in list(self._groups.items()):
                for group in list(generations):
                    if group[1] is not None:
                        continue
                    changed = True
                    witness = self.add_object()
                    group[1] = witness
                    ok = [self.member_ok(a, dict(bound), witness) for a in group[2]]
                    self.side.append(z3.Implies(z3.Not(group[0]), z3.Not(z3.And(*ok))))


def carried(fields: tuple[ir.FieldInfo, ...], moving: tuple[str, ...]) -> list[str]:
    """The fields a one-step model carries over unchanged: all but the `moving` ones and the step's own."""
    names = {f.name for f in fields}
    return [f.name for f in fields if not f.name.startswith(ir.NEXT) and ir.NEXT + f.name in names
            and f.name not in moving]


def _terms_nonnegative(program: ir.Program, node: ir.Aggregate) -> bool:
    symbols, facts = param_symbols(program)
    outer = sorted(free_vars(node.body) - {node.var})  # an enclosing lemma's member read inside the sum
    enc = AbstractEncoder(program, symbols, 1 + len(outer))
    value = enc.encode(node.body, {node.var: 0, **{v: i + 1 for i, v in enumerate(outer)}})
    verdict, _ = solve([*facts, *enc.side], value < 0)
    return verdict == "unsat"


def _unfold(node: ir.Node, program: ir.Program) -> ir.Node:
    while isinstance(node, ir.DefRef):
        node = program.def_body(node.name)
    return node


def member_free_hypotheses(lemma: ir.LemmaIR) -> bool:
    """Do the lemma's own hypotheses hold of every member once they hold at all? True when no `assume`
    speaks of the generic member: then a proof of a sum's term (or an `all`'s body) at a generic member
    is a proof for each member, hence of the sum. An `assume o.d >= eps` holds of o alone: another
    member need not meet it, and `collision == 0` is not o's term (audit 2026-12-15, finding 1)."""
    if lemma.for_var is None:
        return True
    return not any("o1" in free_vars(a) for _, a in lemma.assumptions)


def decompose(node: ir.Node, lemma: ir.LemmaIR, program: ir.Program) -> ir.Node:
    """A conclusion about all members of the lemma's set -> the same for the generic member `o1`:
    only where the hypotheses hold of every member (member_free_hypotheses); else the conclusion stays
    whole, proved from the aggregates' abstraction."""
    if lemma.for_var is None or not member_free_hypotheses(lemma):
        return node
    members = {lemma.member, tuple(ir.to_next(c) for c in lemma.member)}
    if isinstance(node, ir.Binary) and node.op == "and":
        return ir.Binary(node.ty, "and", decompose(node.left, lemma, program),
                         decompose(node.right, lemma, program))
    if isinstance(node, ir.Binary) and node.op in ("eq", "le") and isinstance(node.right, ir.Const) \
            and node.right.value == 0:
        agg = _unfold(node.left, program)
        if isinstance(agg, ir.Aggregate) and agg.op == "sum" and agg.conds in members and agg.var == "o1":
            return ir.Binary(node.ty, node.op, agg.body, node.right)
    agg = _unfold(node, program)
    if isinstance(agg, ir.Aggregate) and agg.op == "all" and agg.conds in members and agg.var == "o1":
        return agg.body
    return node


def _branch_cases(body: ir.Node, encode) -> list[tuple[str, z3.BoolRef]]:
    """The branches of the controller's first `if` outside any aggregate: [(label, condition)]."""
    piece = _first_piecewise(body)
    if piece is None:
        return [("all", z3.BoolVal(True))]
    cases: list[tuple[str, z3.BoolRef]] = []
    earlier: list[z3.BoolRef] = []
    for i, (cond, _) in enumerate(piece.cases):
        c = encode(cond)
        cases.append((f"branch {i + 1}", z3.And(*[z3.Not(e) for e in earlier], c)))
        earlier.append(c)
    cases.append(("else", z3.And(*[z3.Not(e) for e in earlier])))
    return cases


def _first_piecewise(node: ir.Node) -> ir.Piecewise | None:
    if isinstance(node, ir.Piecewise):
        return node
    if isinstance(node, ir.Aggregate):  # its `if`s speak of a bound object: no case of the state
        return None
    for child in node.children():
        found = _first_piecewise(child)
        if found is not None:
            return found
    return None


# ---------------------------------------------------------------- the side conditions of a cite

def check_schema(program: ir.Program) -> None:
    """The one-step model moves ego.v with ego.a and each object's d and v: the world must declare them."""
    for part, name in NEEDED_FIELDS:
        fields = program.ego if part == "ego" else program.objects
        if not any(f.name == name for f in fields):
            where = program.ego[0].span if program.ego else None
            have = [f"ego.{f.name}" for f in program.ego] + [f"object.{f.name}" for f in program.objects]
            raise RulebookError(
                f"`rulebook check` needs the world field `{part}.{name}`: its one-step model moves ego.v by ego.a "
                f"and each object's d and v; this world has {', '.join(have) or 'no fields'}",
                where)
        info = next(f for f in fields if f.name == name)
        dim, what = NEEDED_DIMS[(part, name)]
        if not isinstance(info.ty, ir.FloatT) or info.ty.dim != dim:
            raise RulebookError(
                f"`rulebook check` steps the world field `{part}.{name}` as {what}; this world declares it "
                f"`{info.ty}`", info.span)


def check_cites(program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR]) -> None:
    """A cite is sound only of a lemma about the same controller, over a superset of the citing lemma's
    set (a `for` lemma cited by a `for` lemma), and, for an invariant, by a lemma that takes a step
    (it contributes its inductive step). The model is checked at proof time (only lemmas proved under
    the same model are cited). Anything else is an error at the cite."""
    spans = getattr(lemma, "cite_spans", ()) or ()
    for i, name in enumerate(lemma.cites):
        span = spans[i] if i < len(spans) else lemma.span
        cited = lemmas[name]
        if cited.kind == "invariant" and not (lemma.kind == "invariant" or _speaks_of_next(lemma, lemmas, program)):
            raise RulebookError(
                f"`{lemma.name}` cannot cite invariant `{name}`: an invariant proves its inductive step (INV at x_t "
                f"=> INV at x_t+dt), never that it holds now, and `{lemma.name}` takes no step", span)
        if cited.controller != lemma.controller:
            raise RulebookError(
                f"`{lemma.name}` (controller `{lemma.controller}`) cannot cite `{name}`: it was proved for controller "
                f"`{cited.controller}`, and a step of another controller is another statement", span)
        if cited.for_var is not None and lemma.for_var is None:
            raise RulebookError(
                f"`{lemma.name}` cannot cite `{name}`: `{name}` speaks of a member of {cited.for_set} "
                f"(`for {cited.for_var} in {cited.for_set}`) and `{lemma.name}` has no `for`", span)
        try:
            inside = cited.for_var is None or _subset(program, lemma.member, cited.member)
        except _SetWithAggregate as e:
            raise RulebookError(
                f"`{lemma.name}` cannot cite `{name}`: the filter of {lemma.for_set} or {cited.for_set} reads "
                f"the aggregate `{e}`, so whether a member of one is a member of the other depends on the other "
                "objects; the checker decides set inclusion only for filters about the object itself", span) from None
        if not inside:
            raise RulebookError(
                f"`{lemma.name}` cannot cite `{name}`: `{name}` is proved for members of {cited.for_set}, and a "
                f"member of {lemma.for_set} is not always one (the checker cannot prove {lemma.for_set} ⊆ "
                f"{cited.for_set})", span)


def _aggregate_in(conds: tuple[ir.Node, ...], program: ir.Program) -> ir.Aggregate | None:
    """The first aggregate a set's filter reads (through definitions), or None."""
    return next((n for c in conds for n in ir.walk_with_defs(c, program) if isinstance(n, ir.Aggregate)), None)


def _subset(program: ir.Program, inner: tuple[ir.Node, ...], outer: tuple[ir.Node, ...]) -> bool:
    """Is every member of `inner` one of `outer`? Decided for one object, which is a proof only when
    membership speaks of that object alone (the ego and the parameters aside): a filter that reads an
    aggregate (`count(objects) <= 1`) depends on the other objects, and is refused by name (audit
    2026-12-15, finding 4)."""
    if inner == outer:
        return True
    agg = _aggregate_in(inner, program) or _aggregate_in(outer, program)
    if agg is not None:
        raise _SetWithAggregate(text(agg))
    symbols = {p.name: z3.Real(f"param.{p.name}") for p in program.params}
    enc = Z3Encoder(program, symbols, 1)
    env = {"o1": 0}
    facts = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    a = z3.And(*(enc.encode(c, env) for c in inner))
    b = z3.And(*(enc.encode(c, env) for c in outer))
    s = z3.Solver()
    s.set("timeout", 5000)
    s.add(*facts, *enc.side, *enc.world_constraints(), a, z3.Not(b))
    return s.check() == z3.unsat


# ---------------------------------------------------------------- one obligation as a query

def parameter_facts(program: ir.Program, enc: Z3Encoder, fixed: Mapping[str, object]) -> tuple[list, list[str]]:
    facts = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    constrained = [f"{p.name}: {text(p.constraint)}" for p in program.params if p.constraint is not None]
    free = [p.name for p in program.params if p.name not in fixed]
    described = []
    if free:
        described.append("parameters symbolic: " + ", ".join(free) + (
            " (every finite real the rule file's `where` constraints allow: " + "; ".join(constrained) + ")"
            if constrained else " (every finite real)"))
    for name in sorted(fixed):
        described.append(f"parameter {name} = {fixed[name]:g} (fixed)")
    return facts, described


def build(program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], step: StepModel,
          params: Mapping[str, object] | None, part: str = "step",
          usable: Collection[str] | None = None, n_objects: int | None = None,
          deadline: float | None = None) -> tuple[LemmaEncoder, Query]:
    """Encode one lemma (or one obligation of an invariant: part = init | step | rules | bmc).

    `params`: fixed parameter values (--param); the others are symbolic. `usable`: the cited lemmas
    proved under this model (None: all). A cite that is not proved is left out: a proof from an
    unproved hypothesis is no proof, while a counterexample found without it still is one.
    `n_objects`: a concrete world of that many objects (exact aggregates; a counterexample search)
    instead of the generic abstraction."""
    fixed = dict(params or {})
    generic = n_objects is None
    has_member = lemma.for_var is not None
    symbols = {p.name: fixed.get(p.name, z3.Real(f"param.{p.name}")) for p in program.params}
    count = (1 if has_member else 0) if n_objects is None else n_objects
    enc = LemmaEncoder(program, symbols, count, generic, deadline, has_member)
    if not has_member and lemma.member:  # a `for` lemma's empty case (program.empty_case): its set is empty
        enc.empty_sets += [frozenset(lemma.member), frozenset(ir.to_next(c) for c in lemma.member)]
    env = {"o1": 0} if has_member else {}
    facts, described = parameter_facts(program, enc, fixed)
    stepping = lemma.kind == "invariant" or _speaks_of_next(lemma, lemmas, program)
    dt = enc.encode(ir.Param(ir.FloatT(None), "dt")) if any(p.name == "dt" for p in program.params) else None
    if stepping and dt is None:
        raise RulebookError("`rulebook check` needs a parameter `dt` (the control period) for a lemma about a step",
                            lemma.span)
    facts.append(enc.ego["v"] >= 0)
    if stepping:
        ego_v_next, ego_s = step.z3_step(enc.ego["v"], enc.ego["a"], dt, enc.fresh, enc.definitions)
        facts += [enc.ego["next:v"] == ego_v_next, enc.ego["travel"] == ego_s]
        described.append(f"one step of the `{step.name}` model; ego.v >= 0; the objects and their lanes stay "
                         "the same")
    else:
        described.append("ego.v >= 0 (a statement about x_t: no step is taken)")
    # ---- ground-truth perception: the command is the controller's
    ctrl = ir.DefRef(ir.FloatT(None), f"ctrl:{lemma.controller}")
    facts.append(enc.ego["a"] == enc.encode(ctrl))
    reads = _fields_read(lemma, lemmas, program)
    frozen = sorted({f"ego.{n}" for n in carried(program.ego, EGO_MOVING) if f"ego.{ir.NEXT}{n}" in reads}
                    | {f"obj.{n}" for n in carried(program.objects, STEP_FIELDS) if f"obj.{ir.NEXT}{n}" in reads})
    if frozen:  # audit 2026-12-15, finding 9: the record says what the step holds constant
        described.append("held constant by the one-step model (it moves only ego.v, ego.a and each object's d "
                         "and v): next(f) = f for " + ", ".join(frozen))
    next_command = stepping and (lemma.kind == "invariant" or "ego.next:a" in reads)
    if next_command:
        facts.append(enc.ego["next:a"] == enc.encode(ir.to_next(ctrl)))
    described.append(f"ego.a = {lemma.controller}(x_t)" + (f", next(ego.a) = {lemma.controller}(x_t+dt)"
                     if next_command else "") + " (ground-truth perception)")
    if has_member:
        facts.append(z3.And(enc.objects[0]["valid"], *(enc.encode(c, env) for c in lemma.member)))
        described.append(f"`{lemma.for_var}` is any member of {lemma.for_set}")
    described.append("any number of objects" if generic else f"a world of exactly {n_objects} objects (search)")
    # ---- cited lemmas (their side conditions: check_cites)
    for name in lemma.cites if generic else ():
        if usable is not None and name not in usable:
            described.append(f"`{name}` is not proved under this model: not cited")
            continue
        cited = lemmas[name]
        assert cited.show is not None  # every lemma and invariant has a conclusion (the grammar's)
        premise = [_guarded(enc, a, env) for _, a in cited.assumptions]
        if cited.kind == "invariant":  # what an invariant proves: its inductive step, never "it holds now"
            if not stepping:
                raise RulebookError(f"`{lemma.name}` cites invariant `{name}`, whose proved part is a step; "
                                    f"`{lemma.name}` takes none", lemma.span)
            premise.append(_guarded(enc, cited.show, env))
            conclusion = enc.encode(decompose(ir.to_next(cited.show), cited, program), env)
            described.append(f"cites `{name}` (its inductive step)")
        else:
            conclusion = enc.encode(decompose(cited.show, cited, program), env)
            described.append(f"cites `{name}`")
        facts.append(z3.Implies(z3.And(*premise), conclusion))
    # ---- the statement
    zero = ir.Const(ir.FloatT(None), 0.0)
    rules_zero = [ir.Binary(ir.BoolT(), "eq", ir.DefRef(r.body.ty, f"rule:{r.name}"), zero) for r in program.rules]
    assert lemma.show is not None
    if lemma.kind == "invariant":
        inv = lemma.show
        assert lemma.init is not None  # an invariant has `init` (the grammar's)
        if part == "init":
            facts.append(_guarded(enc, lemma.init, env))
            goals = [decompose(inv, lemma, program)]
        elif part == "step":
            facts.append(_guarded(enc, inv, env))
            goals = [decompose(ir.to_next(inv), lemma, program)]
        elif part == "rules":  # inv => every rule is 0
            facts.append(_guarded(enc, inv, env))
            goals = [decompose(g, lemma, program) for g in rules_zero]
        else:  # bmc: from init, every rule is 0 at x_0 and after one step
            facts.append(_guarded(enc, lemma.init, env))
            goals = [decompose(g, lemma, program) for g in rules_zero] + [
                decompose(ir.to_next(g), lemma, program) for g in rules_zero]
    else:
        goals = [decompose(lemma.show, lemma, program)]
    statement = z3.And(*[enc.encode(g, env) for g in goals])
    # the command must be a number where the statement depends on it: through ego.a or the ego's motion
    # (an invariant's obligations speak of every rule and of the next state: always)
    needs_command = lemma.kind == "invariant" or bool(reads & {"ego.a", "ego.next:v", "ego.next:a", "ego.travel",
                                                               "obj.next:d"})
    defined = [enc.defined(g, env) for g in goals]
    if needs_command:
        defined.append(enc.defined(ctrl))
    if next_command:
        defined.append(enc.defined(ir.to_next(ctrl)))
    definedness = z3.simplify(z3.And(*defined))
    goal = z3.And(statement, definedness)
    for label, a in lemma.assumptions:
        facts.append(_guarded(enc, a, env))
        described.append(f"assume {label}: {text(a)}")
    now = _branch_cases(program.def_body(ctrl.name), lambda c: enc.encode(c, {}))
    later = _branch_cases(program.def_body(ir.NEXT + ctrl.name), lambda c: enc.encode(c, {})) if next_command \
        else [("-", z3.BoolVal(True))]
    stops = [("-", z3.BoolVal(True))]
    if stepping:  # does the ego stop inside the step? (the models' own piecewise condition)
        halt = z3.And(enc.ego["v"] >= 0, enc.ego["v"] + enc.ego["a"] * dt < 0)
        stops = [("ego stops", halt), ("ego moves", z3.Not(halt))]
    cases = [(f"x_t: {a}; x_t+dt: {b}; {c}" if next_command else f"x_t: {a}; {c}", z3.And(ca, cb, cc))
             for (a, ca), (b, cb), (c, cc) in itertools.product(now, later, stops)]
    history = _History(enc, step, dt, ctrl, lemma)
    while True:  # earlier states read (by the statement, a controller at an earlier state, a witness)
        known = (len(enc.earlier_fields), len(enc.objects))
        connected = history.connect()
        if generic:
            enc.close()
        if not connected and known == (len(enc.earlier_fields), len(enc.objects)):
            break
    facts += history.facts
    if enc.pos is not None:
        if lemma.kind == "invariant" and part in ("init", "bmc"):  # x_0 of a realization: its first state
            facts.append(enc.pos == 0)
        described.append(history.describe(lemma.kind == "invariant" and part in ("init", "bmc")))
    # every symbolic object whose motion is read (witnesses included) takes the step; the others' next
    # fields occur nowhere, so their step facts could only be satisfied
    for j, obj in enumerate(enc.objects):
        if not stepping or j not in enc.moving:
            continue
        v_next, s = step.z3_step(obj["v"], obj["acc"], dt, enc.fresh, enc.definitions)
        facts += [obj["next:v"] == v_next, obj["travel"] == s,
                  obj["next:d"] == obj["d"] + obj["travel"] - enc.ego["travel"]]
    n_cited = sum(usable is None or name in usable for name in lemma.cites) if generic else 0
    return enc, Query([*facts, *enc.side, *enc.world_constraints()], goal, cases, described, enc.definitions, n_cited,
                      statement, definedness, list(enc.hazards))


class _History:
    """The one-step model over the earlier states a lemma reads (`prev`): where the state `at` (< 0) exists
    (x_t's index time.pos >= -at), it reaches the state at `at` + 1 by one step of the model: ego.v >= 0
    there, ego.a is the controller's command at that state (ground-truth perception), and an object present
    at both states moves its d and v with an arbitrary acceleration; presence and every other field are
    each state's own (objects appear, leave, cut in). So a proof covers every such history; states more
    than MAX_HISTORY steps back stay arbitrary."""

    def __init__(self, enc: LemmaEncoder, step: StepModel, dt, ctrl: ir.DefRef, lemma: ir.LemmaIR):
        self.enc, self.step, self.dt, self.ctrl, self.lemma = enc, step, dt, ctrl, lemma
        self.done: set[tuple[int, str | int]] = set()
        self.facts: list[z3.BoolRef] = []
        self.beyond = False  # some state read lies more than MAX_HISTORY steps back

    def connect(self) -> bool:
        """Step facts for every earlier state read since the last call; whether there was any."""
        enc = self.enc
        pending = [key for key in list(enc.earlier_fields) if key not in self.done]
        for at, who in pending:
            self.done.add((at, who))
            if -at > MAX_HISTORY:
                self.beyond = True
                continue
            if self.dt is None:
                raise RulebookError("`rulebook check` needs a parameter `dt` (the control period) for a lemma about "
                                    "earlier states (prev)", self.lemma.span)
            exists = enc.position() >= -at
            if who == "ego":
                v, a, travel = (enc.earlier(at, "ego", n) for n in ("v", "a", "travel"))
                command = enc.encode(self.ctrl, {AT: at})
                v_next, s = self.step.z3_step(v, a, self.dt, enc.fresh, enc.definitions)
                after = enc.earlier(at + 1, "ego", "v")
                self.facts.append(z3.Implies(exists, z3.And(v >= 0, a == command, after == v_next, travel == s)))
            else:
                d, v, acc, travel = (enc.earlier(at, who, n) for n in ("d", "v", "acc", "travel"))
                v_next, s = self.step.z3_step(v, acc, self.dt, enc.fresh, enc.definitions)
                # the object's gap and speed follow the model only where it is present at both states
                both = z3.And(enc.earlier(at, who, "valid"), enc.earlier(at + 1, who, "valid"))
                self.facts.append(z3.Implies(z3.And(exists, both), z3.And(
                    enc.earlier(at + 1, who, "v") == v_next, travel == s,
                    enc.earlier(at + 1, who, "d") == d + travel - enc.earlier(at, "ego", "travel"))))
        return bool(pending)

    def describe(self, first: bool) -> str:
        depth = max((-at for at, _ in self.done), default=0)
        if first:
            return "x_0 is the first state of its realization (time.pos = 0: prev takes its first-state value)"
        states = min(depth, MAX_HISTORY)
        out = ("earlier states (prev, past windows): x_t is state n >= 0 of its realization, any n (n = 0: the "
               f"first, where prev takes its first-state value); each of the {states} state(s) before x_t that "
               f"exists (n >= k) reaches the next by one step of the `{self.step.name}` model, with ego.v >= 0, "
               f"ego.a = {self.lemma.controller}(that state); objects may appear, leave or change lane or any "
               "other field between those states, and one present at both moves by the model with any "
               "acceleration")
        if self.beyond:
            out += f"; states more than {MAX_HISTORY} steps before x_t are arbitrary (not constrained by the model)"
        return out


def _guarded(enc: LemmaEncoder, node: ir.Node, env) -> z3.BoolRef:
    """A hypothesis holds where it is defined; where it is not (an inf or nan inside), it constrains
    nothing: the statement must then hold whatever the hypothesis's IEEE value is."""
    value = enc.encode(node, env)
    d = enc.defined(node, env)
    return value if z3.is_true(d) else z3.Implies(d, value)


def _statements(lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR]) -> list[ir.Node]:
    """The lemma's assumptions and conclusion, and those of the lemmas it cites."""
    out = [a for _, a in lemma.assumptions] + [lemma.show] + [
        x for name in lemma.cites for x in (lemmas[name].show, *(a for _, a in lemmas[name].assumptions))]
    return [x for x in out if x is not None]


def _fields_read(lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], program: ir.Program) -> set[str]:
    """Every world field the lemma's statements read, through definitions (`ego.next:a`, `obj.d`...)."""
    return ir.fields_read(_statements(lemma, lemmas), dict(program.defs))


def _speaks_of_next(lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], program: ir.Program) -> bool:
    for node in _statements(lemma, lemmas):
        for n in ir.walk(node):
            if isinstance(n, ir.EgoField | ir.ObjField | ir.DefRef) and (
                    n.name.startswith(ir.NEXT) or getattr(n, "name", "") in ir.STEP_QUANTITIES):
                return True
    return False


LEAN_TIMEOUT_S = 1.0  # the lean query of a citing lemma: either fast or not the way to prove it


def _decide(session: Session, q: Query, i: int, timeout_s: float, lean_first: bool) -> tuple[Answer, int]:
    """Case i: the statement, then its definedness (each: the lean query first for a citing lemma, then
    the whole one). Returns (the first answer that is not unsat, or unsat; queries run)."""
    runs = 0
    goals = [0] if z3.is_true(q.definedness) else [0, 1]
    for g in goals:
        if lean_first and q.definitions:
            lean = session.ask((i, True, g), min(timeout_s, LEAN_TIMEOUT_S))
            runs += 1
            if lean.status == "unsat":  # a sat here may hinge on a left-out definition: only the whole query says
                continue
        answer = session.ask((i, False, g), timeout_s)
        runs += 1
        if answer.status != "unsat":
            return answer, runs
    return Answer("unsat"), runs


def prove(program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], step: StepModel,
          timeout_s: float, params: Mapping[str, object] | None = None,
          usable: Collection[str] | None = None, n_objects: int | None = None) -> EngineResult:
    """Decide one lemma case by case; `usable` as in `build` (the cited lemmas proved under this model).

    A `counterexample` here is z3's model: run.py replays it and keeps it only if the replay violates
    the statement. An invariant: proved by its three induction parts; otherwise its `bmc` part (a trace
    from `init`) is the refutation to look for."""
    queries = 0
    searches = []
    if lemma.kind == "invariant":
        # a trace from init, in concrete worlds of 1, 2 objects (exact aggregates: a model is a world), at
        # the file's parameter values (a trace there is a trace: the defaults satisfy the constraints;
        # the problem is nearly linear) and with the parameters symbolic. The first search runs before the
        # induction (cheap, and a false invariant is refuted at once), the others only if it fails.
        defaults = {p.name: p.default for p in program.params if p.name not in (params or {})}
        searches = list(itertools.product(({**defaults, **(params or {})}, params), BMC_OBJECTS))
        trace = _search_trace(program, lemma, lemmas, step, timeout_s, usable, searches[:1])
        queries += trace.queries
        if trace.status == "counterexample":
            return trace
    parts = ("init", "rules", "step") if lemma.kind == "invariant" else ("step",)
    described: list[str] = []
    unknown: list[str] = []
    failed: list[str] = []
    for part in parts:
        result = _decide_part(program, lemma, lemmas, step, timeout_s, params, usable, part, n_objects)
        queries += result.queries
        described = described or result.assumptions
        if result.status == "counterexample":
            if lemma.kind != "invariant":
                result.queries = queries
                return result
            failed.append(f"{part}: {result.case}")
            break
        if result.status == "unknown":
            unknown.append(result.reason)
    if lemma.kind == "invariant" and (failed or unknown):
        trace = _search_trace(program, lemma, lemmas, step, timeout_s, usable, searches[1:])
        queries += trace.queries
        if trace.status == "counterexample":
            return trace
        why = "; ".join([*(f"not inductive ({f})" for f in failed), *unknown])
        return EngineResult("unknown", reason=f"{why}; and no rule is violated within one step of `init`"
                            + (f" ({trace.reason})" if trace.reason else ""), queries=queries, assumptions=described)
    if unknown:
        return EngineResult("unknown", reason="; ".join(unknown), queries=queries, assumptions=described)
    objects = "any number of objects" if n_objects is None else f"{n_objects} objects"
    empty = empty_case(lemma, lemmas) if n_objects is None else None
    if empty is not None:  # a `for` lemma's statement about the world holds when its set is empty too
        sub = prove(program, empty, lemmas, step, timeout_s, params, usable)
        queries += sub.queries
        if sub.status not in ("proved", "vacuous"):  # vacuous: no state has an empty set and the premises
            sub.lemma = sub.lemma or empty
            sub.case = f"{empty.assumptions[-1][0]}: {sub.case}" if sub.case else sub.case
            sub.reason = f"{empty.assumptions[-1][0]}: {sub.reason}" if sub.reason else sub.reason
            sub.queries = queries
            return sub
        described = [*described, f"also when {lemma.for_set} is empty (" + (
            "proved" if sub.status == "proved" else "no state meets the premises then") + ")"]
    premises = _premises_satisfiable(program, lemma, lemmas, step, timeout_s, params, usable)
    queries += premises.queries
    if premises.status != "proved":
        premises.queries, premises.assumptions = queries, described
        return premises
    return EngineResult("proved", queries=queries, assumptions=described, objects=objects)


def _always(facts: list) -> Callable[[Hashable], list]:
    """A Session's query maker that gives the same assertions for every key."""
    return lambda _key: facts


PREMISE_OBJECTS = (1, 2, 0)  # the concrete worlds in which a state meeting the premises is looked for


def _premises_satisfiable(program, lemma, lemmas, step, timeout_s, params, usable) -> EngineResult:
    """A proof from premises no state meets proves nothing: `vacuous` when the facts, the assumptions
    (and an invariant's `init`) have no model even in the abstraction (which every real world satisfies),
    `proved` (i.e. satisfiable) once a concrete world of 1, 2 or 0 objects meets them (exact aggregates:
    a model there is a world), else `unknown` (audit 2026-12-15, finding 2)."""
    part = "init" if lemma.kind == "invariant" else "step"
    queries = 0
    try:
        _, q = build(program, lemma, lemmas, step, params, part, usable,
                     deadline=time.perf_counter() + max(timeout_s, 1.0) * 3)
    except EncodingLimit as e:
        return EngineResult("unknown", reason=f"premises: {e}")
    with Session(lambda _key: q.facts()) as session:
        answer = session.ask(("premises", "generic"), timeout_s)
    queries += 1
    if answer.status == "unsat":
        what = "the assumptions" + (" and `init`" if lemma.kind == "invariant" else "")
        return EngineResult("vacuous", queries=queries, reason=(
            f"no state meets {what} together with the model's facts (the step, the controller's command, "
            "the parameters' constraints): the statement holds vacuously"))
    if answer.status == "unknown":
        return EngineResult("unknown", queries=queries,
                            reason=f"premises: z3 cannot tell whether any state meets them ({answer.reason})")
    reasons = []
    for n in PREMISE_OBJECTS:
        if n == 0 and lemma.for_var is not None:
            continue
        try:
            _, q = build(program, lemma, lemmas, step, params, part, usable, n_objects=n,
                         deadline=time.perf_counter() + max(timeout_s, 1.0) * 3)
        except EncodingLimit as e:
            reasons.append(f"{n} objects: {e}")
            continue
        with Session(_always(q.facts())) as session:
            answer = session.ask(("premises", n), min(timeout_s, BMC_TIMEOUT_S))
        queries += 1
        if answer.status == "sat":
            return EngineResult("proved", queries=queries)
        reasons.append(f"{n} objects: {answer.status}")
    return EngineResult("unknown", queries=queries, reason=(
        "premises: satisfiable in the abstraction, but no world of 0-2 objects meets them ("
        + "; ".join(reasons) + ")"))


def _search_trace(program, lemma, lemmas, step, timeout_s, usable, searches) -> EngineResult:
    """An invariant's refutation: a state satisfying `init` from which a rule is > 0 within one step."""
    queries, reasons = 0, []
    for values, n in searches:
        trace = _decide_part(program, lemma, lemmas, step, min(timeout_s, BMC_TIMEOUT_S), values, usable, "bmc", n)
        queries += trace.queries
        if trace.status == "counterexample":
            trace.objects, trace.queries = ("the abstraction's objects" if n is None else f"{n} objects"), queries
            return trace
        reasons.append(trace.reason)
    return EngineResult("unknown", reason="; ".join(r for r in reasons if r)[:300], queries=queries)


def _decide_part(program, lemma, lemmas, step, timeout_s, params, usable, part, n_objects) -> EngineResult:
    started = time.perf_counter()
    try:
        enc, q = build(program, lemma, lemmas, step, params, part, usable, n_objects,
                       deadline=started + max(timeout_s, 1.0) * 3)
    except EncodingLimit as e:
        return EngineResult("unknown", reason=f"{part}: {e}", part=part)
    unknown: list[str] = []
    queries = 0
    with Session(q.assertions) as session:
        for i, (label, _) in enumerate(q.cases):
            t0 = time.perf_counter()
            answer, n = _decide(session, q, i, timeout_s, lean_first=q.cites > 0)
            queries += n
            if answer.status == "sat":
                assert answer.model is not None  # a sat answer carries its model
                where = label if lemma.kind == "lemma" else f"{part}: {label}"
                why = _undefined(q, answer.model) if _holds(q.statement, answer.model) else ""
                why = _located(why, program, lemma, lemmas) if why else ""
                if why:
                    where = f"{where}; undefined: {why}"
                return EngineResult("counterexample", model=answer.model, case=where, queries=queries,
                                    assumptions=q.assumptions, part=part)
            if answer.status == "unknown":
                unknown.append(f"{part}/{label}: {answer.reason or 'z3 gave up'} ({time.perf_counter() - t0:.2f} s)")
    if unknown:
        return EngineResult("unknown", reason="; ".join(unknown), queries=queries, assumptions=q.assumptions, part=part)
    return EngineResult("proved", queries=queries, assumptions=q.assumptions, part=part)


def _substitution(model: Mapping[str, tuple]) -> list:
    subst = []
    for name, (_, value) in model.items():
        if isinstance(value, bool):
            subst.append((z3.Bool(name), z3.BoolVal(value)))
        elif value == value and "!" not in name and not name.startswith("obj.class"):
            subst.append((z3.Real(name), z3.RealVal(value)))
    return subst


def _holds(term: z3.BoolRef, model: Mapping[str, tuple]) -> bool:
    """Does the model (its values substituted) make `term` true? False when that cannot be told."""
    try:
        return z3.is_true(z3.simplify(z3.substitute(term, *_substitution(model))))
    except z3.Z3Exception:
        return False


def _undefined(q: Query, model: Mapping[str, tuple]) -> str:
    """Which place left the reals in a counterexample: the first hazard whose condition the model makes
    true (the model's values, substituted; '' when none does)."""
    if not q.hazards:
        return ""
    subst = []
    for name, (_, value) in model.items():
        if isinstance(value, bool):
            subst.append((z3.Bool(name), z3.BoolVal(value)))
        elif value == value:
            subst.append((z3.Real(name), z3.RealVal(value)))
    for cond, what in q.hazards:
        try:
            if z3.is_true(z3.simplify(z3.substitute(cond, *subst))):
                return what
        except z3.Z3Exception:
            continue
    return ""


def _located(what: str, program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR]) -> str:
    """A hazard's description (its expression in backticks) with where it is written: file:line:column of
    the first declaration holding that expression (the lemma, a cited lemma, a rule, a controller), as
    `x/0 in `(a / b)` at f.rb:3:1 (rule `r`)`. IR expressions carry no position of their own, so the place
    is the declaration's; an expression inside a def is placed at the first declaration that uses the def."""
    parts = what.split("`")
    if len(parts) < 3 or not parts[1]:
        return what
    snippet, stepped = parts[1], "next(" in parts[1]

    def holds(root: ir.Node, through: Collection[str]) -> bool:
        for n in ir.walk(root):
            if isinstance(n, ir.DefRef) and n.name.replace(ir.NEXT, "") in through:
                return True
            if text(n) == snippet or (stepped and text(ir.to_next(n)) == snippet):
                return True
        return False

    defs: list[str] = []  # the defs whose body holds it, innermost first (program.defs is in dependency order)
    for name, body in program.defs:
        if holds(body, defs):
            defs.append(name)

    def roots(lem: ir.LemmaIR) -> list[ir.Node]:
        return [*(n for _, n in lem.assumptions), *(x for x in (lem.show, lem.init) if x is not None)]

    places = [(lemma.span, f"lemma `{lemma.name}`", roots(lemma))]
    places += [(lemmas[c].span, f"lemma `{c}`", roots(lemmas[c])) for c in lemma.cites if c in lemmas]
    places += [(r.span, f"rule `{r.name}`", [r.body]) for r in program.rules]
    places += [(c.span, f"controller `{c.name}`", [c.body]) for c in program.controllers]
    for span, label, nodes in places:
        if any(holds(root, ()) for root in nodes):
            return f"{what} at {span} ({label})"
        if defs and any(holds(root, defs) for root in nodes):
            return f"{what} at {span} (def `{defs[0]}`, used in {label})"
    return what
