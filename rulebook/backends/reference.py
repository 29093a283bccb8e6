"""The reference interpreter: pure Python, one state at a time, written for obviousness not speed.

It is the oracle that every other backend is compared against (tests/rulebook/test_backends_agree.py).
Arithmetic follows IEEE 754 like numpy (x/0 = +-inf, 0/0 = nan) so that backends can agree exactly;
`sqrt` of a negative number is 0 (the paper's v_max_i takes sqrt(2 a d) with d < 0 after a collision).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.errors import WorldError
from rulebook.temporal import language, stl
from rulebook.temporal.timeline import Timeline

Value = float | bool | int


@dataclass(frozen=True)
class State:
    """One world state: ego fields, and one dict of fields per object (with its `valid` flag)."""

    ego: Mapping[str, Value]
    objects: Sequence[Mapping[str, Value]]
    row: int = 0  # the state's row in the trace it belongs to (Interpreter.bind_trace)


def _div(a: float, b: float) -> float:
    if b != 0 or math.isnan(b):
        return a / b
    if a == 0 or math.isnan(a):
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _pow(a: float, b: float) -> float:
    if a == 0 and b < 0:  # IEEE pow: +-inf (the sign of a zero kept for an odd integer exponent)
        odd = float(b).is_integer() and b % 2 == 1
        return math.copysign(math.inf, a) if odd else math.inf
    try:
        return math.pow(a, b)
    except ValueError:  # negative base, fractional exponent
        return math.nan
    except ZeroDivisionError:  # 0 ** negative
        return math.inf
    except OverflowError:
        return math.inf if a > 0 or float(b).is_integer() and b % 2 == 0 else -math.inf


def _sqrt(x: float) -> float:
    if math.isnan(x):
        return math.nan
    return math.sqrt(x) if x > 0 else 0.0


def _min(*xs: float) -> float:
    return math.nan if any(math.isnan(x) for x in xs) else min(xs)


def _max(*xs: float) -> float:
    return math.nan if any(math.isnan(x) for x in xs) else max(xs)


def _clip(x: float, lo: float, hi: float) -> float:
    return _min(_max(x, lo), hi)


UNARY: dict[str, Callable[[Value], Value]] = {"neg": lambda x: -x, "not": lambda x: not x}
BINARY: dict[str, Callable[[Value, Value], Value]] = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": _div,
    "pow": _pow,
    "lt": lambda a, b: a < b,
    "le": lambda a, b: a <= b,
    "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b,
    "eq": lambda a, b: a == b,
    "ne": lambda a, b: a != b,
}
# The short-circuit operators take their operands as thunks: the right one is computed only when needed,
# as a reader expects.
LAZY_BINARY: dict[str, Callable[[Callable[[], Value], Callable[[], Value]], Value]] = {
    "and": lambda a, b: bool(a()) and bool(b()),
    "or": lambda a, b: bool(a()) or bool(b()),
}
CALL: dict[str, Callable[..., float]] = {"sqrt": _sqrt, "abs": abs, "min": _min, "max": _max, "clip": _clip}


def _sum(xs: list) -> float:
    """The correctly rounded sum (fsum), with IEEE's answer where fsum refuses: finite terms whose partial
    sums overflow give +-inf (as float addition does), inf + -inf gives NaN."""
    try:
        return math.fsum(xs)
    except OverflowError:
        return float(sum(xs))
    except ValueError:
        return math.nan


# op -> (the empty set's value, the combination of the members' values)
AGGREGATE: dict[str, tuple[Value, Callable[[list], Value]]] = {
    "sum": (0.0, lambda xs: _sum(xs)),
    "min": (math.inf, lambda xs: _min(*xs)),
    "max": (-math.inf, lambda xs: _max(*xs)),
    "all": (True, all),
    "any": (False, any),
    "count": (0.0, lambda xs: float(sum(1 for x in xs if x))),
}

NAME = "reference interpreter"
_CACHED = (ir.Binary, ir.Call, ir.Piecewise, ir.Aggregate, ir.Unary)  # compound nodes: worth a cache entry

Env = Mapping[str, Mapping[str, Value]]


class Interpreter(ir.Visitor[Value]):
    """Evaluates IR nodes of one program on one state: one `visit_<Node>(node, state, env, cache)` per
    node kind, the op tables above for the ops."""

    backend = NAME

    def __init__(self, program: ir.Program, params: Mapping[str, float]):
        self.program = program
        self.params = dict(params)
        self.defs = dict(program.defs)
        # the roots, as every compiled program names them (backends/registry.py)
        self.rules = [r.body for r in program.rules]
        self.controllers = {c.name: c.body for c in program.controllers}

    def eval(self, node: ir.Node, state: State, env: Env | None = None,
             cache: dict[Any, Value] | None = None) -> Value:
        """The value of `node` on `state`; `cache` (one per state) holds defs by name and every compound
        node by (node, the objects its variables are bound to): an inlined per-object def is one shared
        subtree of the IR, evaluated once per object instead of once per path to it (od40.rb: 2^40)."""
        env = env or {}
        cache = {} if cache is None else cache
        if isinstance(node, _CACHED):
            key = (id(node), *((k, id(v)) for k, v in env.items()))
            if key in cache:
                return cache[key]
            value = self._eval(node, state, env, cache)
            cache[key] = value
            return value
        return self._eval(node, state, env, cache)

    def _eval(self, node: ir.Node, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        """One node's own evaluation (no cache): its kind's `visit_` method."""
        return self.visit(node, state, env, cache)

    def visit_Const(self, node: ir.Const, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return node.value

    def visit_Param(self, node: ir.Param, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return self.params[node.name]

    def visit_EgoField(self, node: ir.EgoField, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return state.ego[node.name]

    def visit_ObjField(self, node: ir.ObjField, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return env[node.var][node.name]

    def visit_DefRef(self, node: ir.DefRef, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        if node.name not in cache:
            cache[node.name] = self.eval(self.defs[node.name], state, {}, cache)
        return cache[node.name]

    def visit_Unary(self, node: ir.Unary, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return ir.rule_for(UNARY, node.op, NAME, "the unary op")(self.eval(node.operand, state, env, cache))

    def visit_Binary(self, node: ir.Binary, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        ev = self.eval
        lazy = LAZY_BINARY.get(node.op)
        if lazy is not None:
            return lazy(lambda: ev(node.left, state, env, cache), lambda: ev(node.right, state, env, cache))
        fn = ir.rule_for(BINARY, node.op, NAME, "the binary op")
        return fn(ev(node.left, state, env, cache), ev(node.right, state, env, cache))

    def visit_Call(self, node: ir.Call, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        fn = ir.rule_for(CALL, node.fn, NAME, "the function")
        return fn(*(self.eval(a, state, env, cache) for a in node.args))

    def visit_Piecewise(self, node: ir.Piecewise, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        for cond, value in node.cases:
            if self.eval(cond, state, env, cache):
                return self.eval(value, state, env, cache)
        return self.eval(node.otherwise, state, env, cache)

    def visit_Aggregate(self, node: ir.Aggregate, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        identity, combine = ir.rule_for(AGGREGATE, node.op, NAME, "the aggregate")
        values = []
        for obj in state.objects:
            if not obj["valid"]:
                continue
            inner = {**env, node.var: obj}
            if all(self.eval(c, state, inner, cache) for c in node.conds):
                values.append(self.eval(node.body, state, inner, cache))
        return combine(values) if values else identity

    # ------------------------------------------------------------ temporal nodes: the oracle
    # A temporal node at state i reads the other states of i's episode: its atoms (language.lower) are
    # evaluated here at every state j of the episode, each with that state's cache, following a bound
    # object by its `id` (present at j where a valid object of j has that id), and stl.py's pure-Python
    # `STLReference` applies the definitions sample by sample. Without a bound trace a state is its own
    # one-state realization (like an untimed world).
    trace: Sequence[State] | None = None
    timeline: Timeline | None = None

    def bind_trace(self, states: Sequence[State], timeline: Timeline) -> None:
        """Evaluate temporal nodes over `states` (state i has row i), whose time axis is `timeline`."""
        if len(states) != timeline.n_states:
            raise ValueError("the trace and its timeline differ in length")
        self.trace, self.timeline = list(states), timeline
        episode = timeline.episode_of_row()
        self._episode = [int(e) for e in episode]
        self._row_caches: list[dict[Any, Value]] = [{} for _ in states]
        self._oracles: dict[tuple, Any] = {}

    def unbind_trace(self) -> None:
        self.trace = self.timeline = None

    def trace_values(self, roots: Sequence[ir.Node], states: Sequence[State], timeline: Timeline) -> list[list[float]]:
        """Each root at every state of a trace (rules or controllers), temporal nodes over the trace."""
        language.check_windows(list(roots), self.defs, self.params, timeline)
        self.bind_trace(states, timeline)
        try:
            return [[float(self.eval(r, s, {}, self._row_caches[s.row])) for r in roots] for s in self.trace or ()]
        finally:
            self.unbind_trace()

    def visit_Temporal(self, node: ir.Temporal, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return self._temporal(node, state, env)

    def visit_PrevValue(self, node: ir.PrevValue, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return self._temporal(node, state, env)

    def visit_WindowAggregate(self, node: ir.WindowAggregate, state: State, env: Env,
                              cache: dict[Any, Value]) -> Value:
        return self._temporal(node, state, env)

    def visit_Robustness(self, node: ir.Robustness, state: State, env: Env, cache: dict[Any, Value]) -> Value:
        return self._temporal(node, state, env)

    def _temporal(self, node: ir.Node, state: State, env: Env) -> Value:
        trace: Sequence[State]
        timeline: Timeline | None
        caches: list[dict[Any, Value]]
        if self.trace is None:  # a lone state: its own one-state realization
            trace, timeline, row, caches = [replace(state, row=0)], Timeline.untimed(1), 0, [{}]
            episode, oracles = [0], {}
        else:
            trace, timeline, row, caches = self.trace, self.timeline, state.row, self._row_caches
            episode, oracles = self._episode, self._oracles
        assert timeline is not None
        lowered = language.lower(node, self.params)
        free = sorted(ir.free_object_vars(node))
        if len(free) > 1:
            raise ir.unsupported(NAME, f"a temporal operator over two objects ({', '.join(free)})")
        var = free[0] if free else None
        ident = None
        if var is not None:
            if "id" not in env[var]:
                raise WorldError(f"{language.reads_what(node)} reads a field of an object: following an object "
                                 "through time needs `obj.id` (N, M), which the world does not have")
            ident = env[var]["id"]
        e = episode[row]
        start, stop = int(timeline.offsets[e]), int(timeline.offsets[e + 1])
        key = (id(node), e, ident)
        oracle = oracles.get(key)
        if oracle is None:
            signals: dict[str, list[float]] = {name: [] for name, _, _ in lowered.atoms}
            present = []
            for j in range(start, stop):
                here: Env = {}
                if var is not None:
                    found = [o for o in trace[j].objects if o["valid"] and o["id"] == ident]
                    if not found:
                        present.append(False)
                        for name in signals:
                            signals[name].append(0.0)  # never read: the object is absent here
                        continue
                    here = {var: found[0]}
                present.append(True)
                for name, atom, kind in lowered.atoms:
                    v = self.eval(atom, trace[j], here, caches[j])
                    signals[name].append((1.0 if v else -1.0) if kind == "bool" else float(v))
            t = None if timeline.t is None else timeline.t[start:stop]
            one = Timeline(np.array([0, stop - start], dtype=np.int64), timeline.dt, t)
            oracle = oracles[key] = (stl.STLReference(signals, one, present, lowered.sign), lowered)
        ref, lowered = oracle
        value = ref.at(lowered.formula, row - start)
        return value > 0 if lowered.is_condition else value

    def rule_scores(self, state: State) -> list[float]:
        cache: dict[Any, Value] = {}
        return [float(self.eval(r.body, state, {}, cache)) for r in self.program.rules]

    def control(self, state: State, name: str | None = None) -> float:
        ctrl = next(c for c in self.program.controllers if name in (None, c.name))
        return float(self.eval(ctrl.body, state))


def states_from_world(world: Mapping[str, Any], program: ir.Program) -> list[State]:
    """Split a validated world dict into per-state `State`s (slow; for the oracle and for tests)."""
    n = len(np.asarray(world[f"ego.{program.ego[0].name}"])) if program.ego else len(world["obj.valid"])
    valid = np.asarray(world["obj.valid"])
    ids = np.asarray(world["obj.id"]) if "obj.id" in world and "id" not in {f.name for f in program.objects} else None
    states = []
    for i in range(n):
        ego = {f.name: _py(world[f"ego.{f.name}"][i]) for f in program.ego}
        objects = []
        for j in range(valid.shape[1]):
            obj = {f.name: _py(world[f"obj.{f.name}"][i][j]) for f in program.objects}
            obj["valid"] = bool(valid[i][j])
            if ids is not None:
                obj["id"] = int(ids[i][j])
            objects.append(obj)
        states.append(State(ego, objects, i))
    return states


def _py(x: Any) -> Value:
    if isinstance(x, bool | int | float):
        return x
    item = x.item()  # a numpy scalar
    return item
