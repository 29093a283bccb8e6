"""The language's temporal IR nodes, lowered onto the formulas of stl.py: the one place that says what
`once[a, b](phi)` etc. of a rule file mean (docs/language.md "Time").

Data flow: a backend meets a temporal IR node (ir.Temporal / PrevValue / WindowAggregate / Robustness)
-> `lower(node, params)` gives an stl.py formula over *atoms* (stl.Var leaves) and the IR nodes of the
atoms -> the backend evaluates each atom at every state of the chunk with its own semantics (an atom
may itself hold temporal nodes: they are evaluated the same way, bottom up) -> `evaluate` runs stl.py's
vectorized evaluator (numpy or torch kernels) on the atoms' arrays over the chunk's Timeline, or the
reference backend runs stl.py's pure-Python `STLReference` (the oracle).

Atoms: a condition atom is passed as +1 / -1 (true / false) and read through `atom > 0`, so the
Boolean semantics of stl.py (every comparison +1 or -1) evaluates the operator exactly. Inside
`robustness(phi)`, and/or/not, the comparisons `< <= > >=` and the temporal operators are lowered
too (the typechecker admits nothing else there), so the signed robustness is stl.py's; the two sides
of each comparison are number atoms.

Objects: an operator whose operands read a bound object `o` follows it by `obj.id`: the atoms' (N, M)
slot arrays become (N, K) id columns (objects.track_objects), the operator reads only the samples where
the object is present (stl.py's semantics for absent samples), and the result goes back to the slots.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.errors import BackendError, WorldError
from rulebook.temporal import stl
from rulebook.temporal.timeline import Timeline, timeline_of

_WINDOWED = {"once": stl.Once, "historically": stl.Historically, "eventually": stl.Eventually,
             "always": stl.Always}
_COMPARE = {"lt": "<", "le": "<=", "gt": ">", "ge": ">="}
_ZERO = stl.Const(0.0)


@dataclass(frozen=True)
class Lowered:
    """A temporal node as an stl.py formula (or signal term) over atoms.

    atoms: (name, IR node, "bool" | "float") in the formula's Var names; `sign`: evaluate with the
    Boolean semantics (the node is a condition, read as value > 0) rather than the robustness."""

    formula: Any
    atoms: tuple[tuple[str, ir.Node, str], ...]
    sign: bool
    is_condition: bool  # the node's value is a bool (value > 0), else a number


def constant_value(node: ir.Node, params: Mapping[str, float]) -> float:
    """An interval bound (seconds) or prev's initial value: a Const or a Param, under the parameters it
    runs with (the typechecker admits nothing else there)."""
    if isinstance(node, ir.Const):
        return float(node.value)
    if isinstance(node, ir.Param):
        return float(params[node.name])
    raise BackendError(f"an interval bound or initial value must be a constant or a parameter, got node kind "
                       f"`{type(node).__name__}`")


def lower(node: ir.Node, params: Mapping[str, float]) -> Lowered:
    atoms: dict[ir.Node, tuple[str, str]] = {}

    def atom(n: ir.Node, kind: str) -> stl.Var:
        if n not in atoms:
            atoms[n] = (f"a{len(atoms)}", kind)
        return stl.Var(atoms[n][0])

    def condition(n: ir.Node) -> Any:  # an operand of a Boolean operator: +1 / -1
        return stl.Compare(atom(n, "bool"), ">", _ZERO)

    def interval(n: ir.Temporal | ir.WindowAggregate) -> stl.Interval:
        return stl.Interval(constant_value(n.lo, params), constant_value(n.hi, params))

    def temporal(n: ir.Temporal, arg: Callable[[ir.Node], Any]) -> Any:
        args = [arg(a) for a in n.args]
        if n.op == "prev":
            return stl.Prev(args[0])
        if n.op == "next":
            return stl.Next(args[0])
        if n.op in _WINDOWED:
            return _WINDOWED[n.op](args[0], interval(n))
        if n.op == "since":
            return stl.Since(args[0], args[1], interval(n))
        if n.op == "until":
            return stl.Until(args[0], args[1], interval(n))
        raise ir.unsupported("temporal lowering", f"the temporal op `{n.op}`")

    def robust(n: ir.Node) -> Any:  # the formula inside robustness(...)
        if isinstance(n, ir.Binary) and n.op in ("and", "or"):
            return (stl.And if n.op == "and" else stl.Or)(robust(n.left), robust(n.right))
        if isinstance(n, ir.Unary) and n.op == "not":
            return stl.Not(robust(n.operand))
        if isinstance(n, ir.Binary) and n.op in _COMPARE:
            return stl.Compare(atom(n.left, "float"), _COMPARE[n.op], atom(n.right, "float"))
        if isinstance(n, ir.Temporal):
            return temporal(n, robust)
        raise BackendError(f"robustness(...) has no signed distance for node kind `{type(n).__name__}`"
                           + (f" `{n.op}`" if isinstance(n, ir.Binary | ir.Unary) else ""))

    if isinstance(node, ir.Temporal):
        formula, sign, is_condition = temporal(node, condition), True, True
    elif isinstance(node, ir.Robustness):
        formula, sign, is_condition = robust(node.formula), False, False
    elif isinstance(node, ir.PrevValue):
        initial = None if node.hold else constant_value(node.initial, params)  # a Const or a Param
        formula, sign, is_condition = stl.PrevValue(atom(node.operand, "float"), initial), False, False
    elif isinstance(node, ir.WindowAggregate):
        formula = stl.Aggregate(node.op, atom(node.operand, "float"), interval(node), node.future)
        sign, is_condition = False, False
    else:
        raise ir.unsupported("temporal lowering", type(node))
    return Lowered(formula, tuple((name, n, kind) for n, (name, kind) in atoms.items()), sign, is_condition)


# ------------------------------------------------------------------------------ the world's time axis
def world_timeline(world: Mapping[str, Any], n_states: int) -> Timeline:
    """The Timeline of a validated world (time.t, time.episode; an untimed world is N one-state episodes)."""
    return timeline_of(world, n_states)


@dataclass(frozen=True, eq=False)
class SlotColumns:
    """How the slots (N, M) of a chunk map to id columns (N, K): `column` (N, M) (-1: invalid slot),
    `valid` (N, K) the columns' presence."""

    column: np.ndarray
    valid: np.ndarray

    @property
    def k(self) -> int:
        return self.valid.shape[1]


