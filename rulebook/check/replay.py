"""Numeric replay of a z3 counterexample through the compiled numpy controller and scorer.

The z3 model gives x_t (and the objects' accelerations); the replay recomputes the command with the
compiled controller, takes the step with the numpy version of the same model, recomputes the next
command, scores both states and evaluates the lemma's assumptions and conclusion numerically.

A lemma over earlier states (`prev`), or a file whose rules or controller read them, is replayed as a
realization: x_t's index n in it and the earlier states come from the model (`time.pos`,
`ego.prevK:f`, `obj.prevK:f[j]`); the replay starts at the earliest state that exists and is read,
min(n, K) steps before x_t, and steps forward from there with the compiled controller and the numpy
model (the objects' accelerations from the model), so the history it scores is one the model allows,
computed in float64; rules, controller and statement are evaluated over that time axis (time.t,
obj.id: the objects are the same at every state).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from rulebook import ir
from rulebook.api import Rulebook
from rulebook.backends import numpy_backend
from rulebook.backends.vectorized import intern
from rulebook.check.engine import decompose
from rulebook.check.models import StepModel
from rulebook.errors import RulebookError
from rulebook.world import field_scales

TOLERANCE = 1e-9


@dataclass(frozen=True)
class Replay:
    confirmed: bool
    rules_before: dict[str, float]
    rules_after: dict[str, float]
    command: float
    next_command: float
    note: str


def _objects_in(values: Mapping[str, float]) -> int:
    n = 0
    while f"obj.valid[{n}]" in values or f"obj.d[{n}]" in values:
        n += 1
    return max(n, 1)


def world_pair(program: ir.Program, values: Mapping[str, float], step: StepModel,
               params: Mapping[str, float]) -> tuple[dict, dict, np.ndarray]:
    """x_t and x_t+dt as worlds (ego.a still unset), and the objects' accelerations."""
    m = _objects_in(values)

    def get(name: str, default: float = 0.0) -> float:
        return float(values.get(name, default))

    x = {f"ego.{f.name}": np.array([get(f"ego.{f.name}")], dtype=bool if isinstance(f.ty, ir.BoolT) else float)
         for f in program.ego}
    for f in program.objects:
        dtype = bool if isinstance(f.ty, ir.BoolT) else float
        x[f"obj.{f.name}"] = np.array([[get(f"obj.{f.name}[{j}]") for j in range(m)]], dtype=dtype)
    x["obj.valid"] = np.array([[bool(get(f"obj.valid[{j}]", 1.0)) for j in range(m)]])
    acc = np.array([[get(f"obj.acc[{j}]") for j in range(m)]])
    return x, _step_world(x, acc, step, params["dt"]), acc


def _step_world(x: dict, acc: np.ndarray, step: StepModel, dt: float) -> dict:
    nxt = {k: v.copy() for k, v in x.items()}
    nxt["ego.v"], s_ego = step.np_step(x["ego.v"], x["ego.a"], dt)
    nxt["obj.v"], s_obj = step.np_step(x["obj.v"], acc, dt)
    nxt["obj.d"] = x["obj.d"] + s_obj - s_ego[:, None]
    return nxt


