"""The reference interpreter: pure Python, one state at a time, written for obviousness not speed.

It is the oracle that every other backend is compared against (tests/rulebook/test_backends_agree.py).
Arithmetic follows IEEE 754 like numpy (x/0 = +-inf, 0/0 = nan) so that backends can agree exactly;
`sqrt` of a negative number is 0 (the paper's v_max_i takes sqrt(2 a d) with d < 0 after a collision).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rulebook import ir

Value = float | bool | int


@dataclass(frozen=True)
class State:
    """One world state: ego fields, and one dict of fields per object (with its `valid` flag)."""

    ego: Mapping[str, Value]
    objects: Sequence[Mapping[str, Value]]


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

    def rule_scores(self, state: State) -> list[float]:
        cache: dict[Any, Value] = {}
        return [float(self.eval(r.body, state, {}, cache)) for r in self.program.rules]

    def control(self, state: State, name: str | None = None) -> float:
        ctrl = next(c for c in self.program.controllers if name in (None, c.name))
        return float(self.eval(ctrl.body, state))


def states_from_world(world: Mapping[str, Any], program: ir.Program) -> list[State]:
    """Split a validated world dict into per-state `State`s (slow; for the oracle and for tests)."""
    import numpy as np

    n = len(np.asarray(world[f"ego.{program.ego[0].name}"])) if program.ego else len(world["obj.valid"])
    valid = np.asarray(world["obj.valid"])
    states = []
    for i in range(n):
        ego = {f.name: _py(world[f"ego.{f.name}"][i]) for f in program.ego}
        objects = []
        for j in range(valid.shape[1]):
            obj = {f.name: _py(world[f"obj.{f.name}"][i][j]) for f in program.objects}
            obj["valid"] = bool(valid[i][j])
            objects.append(obj)
        states.append(State(ego, objects))
    return states


def _py(x: Any) -> Value:
    if isinstance(x, bool | int | float):
        return x
    item = x.item()  # a numpy scalar
    return item
