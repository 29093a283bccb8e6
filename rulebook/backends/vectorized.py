"""The evaluator shared by the array backends (numpy, torch): IR -> arrays over states x objects.

Each array backend supplies an `ArrayOps` table (op name -> implementation); this module walks the IR
once per chunk of states. A value inside k nested aggregates has k+1 axes: states, then one object
axis per enclosing aggregate (length 1 where it does not depend on that object). Aggregates mask the
last axis with `valid` and their conditions and reduce it. No Python loop runs over states or
objects; the only loop is over chunks, which bounds memory for large N.

Identical subtrees (e.g. `all(far(o) for o in O)` used by three rules) are evaluated once per chunk:
the IR names variables by nesting depth, so equal subtrees are equal dataclasses, and `intern`
maps them to one instance.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from rulebook import ir


@dataclass(frozen=True)
class ArrayOps:
    """An array library, as the evaluator needs it. Every IR op maps to one entry."""

    unary: Mapping[str, Callable[[Any], Any]]
    binary: Mapping[str, Callable[[Any, Any], Any]]
    call: Mapping[str, Callable[..., Any]]
    where: Callable[[Any, Any, Any], Any]
    # reduce(op, masked_values_last_axis, mask) -> array without the last axis
    reduce: Callable[[str, Any, Any], Any]
    reshape: Callable[[Any, tuple[int, ...]], Any]
    broadcast_to: Callable[[Any, tuple[int, ...]], Any]
    constant: Callable[[float | bool | int, Any], Any]  # (value, like) -> array
    logical_and: Callable[[Any, Any], Any]


def intern(node: ir.Node, table: dict[ir.Node, ir.Node] | None = None) -> ir.Node:
    """Return a tree in which equal subtrees are the same object (hash-consing)."""
    table = {} if table is None else table
    changes = {}
    for f in fields(node):
        value = getattr(node, f.name)
        if isinstance(value, ir.Node):
            changes[f.name] = intern(value, table)
        elif isinstance(value, tuple) and value and isinstance(value[0], ir.Node):
            changes[f.name] = tuple(intern(v, table) for v in value)
        elif isinstance(value, tuple) and value and isinstance(value[0], tuple):
            changes[f.name] = tuple(tuple(intern(v, table) for v in pair) for pair in value)
    if changes:
        node = type(node)(**{**{f.name: getattr(node, f.name) for f in fields(node)}, **changes})
    return table.setdefault(node, node)


class VectorizedEvaluator:
    """Evaluates a program's rules and controllers on a chunk of states."""

    def __init__(self, program: ir.Program, params: Mapping[str, float], ops: ArrayOps):
        self.program = program
        self.params = dict(params)
        self.ops = ops
        table: dict[ir.Node, ir.Node] = {}
        self.defs = {name: intern(body, table) for name, body in program.defs}
        self.rules = [intern(r.body, table) for r in program.rules]
        self.controllers = {c.name: intern(c.body, table) for c in program.controllers}
        # Only nodes with several parents are worth keeping for the rest of a chunk; the others are
        # freed as soon as their parent is computed, which keeps the working set small.
        parents: dict[int, int] = {}
        seen: set[int] = set()
        stack = [*self.defs.values(), *self.rules, *self.controllers.values()]
        while stack:
            node = stack.pop()
            if id(node) in seen:
                continue
            seen.add(id(node))
            for child in node.children():
                parents[id(child)] = parents.get(id(child), 0) + 1
                stack.append(child)
        self.shared = {i for i, k in parents.items() if k > 1}

    def evaluate(self, roots: list[ir.Node], world: Mapping[str, Any], n: int) -> list[Any]:
        """Each root evaluated on the n states of `world` (arrays already on the right device)."""
        ctx = _Context(self, world, n)
        return [self.ops.broadcast_to(ctx.eval(root, {}), (n,)) for root in roots]


class _Context:
    def __init__(self, ev: VectorizedEvaluator, world: Mapping[str, Any], n: int):
        self.ev, self.ops, self.world, self.n = ev, ev.ops, world, n
        self.memo: dict[tuple[int, int], Any] = {}
        self.defs: dict[str, Any] = {}
        self.masks: dict[tuple, Any] = {}
        self.like = world["obj.valid"]

    def leaf_shape(self, depth: int, axis: int | None) -> tuple[int, ...]:
        m = self.world["obj.valid"].shape[1]
        return (self.n, *(m if k == axis else 1 for k in range(1, depth + 1)))

    def membership(self, conds: tuple[ir.Node, ...], inner: Mapping[str, int]) -> Any:
        """valid & every condition, shared by the aggregates over the same set (e.g. O, five times)."""
        depth = len(inner)
        key = (tuple(id(c) for c in conds), depth)
        if key not in self.masks:
            mask = self.ops.reshape(self.world["obj.valid"], self.leaf_shape(depth, depth))
            for cond in conds:
                mask = self.ops.logical_and(mask, self.eval(cond, inner))
            self.masks[key] = mask
        return self.masks[key]

    def eval(self, node: ir.Node, env: Mapping[str, int]) -> Any:
        depth = len(env)
        key = (id(node), depth)
        if key in self.memo:
            return self.memo[key]
        value = self._eval(node, env, depth)
        if id(node) in self.ev.shared:
            self.memo[key] = value
        return value

    def _eval(self, node: ir.Node, env: Mapping[str, int], depth: int) -> Any:
        ops = self.ops
        if isinstance(node, ir.Const):
            return ops.constant(node.value, self.like)
        if isinstance(node, ir.Param):
            return ops.constant(self.ev.params[node.name], self.like)
        if isinstance(node, ir.EgoField):
            return ops.reshape(self.world[f"ego.{node.name}"], self.leaf_shape(depth, None))
        if isinstance(node, ir.ObjField):
            return ops.reshape(self.world[f"obj.{node.name}"], self.leaf_shape(depth, env[node.var]))
        if isinstance(node, ir.DefRef):
            if node.name not in self.defs:
                self.defs[node.name] = ops.broadcast_to(self.eval(self.ev.defs[node.name], {}), (self.n,))
            return ops.reshape(self.defs[node.name], self.leaf_shape(depth, None))
        if isinstance(node, ir.Unary):
            return ops.unary[node.op](self.eval(node.operand, env))
        if isinstance(node, ir.Binary):
            return ops.binary[node.op](self.eval(node.left, env), self.eval(node.right, env))
        if isinstance(node, ir.Call):
            return ops.call[node.fn](*(self.eval(a, env) for a in node.args))
        if isinstance(node, ir.Piecewise):
            result = self.eval(node.otherwise, env)
            for cond, value in reversed(node.cases):
                result = ops.where(self.eval(cond, env), self.eval(value, env), result)
            return result
        if isinstance(node, ir.Aggregate):
            inner = {**env, node.var: depth + 1}
            mask = self.membership(node.conds, inner)
            if isinstance(node.body, ir.Const) and node.body.value is True and node.op in ("any", "count"):
                return ops.reduce(node.op, mask, mask)  # `count(S)`, `empty(S)`: only the mask matters
            return ops.reduce(node.op, self.eval(node.body, inner), mask)
        raise NotImplementedError(f"vectorized evaluator: unknown node {type(node).__name__}")