def travel(x: dict, acc: np.ndarray, step: StepModel, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The distances the ego and each object cover during the step (a lemma's `ego.travel`, `o.travel`)."""
    return step.np_step(x["ego.v"], x["ego.a"], dt)[1], step.np_step(x["obj.v"], acc, dt)[1]


def declared(program: ir.Program, world: dict) -> dict:
    """An SI world (the checker's: z3's models and the one-step model are SI) in the fields' declared
    units, the units Rulebook's validation converts from: fed SI as it is, a km/h field would be scaled
    twice (audit 2026-12-15, finding 14)."""
    scales = field_scales(program)
    return {k: (v / scales[k] if k in scales else v) for k, v in world.items()}


def control_si(book: Rulebook, world: dict, controller: str) -> np.ndarray:
    """The controller's command (SI) in an SI world."""
    return book.control(declared(book.program, world), controller)


def step_world(book: Rulebook, x: dict, acc: np.ndarray, step: StepModel, controller: str) -> dict:
    """x_t (with ego.a the command) -> x_t+dt with its own command (ground-truth perception)."""
    nxt = _step_world(x, acc, step, book.params["dt"])
    nxt["ego.a"] = control_si(book, nxt, controller)
    return nxt


def timed(world: dict, dt: float) -> dict:
    """The world's states as one realization sampled every dt, each object slot one object throughout."""
    n, m = len(world["ego.v"]), world["obj.valid"].shape[1]
    return {**world, "time.t": np.arange(n) * dt, "obj.id": np.broadcast_to(np.arange(m), (n, m)).copy()}


def statement_holds(step_prog: ir.Program, lemma: ir.LemmaIR, params: Mapping[str, float], x: dict, nxt: dict,
                    acc: np.ndarray, step: StepModel, exact: bool = False,
                    realization: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per state: do the assumptions hold, and does the conclusion (for every member) hold? The conclusion
    is judged with TOLERANCE (rounding is no violation) unless `exact`. With `realization`, the rows of
    x are consecutive states of one realization (nxt[i] is x[i + 1], the last one's the step after it):
    temporal nodes read the rows before."""
    world = dict(x)
    world.update({f"ego.next:{k[4:]}": v for k, v in nxt.items() if k.startswith("ego.")})
    world.update({f"obj.next:{k[4:]}": v for k, v in nxt.items() if k.startswith("obj.") and k != "obj.valid"})
    world["obj.next:valid"] = nxt["obj.valid"]
    world["obj.acc"] = acc
    world["ego.travel"], world["obj.travel"] = travel(x, acc, step, params["dt"])
    if realization:  # one more state after the last: a window needs the step even of a one-state history
        world = timed(stack_states([world, {k: v[-1:] for k, v in world.items()}]), params["dt"])
    ev, roots = _compiled_statement(step_prog, lemma, params, exact)
    held, fine = (v.astype(bool) for v in numpy_backend.evaluate(ev, roots, world).T)
    return (held[:-1], fine[:-1]) if realization else (held, fine)


_COMPILED: dict[tuple, tuple] = {}  # (step program, lemma, params, exact) -> (evaluator, roots), by content


def _compiled_statement(step_prog: ir.Program, lemma: ir.LemmaIR, params: Mapping[str, float],
                        exact: bool = False) -> tuple:
    """(evaluator, [premise holds for some member, statement holds]) compiled once per lemma and params;
    falsification evaluates it at every step of every trajectory."""
    key = (step_prog, lemma, tuple(sorted(params.items())), exact)  # a Program hashes by content, once
    if key in _COMPILED:
        return _COMPILED[key]
    t = ir.BoolT()
    premise: ir.Node = ir.Const(t, True)
    for _, a in lemma.assumptions:
        premise = ir.Binary(t, "and", premise, a)
    assert lemma.show is not None
    show = decompose(lemma.show, lemma, step_prog)
    show = show if exact else relax(show)
    implication = ir.Binary(t, "or", ir.Unary(t, "not", premise), show)
    roots: list[ir.Node]
    if lemma.for_var is not None:
        roots = [ir.Aggregate(t, "any", "o1", lemma.for_set or "", lemma.member, premise),
                 ir.Aggregate(t, "all", "o1", lemma.for_set or "", lemma.member, implication)]
    else:
        roots = [premise, implication]
    table: dict = {}  # shared subtrees of the two roots are computed once
    roots = [intern(r, table) for r in roots]
    if len(_COMPILED) > 64:
        _COMPILED.clear()
    _COMPILED[key] = (numpy_backend.compile_program(step_prog, params), roots)
    return _COMPILED[key]


def relax(node: ir.Node, tol: float = TOLERANCE) -> ir.Node:
    """A conclusion judged with an absolute tolerance: floating-point rounding is no violation.

    A state exactly on the clearance bound gives r2 ~ 1e-17 after an exact step; z3, in exact
    arithmetic, rightly calls it 0. Comparisons of numbers are widened by `tol` in the conclusion's
    favour (assumptions stay strict): x == y becomes |x - y| <= tol, x <= y becomes x <= y + tol.
    """
    if isinstance(node, ir.Binary) and node.op in ("and", "or"):
        return replace(node, left=relax(node.left, tol), right=relax(node.right, tol))
    flip = {"lt": "ge", "le": "gt", "gt": "le", "ge": "lt"}
    inner = node.operand if isinstance(node, ir.Unary) and node.op == "not" else None
    if isinstance(inner, ir.Binary) and inner.op in flip and isinstance(inner.left.ty, ir.FloatT):
        return relax(replace(inner, op=flip[inner.op]), tol)  # not (x > y) is x <= y
    if isinstance(node, ir.Binary) and isinstance(node.left.ty, ir.FloatT) and node.op in (
            "eq", "ne", "lt", "le", "gt", "ge"):
        f = ir.FloatT(None)
        slack = ir.Const(f, tol)
        diff = ir.Binary(f, "sub", node.left, node.right)
        if node.op == "eq":
            return ir.Binary(node.ty, "le", ir.Call(f, "abs", (diff,)), slack)
        if node.op == "ne":
            return node
        if node.op in ("lt", "le"):
            return ir.Binary(node.ty, node.op, diff, slack)
        return ir.Binary(node.ty, node.op, diff, ir.Unary(f, "neg", slack))
    return node


def obligation(lemma: ir.LemmaIR, part: str, program: ir.Program) -> ir.LemmaIR:
    """An invariant's obligation (init / step / rules / bmc) as a plain lemma, for numeric evaluation."""
    if lemma.kind != "invariant":
        return lemma
    assert lemma.show is not None and lemma.init is not None  # an invariant has both (the grammar's)
    if part == "init":
        return replace(lemma, kind="lemma", assumptions=(*lemma.assumptions, ("init", lemma.init)))
    carried = (*lemma.assumptions, ("invariant", lemma.show))
    if part == "step":
        return replace(lemma, kind="lemma", assumptions=carried, show=ir.to_next(lemma.show))
    t, zero = ir.BoolT(), ir.Const(ir.FloatT(None), 0.0)
    show: ir.Node = ir.Const(t, True)
    for r in program.rules:
        show = ir.Binary(t, "and", show, ir.Binary(t, "eq", ir.DefRef(r.body.ty, f"rule:{r.name}"), zero))
    if part == "bmc":  # a trace from init: every rule is 0 at x_0 and at x_1
        return replace(lemma, kind="lemma", assumptions=(*lemma.assumptions, ("init", lemma.init)),
                       show=ir.Binary(t, "and", show, ir.to_next(show)))
    return replace(lemma, kind="lemma", assumptions=carried, show=show)


_BOOKS: dict[tuple, Rulebook] = {}  # (program, params) -> its compiled Rulebook, by content


def _book(program: ir.Program, params: Mapping[str, float]) -> Rulebook:
    """One compiled Rulebook per program and parameters: a run replays many counterexamples of one file."""
    key = (program, tuple(sorted(params.items())))  # equal programs are one program (ir.Program's hash)
    if key not in _BOOKS:
        if len(_BOOKS) > 16:
            _BOOKS.clear()
        _BOOKS[key] = Rulebook(program, params)
    return _BOOKS[key]


def _scores(book: Rulebook, world: dict, over_time: bool, dt: float) -> list[list[float]]:
    """Every rule's score of each state, nan included (Rulebook.score refuses a nan: a replay reports it);
    over the states as one realization when `over_time`, else each state alone."""
    world = declared(book.program, timed(world, dt) if over_time else world)
    try:
        return book.score(world).tolist()
    except RulebookError:
        return book._run(lambda ev: ev.rules, world, "numpy", None, 1 << 14, None).tolist()


def replay(program: ir.Program, step_prog: ir.Program, lemma: ir.LemmaIR, values: Mapping[str, float],
           step: StepModel, params: Mapping[str, float], part: str = "step") -> Replay:
    """x_t from the model -> the compiled controller's command -> one step -> both states scored -> the
    statement evaluated. A nan anywhere is reported in the note, never raised. Over a realization when
    the lemma or the file reads earlier states (the module's docstring)."""
    lemma = obligation(lemma, part, program)
    params = {**params, **{k[6:]: v for k, v in values.items() if k.startswith("param.") and k[6:] in params}}
    try:
        book = _book(program, params)
    except RulebookError as e:  # the model's parameters, rounded to doubles, may sit just outside a constraint
        return Replay(False, {}, {}, float("nan"), float("nan"), f"the replay cannot use the model's parameters: "
                      f"{e.message}")
    over_time = "time.pos" in values or reads_time(program, lemma)
    try:
        with np.errstate(all="ignore"):
            if over_time:
                rows, accs, acc = _history(book, program, values, step, params, lemma.controller)
                x = rows[-1]
                # A proof covers the histories of the model's states (ego.v >= 0 at every state, x_t's and
                # each earlier one's): one that leaves them is no counterexample. A state more than
                # MAX_HISTORY steps back is arbitrary in the query, so its model may start the replay there
                # (audit: prev^17(ego.v) >= 0 was "refuted" from ego.v = -1 17 states back).
                slow = [i for i, r in enumerate(rows) if not (r["ego.v"][0] >= -TOLERANCE)]  # rounding is no exit
                if slow:
                    return Replay(False, {}, {}, float("nan"), float("nan"),
                                  f"the replayed history leaves the model's states: ego.v < 0 at "
                                  f"{len(rows) - 1 - slow[0]} state(s) before x_t")
            else:
                x, _, acc = world_pair(program, values, step, params)
                x["ego.a"] = control_si(book, x, lemma.controller)
                rows, accs = [x], []
            if not np.isfinite(x["ego.a"][0]):  # the command is not a number: there is no next state
                return Replay(True, {}, {}, float(x["ego.a"][0]), float("nan"),
                              f"the controller's command at x_t is {x['ego.a'][0]} (not a finite number)")
            nxt = _step_world(x, acc, step, params["dt"])
            nxt["ego.a"] = command_at(book, [*rows, nxt], lemma.controller, over_time)
            scores = _scores(book, stack_states([*rows, nxt]), over_time, params["dt"])
            before = dict(zip(book.rule_names, scores[-2]))
            if not np.isfinite(nxt["ego.a"][0]):
                return Replay(True, before, {}, float(x["ego.a"][0]), float(nxt["ego.a"][0]),
                              f"the controller's command at x_t+dt is {nxt['ego.a'][0]} (not a finite number)")
            after = dict(zip(book.rule_names, scores[-1]))
            states = (stack_states(rows), stack_states([*rows[1:], nxt]), np.concatenate([*accs, acc]))
            held, fine = (v[-1] for v in statement_holds(step_prog, lemma, params, *states, step,
                                                         realization=over_time))
            boundary = False
            if held and fine:  # within the tolerance: is it violated exactly, as the scorer computes?
                held_exactly, fine_exactly = (v[-1] for v in statement_holds(
                    step_prog, lemma, params, *states, step, exact=True, realization=over_time))
                boundary = bool(held_exactly and not fine_exactly)
    except RulebookError as e:
        return Replay(False, {}, {}, float("nan"), float("nan"), f"the replay stopped: {e.message}")
    # A violation beyond the tolerance is one whatever the rounding; one within it counts when the
    # assumptions hold and the conclusion fails exactly in float64, i.e. in the language's own semantics
    # (`show ego.v > 0` at ego.v = 0: audit finding 19; z3 says the same of the model over the reals).
    confirmed = bool(held and not fine) or boundary
    note = ("the replay violates the conclusion" + (" exactly (by less than the rounding tolerance)" if boundary
                                                    else "")) if confirmed else (
        "the replay does not meet the assumptions" if not held else "the replay satisfies the conclusion")
    if len(rows) > 1:
        note += f" (over {len(rows) - 1} earlier state(s) replayed from the model's)"
    nans = [k for k, v in {**before, **{f"next:{k}": v for k, v in after.items()}}.items() if v != v]
    if not np.isfinite(x["ego.a"][0]) or not np.isfinite(nxt["ego.a"][0]):
        nans.append("the command")
    if nans:
        note += f" (not a number: {', '.join(nans)})"
    return Replay(confirmed, before, after, float(x["ego.a"][0]), float(nxt["ego.a"][0]), note)


# ---------------------------------------------------------------- a realization: earlier states replayed
_EARLIER = re.compile(r"^(?:ego|obj)\.prev(\d+):")


def reads_time(program: ir.Program, lemma: ir.LemmaIR) -> bool:
    """Does the lemma, a rule or a controller read other states (a temporal node)?"""
    roots = [r.body for r in program.rules] + [c.body for c in program.controllers] + [
        a for _, a in lemma.assumptions] + [x for x in (lemma.show, lemma.init) if x is not None]
    return any(isinstance(n, ir.TEMPORAL_KINDS) for root in roots for n in ir.walk_with_defs(root, program))


def stack_states(rows: list[dict]) -> dict:
    """Consecutive one-state worlds -> one world of len(rows) states."""
    return {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}


def command_at(book: Rulebook, rows: list[dict], controller: str, over_time: bool) -> np.ndarray:
    """The controller's command at the last row (over the rows as a realization when `over_time`)."""
    if not over_time:
        return control_si(book, rows[-1], controller)
    # with a copy of the last row after it: a window needs the step even at a realization's first state (the
    # controller reads no future: the copy changes nothing before it)
    return control_si(book, timed(stack_states([*rows, rows[-1]]), book.params["dt"]), controller)[-2:-1]


def _earlier_value(values: Mapping[str, float], key: str, depth: int) -> float:
    """`ego.f` / `obj.f[j]` at `depth` steps before x_t: the model's value there, else the nearest later
    state's (a field the model carries, or one nothing read at that state), else 0."""
    part, rest = key.split(".", 1)
    for k in range(depth, 0, -1):
        name = f"{part}.prev{k}:{rest}"
        if name in values:
            return float(values[name])
    return float(values.get(key, 1.0 if rest.startswith("valid[") else 0.0))


def _history(book: Rulebook, program: ir.Program, values: Mapping[str, float], step: StepModel,
             params: Mapping[str, float], controller: str) -> tuple[list[dict], list[np.ndarray], np.ndarray]:
    """The earlier states that exist and are read, then x_t, each with its command; the objects'
    accelerations of each earlier step; and of the step from x_t."""
    depth = max((int(m.group(1)) for k in values if (m := _EARLIER.match(k))), default=0)
    p = min(int(values.get("time.pos", 0)), depth)
    x, _, acc_now = world_pair(program, values, step, params)
    m = x["obj.valid"].shape[1]
    now = x

    def at_level(level: int, kinematics: dict | None) -> dict:
        """The state `level` steps before x_t: the model's values there (presence, lane, class... are
        the model's own at every earlier state: objects may appear, leave or cut in), with the ego's speed
        and the objects' gaps and speeds from `kinematics` (the replay's own steps) where given."""
        row = {}
        for k, v in now.items():
            if level == 0:
                row[k] = v.copy()
            elif k.startswith("ego."):
                row[k] = np.array([_earlier_value(values, k, level)], dtype=v.dtype)
            else:
                row[k] = np.array([[_earlier_value(values, f"{k}[{j}]", level) for j in range(m)]], dtype=v.dtype)
        if kinematics is not None:  # an object's gap and speed follow the step where it is present at both
            row["ego.v"] = kinematics["ego.v"]
            both = row["obj.valid"] & kinematics["obj.valid"]
            for k in ("obj.d", "obj.v"):
                row[k] = np.where(both, kinematics[k], row[k])
        return row

    rows: list[dict] = [at_level(p, None)]
    accs: list[np.ndarray] = []
    for k in range(p, 0, -1):
        rows[-1]["ego.a"] = command_at(book, rows, controller, True)
        acc = np.array([[float(values.get(f"obj.prev{k}:acc[{j}]", 0.0)) for j in range(m)]])
        accs.append(acc)
        rows.append(at_level(k - 1, _step_world(rows[-1], acc, step, params["dt"])))
    rows[-1]["ego.a"] = command_at(book, rows, controller, True)
    return rows, accs, acc_now
