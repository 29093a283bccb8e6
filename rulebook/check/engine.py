"""The z3 engine: a lemma -> z3 queries (one per case) -> PROVED / COUNTEREXAMPLE / UNKNOWN.

A lemma `for o in S` is proved for a *generic member* o of S, so that it holds for any number of
objects: o is the only symbolic object; every aggregate over the other objects becomes a fresh symbol
that keeps only what must hold of it given o (min <= body(o), all -> P(o), a sum of non-negative terms
>= body(o)...), and a conclusion `sum(t for o in S) == 0` or `all(P for o in S)` is proved term by
term. A lemma without `for` is proved over a bounded number of symbolic objects, and says so.

Facts of every query: parameter constraints; the one-step model (ego and objects, with each body's
`travel`); ego.a = the controller at x_t and next(ego.a) = the controller at x_{t+dt} (ground-truth
perception); the set of objects is the same at t and t+dt; cited lemmas (proved earlier under the same
model) as hypotheses; the assumptions. Cases: the branches of the controller's `if` at x_t and at
x_{t+dt}, and whether the ego stops inside the step, each case its own query. A citing lemma's case is
first tried as a *lean* query, without the nonlinear definitions (Query): a proof by its steps is
what citing is for, and z3 decides those small problems in milliseconds where the whole one times out.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field

import z3

from rulebook import ir
from rulebook.backends.z3_backend import Z3Encoder
from rulebook.check.models import StepModel
from rulebook.check.program import STEP_FIELDS
from rulebook.check.solver import Answer, Session

BOUNDED_OBJECTS = 2
EGO_MOVING = ("v", "a")  # the ego's fields a step changes (next(ego.a) is the controller's next command)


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

    def facts(self, lean: bool = False) -> list:
        return self.solver_facts if lean else [*self.solver_facts, *self.definitions]

    def assertions(self, key: tuple[int, bool]) -> list:
        """Query (case i, lean?): its facts, the case, and the negated goal."""
        i, lean = key
        return [*self.facts(lean), self.cases[i][1], z3.Not(self.goal)]


@dataclass
class EngineResult:
    status: str  # "proved" | "counterexample" | "unknown"
    reason: str = ""
    model: dict | None = None
    case: str | None = None
    queries: int = 0
    assumptions: list[str] = field(default_factory=list)


class LemmaEncoder(Z3Encoder):
    """Z3Encoder over the step program; in generic mode aggregates are abstracted around symbolic members.

    Generic mode: object 0 is the lemma's generic member. A `min`/`max` over a non-empty set equals its
    body at a *witness*, a fresh symbolic object that is a member (any real world has one: the argmin),
    and is <= (>=) its body at every symbolic member. `all`/`any` hold of every symbolic member. A sum
    is object 0's term plus the others' (>= 0 when every term is). These facts hold in every world with
    any number of objects, so a proof from them does too.
    """

    def __init__(self, program: ir.Program, params: Mapping, n_objects: int, generic: bool):
        self._shared: dict[tuple, z3.ArithRef] = {}
        self._alive: list = []
        self.definitions: list[z3.BoolRef] = []  # nonlinear facts that define a fresh symbol (Query.definitions)
        super().__init__(program, params, n_objects)
        self.generic = generic
        self._quantified: list[tuple[ir.Aggregate, dict, z3.ExprRef]] = []  # facts for every member
        self._done: set[tuple[int, int]] = set()
        self._nonnegative_sums: set[int] = set()
        for name in carried(program.ego, EGO_MOVING):
            self.ego[ir.NEXT + name] = self.ego[name]

    def add_object(self) -> int:
        """A symbolic object whose carried fields (class, lane, a_brake...) are one symbol at t and t+dt:
        the step keeps them, and one symbol instead of two equal ones spares z3 the equations."""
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
        return z3.And(self.objects[j]["valid"], *(self.encode(c, inner) for c in node.conds))

    def _aggregate(self, node: ir.Aggregate, env):
        if not self.generic:
            return super()._aggregate(node, env)
        self._fresh += 1
        if node.op in ("all", "any"):
            value = z3.Bool(f"{node.op}!{self._fresh}")
        else:
            value = z3.Real(f"{node.op}!{self._fresh}")
        if node.op in ("min", "max"):
            w = self.add_object()
            nonempty = z3.Bool(f"nonempty!{self._fresh}")
            self.side.append(nonempty == self.member(node, env, w))  # w is a member iff the set is not empty
            self.side.append(z3.Implies(nonempty, value == self.encode(node.body, {**env, node.var: w})))
            self.side.append(z3.Implies(self.member(node, env, 0), nonempty))
        if node.op == "sum":
            rest = z3.Real(f"rest!{self._fresh}")
            member = self.member(node, env, 0)
            body = self.encode(node.body, {**env, node.var: 0})
            self.side.append(value == z3.If(member, body, 0) + rest)
            if _terms_nonnegative(self.program, node):
                self.side.append(rest >= 0)
                self._nonnegative_sums.add(id(node))
        elif node.op == "count":
            self.side.append(value >= 0)
        self._quantified.append((node, dict(env), value))
        return value

    def close(self) -> None:
        """Facts of every quantified aggregate at every symbolic member (witnesses included)."""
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
                    elif node.op == "min":
                        self.side.append(z3.Implies(member, value <= body))
                    elif node.op == "max":
                        self.side.append(z3.Implies(member, value >= body))
                    elif node.op == "count":
                        self.side.append(z3.Implies(z3.And(member, body), value >= 1))
                    elif node.op == "sum":  # terms >= 0: each member's term is at most the sum
                        self.side.append(z3.Implies(member, value >= body))


def carried(fields: tuple[ir.FieldInfo, ...], moving: tuple[str, ...]) -> list[str]:
    """The fields a one-step model carries over unchanged: all but the `moving` ones and the step's own."""
    names = {f.name for f in fields}
    return [f.name for f in fields if not f.name.startswith(ir.NEXT) and ir.NEXT + f.name in names
            and f.name not in moving]