def slot_columns(world: Mapping[str, Any], timeline: Timeline, reads: str) -> SlotColumns:
    """The id columns of a chunk; without `obj.id` an error naming it and what needs it (`reads`)."""
    from rulebook.temporal.objects import track_objects

    if "obj.id" not in world:
        raise WorldError(f"{reads}: following an object through time needs `obj.id` (N, M), which the world "
                         "does not have")
    ids, valid = world["obj.id"], world["obj.valid"]
    if type(valid).__module__.startswith("torch"):
        valid = valid.detach().cpu().numpy()
    tracked = track_objects({"obj.id": np.asarray(ids), "obj.valid": np.asarray(valid)}, timeline, fields=[])
    return SlotColumns(tracked.column, tracked.valid)


def evaluate(lowered: Lowered, signals: Mapping[str, Any], timeline: Timeline, present: Any,
             backend: str) -> Any:
    """The lowered formula on the atoms' arrays ((N,) or (N, K) each, float64; present (N, K) or None):
    stl.py's vectorized evaluator without its finite check (an atom may be an empty aggregate's +-inf)."""
    return stl.evaluate_arrays(lowered.formula, dict(signals), timeline, present, backend, lowered.sign)


def check_windows(roots: list[ir.Node], defs: Mapping[str, ir.Node], params: Mapping[str, float],
                  timeline: Timeline) -> None:
    """Every window of the roots (through definitions) holds samples on this time axis, else the
    WorldError naming the operator: checked before evaluating, so that the answer does not depend on
    which subexpressions a backend happens to evaluate (an aggregate over no object, an untaken branch)."""
    seen: set[str] = set()
    stack = list(roots)
    while stack:
        for n in ir.walk(stack.pop()):
            if isinstance(n, ir.DefRef) and n.name not in seen:
                seen.add(n.name)
                stack.append(defs[n.name])
            elif isinstance(n, ir.WindowAggregate) or isinstance(n, ir.Temporal) and n.op not in ("prev", "next"):
                lo, hi = constant_value(n.lo, params), constant_value(n.hi, params)
                if n.lo is not n.hi or lo or hi:
                    timeline.samples(lo, hi, reads_what(n))
                if isinstance(n, ir.WindowAggregate) and n.future and math.isinf(hi) or (
                        isinstance(n, ir.Temporal) and n.op in ("eventually", "always", "until") and math.isinf(hi)):
                    raise WorldError(f"{reads_what(n)}: a future window must be bounded (a parameter made it inf)")


def reads_what(node: ir.Node) -> str:
    """A short name of a temporal node for errors: "`once`", "`max(... over last ...)`"."""
    if isinstance(node, ir.Temporal):
        return f"`{node.op}`"
    if isinstance(node, ir.WindowAggregate):
        return f"`{node.op}(... over {'next' if node.future else 'last'} ...)`"
    if isinstance(node, ir.PrevValue):
        return "`prev`"
    return "`robustness`"