def _terms_nonnegative(program: ir.Program, node: ir.Aggregate) -> bool:
    from rulebook.nonneg import _AbstractEncoder, _check, _param_symbols

    symbols, facts = _param_symbols(program)
    enc = _AbstractEncoder(program, symbols, 1)
    value = enc.encode(node.body, {node.var: 0})
    verdict, _ = _check([*facts, *enc.side], value < 0)
    return verdict == "unsat"


def _unfold(node: ir.Node, program: ir.Program) -> ir.Node:
    while isinstance(node, ir.DefRef):
        node = program.def_body(node.name)
    return node


def decompose(node: ir.Node, lemma: ir.LemmaIR, program: ir.Program) -> ir.Node:
    """A conclusion about all members of the lemma's set -> the same for the generic member `o1`."""
    if lemma.for_var is None:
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
    """The branches of the first `if` in a controller: [(label, condition that selects it)]."""
    piece = next((n for n in ir.walk(body) if isinstance(n, ir.Piecewise)), None)
    if piece is None:
        return [("all", z3.BoolVal(True))]
    cases, earlier = [], []
    for i, (cond, _) in enumerate(piece.cases):
        c = encode(cond)
        cases.append((f"branch {i + 1}", z3.And(*[z3.Not(e) for e in earlier], c)))
        earlier.append(c)
    cases.append(("else", z3.And(*[z3.Not(e) for e in earlier])))
    return cases


def build(program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], step: StepModel,
          params: Mapping[str, object] | None, part: str = "step",
          usable: Collection[str] | None = None) -> tuple[LemmaEncoder, Query]:
    """Encode one lemma (or one obligation of an invariant: part = init | step | rules).

    `usable`: the cited lemmas proved under this model (None: all). A cite that is not proved is left
    out: a proof from an unproved hypothesis is no proof, while a counterexample found without it still
    is one."""
    generic = lemma.for_var is not None
    symbols = {p.name: z3.Real(f"param.{p.name}") for p in program.params}
    if params is not None:
        symbols = {n: params.get(n, s) for n, s in symbols.items()}
    enc = LemmaEncoder(program, symbols, 1 if generic else BOUNDED_OBJECTS, generic)
    env = {"o1": 0} if generic else {}
    facts: list = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    described = ["parameter constraints of the rule file"]
    # A statement about x_t alone needs no step: leaving the model out keeps z3's problem small.
    stepping = lemma.kind == "invariant" or _speaks_of_next(lemma, lemmas, program)
    dt = enc.encode(ir.Param(ir.FloatT(None), "dt"))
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
    # next(ego.a) only matters to statements that read it (r3, r4 at x_t+dt); leaving it out otherwise
    # spares z3 a second copy of the controller
    next_command = stepping and (lemma.kind == "invariant" or "ego.next:a" in _fields_read(lemma, lemmas, program))
    if next_command:
        facts.append(enc.ego["next:a"] == enc.encode(ir.to_next(ctrl)))
    described.append(f"ego.a = {lemma.controller}(x_t)" + (f", next(ego.a) = {lemma.controller}(x_t+dt)"
                     if next_command else "") + " (ground-truth perception)")
    if generic:
        facts.append(z3.And(enc.objects[0]["valid"], *(enc.encode(c, env) for c in lemma.member)))
        described.append(f"`{lemma.for_var}` is any member of {lemma.for_set} (holds for any number of objects)")
    else:
        described.append(f"up to {BOUNDED_OBJECTS} objects")
    # ---- cited lemmas
    for name in lemma.cites:
        if usable is not None and name not in usable:
            described.append(f"`{name}` is not proved under this model: not cited")
            continue
        cited = lemmas[name]
        premise = [enc.encode(a, env) for _, a in cited.assumptions]
        conclusion = enc.encode(decompose(cited.show, cited, program), env)
        facts.append(z3.Implies(z3.And(*premise), conclusion))
        described.append(f"cites `{name}`")
    # ---- the statement
    if lemma.kind == "invariant":
        inv = lemma.show
        if part == "init":
            facts.append(enc.encode(lemma.init, env))
            goal = enc.encode(decompose(inv, lemma, program), env)
        elif part == "step":
            facts.append(enc.encode(inv, env))
            goal = enc.encode(decompose(ir.to_next(inv), lemma, program), env)
        else:  # rules: inv => every rule is 0
            facts.append(enc.encode(inv, env))
            zero = ir.Const(ir.FloatT(None), 0.0)
            goals = [decompose(ir.Binary(ir.BoolT(), "eq", ir.DefRef(r.body.ty, f"rule:{r.name}"), zero),
                               lemma, program) for r in program.rules]
            goal = z3.And(*[enc.encode(g, env) for g in goals])
    else:
        goal = enc.encode(decompose(lemma.show, lemma, program), env)
    for label, a in lemma.assumptions:
        facts.append(enc.encode(a, env))
        described.append(f"assume {label}")
    now = _branch_cases(program.def_body(ctrl.name), lambda c: enc.encode(c, {}))
    later = _branch_cases(program.def_body(ir.NEXT + ctrl.name), lambda c: enc.encode(c, {})) if next_command \
        else [("-", z3.BoolVal(True))]
    stops = [("-", z3.BoolVal(True))]
    if stepping:  # does the ego stop inside the step? (the models' own piecewise condition)
        halt = z3.And(enc.ego["v"] >= 0, enc.ego["v"] + enc.ego["a"] * dt < 0)
        stops = [("ego stops", halt), ("ego moves", z3.Not(halt))]
    cases = [(f"x_t: {a}; x_t+dt: {b}; {c}" if next_command else f"x_t: {a}; {c}", z3.And(ca, cb, cc))
             for (a, ca), (b, cb), (c, cc) in itertools.product(now, later, stops)]
    enc.close()
    for obj in enc.objects if stepping else ():  # every symbolic object, witnesses included, takes the step
        v_next, s = step.z3_step(obj["v"], obj["acc"], dt, enc.fresh, enc.definitions)
        facts += [obj["next:v"] == v_next, obj["travel"] == s,
                  obj["next:d"] == obj["d"] + obj["travel"] - enc.ego["travel"]]
    cited = sum(usable is None or name in usable for name in lemma.cites)
    return enc, Query([*facts, *enc.side, *enc.world_constraints()], goal, cases, described, enc.definitions, cited)


def _statements(lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR]) -> list[ir.Node]:
    """The lemma's assumptions and conclusion, and those of the lemmas it cites."""
    return [a for _, a in lemma.assumptions] + [lemma.show] + [
        x for name in lemma.cites for x in (lemmas[name].show, *(a for _, a in lemmas[name].assumptions))]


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
    """Case i: the lean query first (a citing lemma), then the whole one. Returns (answer, queries run)."""
    if lean_first and q.definitions:
        lean = session.ask((i, True), min(timeout_s, LEAN_TIMEOUT_S))
        if lean.status == "unsat":  # a sat here may hinge on a left-out definition: only the whole query says
            return lean, 1
        return session.ask((i, False), timeout_s), 2
    return session.ask((i, False), timeout_s), 1


def prove(program: ir.Program, lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR], step: StepModel,
          timeout_s: float, params: Mapping[str, object] | None = None,
          usable: Collection[str] | None = None) -> EngineResult:
    """Decide one lemma case by case; `usable` as in `build` (the cited lemmas proved under this model)."""
    parts = ("init", "step", "rules") if lemma.kind == "invariant" else ("step",)
    queries = 0
    described: list[str] = []
    unknown: list[str] = []
    for part in parts:
        enc, q = build(program, lemma, lemmas, step, params, part, usable)
        described = q.assumptions
        with Session(q.assertions) as session:
            for i, (label, _) in enumerate(q.cases):
                started = time.perf_counter()
                answer, n = _decide(session, q, i, timeout_s, lean_first=q.cites > 0)
                queries += n
                if answer.status == "sat":
                    where = label if lemma.kind == "lemma" else f"{part}: {label}"
                    return EngineResult("counterexample", model=answer.model, case=where, queries=queries,
                                        assumptions=described)
                if answer.status == "unknown":
                    unknown.append(f"{part}/{label}: {answer.reason or 'z3 gave up'} "
                                   f"({time.perf_counter() - started:.2f} s)")
    if unknown:
        return EngineResult("unknown", reason="; ".join(unknown), queries=queries, assumptions=described)
    return EngineResult("proved", queries=queries, assumptions=described)
