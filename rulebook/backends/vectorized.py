"""The evaluator shared by the array backends (numpy, torch): IR -> arrays over states x objects.

Each array backend supplies an `ArrayOps` table (op name -> implementation, aggregate -> reduction);
this module compiles the IR to closures, one `visit_<Node>` method per node kind, and runs them once
per chunk of states. A value inside k nested aggregates has k+1 axes: states, then one object
axis per enclosing aggregate (length 1 where it does not depend on that object). Aggregates mask the
last axis with `valid` and their conditions and reduce it. No Python loop runs over states or
objects; the only loop is over chunks, which bounds memory for large N.

Temporal nodes (ir.TEMPORAL_KINDS) read other states: the chunks are then whole episodes of the
world's Timeline (`chunks`), axis 0 is time, and rulebook/temporal/language.py lowers each node onto
the kernels of rulebook/temporal (van Herk / Gil-Werman windows: cost independent of the window).

Identical subtrees (e.g. `all(far(o) for o in O)` used by three rules) are evaluated once per chunk:
the IR names variables by nesting depth, so equal subtrees are equal dataclasses, and `intern`
maps them to one instance.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from rulebook import ir
from rulebook.temporal import language
from rulebook.temporal.timeline import Timeline


@dataclass(frozen=True)
class ArrayOps:
    """An array library, as the evaluator needs it. Every IR op maps to one entry."""

    unary: Mapping[str, Callable[[Any], Any]]
    binary: Mapping[str, Callable[[Any, Any], Any]]
    call: Mapping[str, Callable[..., Any]]
    where: Callable[[Any, Any, Any], Any]
    # aggregate op -> reduce(values, mask): the last axis reduced over the members `mask` (an array
    # without the last axis); `values is mask` asks for the members themselves (count(S), empty(S))
    reduce: Mapping[str, Callable[[Any, Any], Any]]
    reshape: Callable[[Any, tuple[int, ...]], Any]
    broadcast_to: Callable[[Any, tuple[int, ...]], Any]
    constant: Callable[[float | bool | int, Any], Any]  # (value, like) -> array
    logical_and: Callable[[Any, Any], Any]
    # the library of rulebook/temporal's kernels for the temporal nodes: "numpy" or "torch"
    temporal: str = "numpy"


def intern(node: ir.Node, table: dict[ir.Node, ir.Node] | None = None,
           done: dict[int, tuple[ir.Node, ir.Node]] | None = None) -> ir.Node:
    """Return a tree in which equal subtrees are the same object (hash-consing).

    `done` maps a node already visited (by identity) to its interned form, so a subtree shared by
    several parents is walked once."""
    table = {} if table is None else table
    done = {} if done is None else done
    hit = done.get(id(node))
    if hit is not None and hit[0] is node:
        return hit[1]
    rebuilt = ir.map_children(node, lambda child: intern(child, table, done))
    out = table.setdefault(rebuilt, rebuilt)
    done[id(node)] = (node, out)  # the original is kept, so its id stays its own
    return out


Closure = Callable[["_Context"], Any]


class VectorizedEvaluator(ir.Visitor[Closure]):
    """Evaluates a program's rules and controllers on a chunk of states."""

    def __init__(self, program: ir.Program, params: Mapping[str, float], ops: ArrayOps,
                 backend: str = "the vectorized evaluator"):
        self.backend = backend  # the array library's name, for refusals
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
        self.temporal = any(ir.is_temporal(root) for root in stack_roots(self))
        self._fns: dict[tuple[int, int], tuple[ir.Node, Callable[[_Context], Any]]] = {}

    def evaluate(self, roots: list[ir.Node], world: Mapping[str, Any], n: int,
                 timeline: Timeline | None = None) -> list[Any]:
        """Each root evaluated on the n states of `world` (arrays already on the right device).

        `timeline`: the chunk's time axis (whole episodes); None reads it from the chunk's `time.*`
        fields when a temporal node needs it."""
        ctx = _Context(self, world, n, timeline, roots)
        return [self.ops.broadcast_to(self.compiled(root, 0)(ctx), (n,)) for root in roots]

    # ------------------------------------------------------------ IR -> closures, once per node and depth
    def compiled(self, node: ir.Node, depth: int) -> Callable[[_Context], Any]:
        """A closure computing `node` inside `depth` aggregates (variable oK is object axis K).

        Compiling once removes the dispatch on node types from every chunk. Shared subtrees keep their
        value for the rest of the chunk.
        """
        key = (id(node), depth)
        if key not in self._fns:
            fn = self._compile(node, depth)
            if id(node) in self.shared:
                fn = _memoized(fn, key)
            self._fns[key] = (node, fn)  # holding the node keeps its id from being reused
        return self._fns[key][1]

    def _compile(self, node: ir.Node, depth: int) -> Closure:
        return self.visit(node, depth)

    def visit_Const(self, node: ir.Const, depth: int) -> Closure:
        value, constant = node.value, self.ops.constant
        return lambda ctx: constant(value, ctx.like)

    def visit_Param(self, node: ir.Param, depth: int) -> Closure:
        value, constant = self.params[node.name], self.ops.constant
        return lambda ctx: constant(value, ctx.like)

    def visit_EgoField(self, node: ir.EgoField, depth: int) -> Closure:
        key, ones, reshape = f"ego.{node.name}", (1,) * depth, self.ops.reshape
        return lambda ctx: reshape(ctx.world[key], (ctx.n, *ones))

    def visit_ObjField(self, node: ir.ObjField, depth: int) -> Closure:
        key, axis, reshape = f"obj.{node.name}", int(node.var[1:]), self.ops.reshape
        return lambda ctx: reshape(ctx.world[key], ctx.leaf_shape(depth, axis))

    def visit_DefRef(self, node: ir.DefRef, depth: int) -> Closure:
        ops, name, ones = self.ops, node.name, (1,) * depth
        body = self.compiled(self.defs[name], 0)

        def definition(ctx):
            if name not in ctx.defs:
                ctx.defs[name] = ops.broadcast_to(body(ctx), (ctx.n,))
            return ops.reshape(ctx.defs[name], (ctx.n, *ones))

        return definition

    def visit_Unary(self, node: ir.Unary, depth: int) -> Closure:
        unary_op = ir.rule_for(self.ops.unary, node.op, self.backend, "the unary op")
        x = self.compiled(node.operand, depth)
        return lambda ctx: unary_op(x(ctx))

    def visit_Binary(self, node: ir.Binary, depth: int) -> Closure:
        binary_op = ir.rule_for(self.ops.binary, node.op, self.backend, "the binary op")
        a, b = self.compiled(node.left, depth), self.compiled(node.right, depth)
        return lambda ctx: binary_op(a(ctx), b(ctx))

    def visit_Call(self, node: ir.Call, depth: int) -> Closure:
        f = ir.rule_for(self.ops.call, node.fn, self.backend, "the function")
        args = [self.compiled(a, depth) for a in node.args]
        return lambda ctx: f(*(a(ctx) for a in args))

    def visit_Piecewise(self, node: ir.Piecewise, depth: int) -> Closure:
        cases = [(self.compiled(c, depth), self.compiled(v, depth)) for c, v in reversed(node.cases)]
        otherwise, where = self.compiled(node.otherwise, depth), self.ops.where

        def piecewise(ctx):
            result = otherwise(ctx)
            for cond, value in cases:
                result = where(cond(ctx), value(ctx), result)
            return result

        return piecewise

    def visit_Aggregate(self, node: ir.Aggregate, depth: int) -> Closure:
        ops, inner = self.ops, depth + 1
        reduce = ir.rule_for(ops.reduce, node.op, self.backend, "the aggregate")
        conds = [self.compiled(c, inner) for c in node.conds]
        mask_key = (tuple(id(c) for c in node.conds), inner)
        logical_and = ops.logical_and

        def membership(ctx):  # valid & every condition, shared by aggregates over the same set
            mask = ctx.masks.get(mask_key)
            if mask is None:
                mask = ops.reshape(ctx.world["obj.valid"], ctx.leaf_shape(inner, inner))
                for cond in conds:
                    mask = logical_and(mask, cond(ctx))
                ctx.masks[mask_key] = mask
            return mask

        if isinstance(node.body, ir.Const) and node.body.value is True and node.op in ("any", "count"):
            return lambda ctx: reduce(membership(ctx), membership(ctx))  # count(S), empty(S)
        body = self.compiled(node.body, inner)
        return lambda ctx: reduce(body(ctx), membership(ctx))


    # ------------------------------------------------------------ temporal nodes (rulebook/temporal/language.py)
    def visit_Temporal(self, node: ir.Temporal, depth: int) -> Closure:
        return self._temporal(node, depth)

    def visit_PrevValue(self, node: ir.PrevValue, depth: int) -> Closure:
        return self._temporal(node, depth)

    def visit_WindowAggregate(self, node: ir.WindowAggregate, depth: int) -> Closure:
        return self._temporal(node, depth)

    def visit_Robustness(self, node: ir.Robustness, depth: int) -> Closure:
        return self._temporal(node, depth)

    def _temporal(self, node: ir.Node, depth: int) -> Closure:
        """The node lowered onto stl.py: its atoms computed at every state of the chunk (axis 0 is
        time, whole episodes), followed by id when they read a bound object, one vectorized stl.py
        evaluation over the chunk's Timeline."""
        lowered = language.lower(node, self.params)
        free = sorted(ir.free_object_vars(node))
        if len(free) > 1:
            raise ir.unsupported(self.backend, f"a temporal operator over two objects ({', '.join(free)})")
        axis = int(free[0][1:]) if free else None
        atoms = [(name, self.compiled(n, depth), kind) for name, n, kind in lowered.atoms]
        ops, lib, what = self.ops, self.ops.temporal, language.reads_what(node)

        def temporal(ctx):
            shape = ctx.leaf_shape(depth, axis)
            flat = (ctx.n,) if axis is None else (ctx.n, ctx.m)
            columns = None if axis is None else ctx.slot_columns(what)
            if columns is not None and columns.k == 0:  # no object at any state: nothing to follow
                return ops.broadcast_to(ops.constant(False if lowered.is_condition else 0.0, ctx.like), shape)
            signals = {}
            for name, fn, kind in atoms:
                v = _as_signal(ops.reshape(ops.broadcast_to(fn(ctx), shape), flat), kind, lib)
                signals[name] = v if columns is None else columns.to_columns(v)
            present = None if columns is None else columns.present
            out = language.evaluate(lowered, signals, ctx.timeline, present, lib)
            if columns is not None:
                out = columns.to_slots(out)
            if lowered.is_condition:
                out = out > 0
            return ops.reshape(out, shape)

        return temporal


def _as_signal(v: Any, kind: str, lib: str) -> Any:
    """An atom's values as stl.py reads them: float64; a condition as +1 (true) / -1 (false)."""
    if lib == "torch":
        import torch

        if kind == "bool":
            one = torch.ones((), dtype=torch.float64, device=v.device)
            return torch.where(torch.as_tensor(v, dtype=torch.bool), one, -one)
        return torch.as_tensor(v, dtype=torch.float64)
    import numpy as np

    if kind == "bool":
        return np.where(v, 1.0, -1.0)
    return np.asarray(v, dtype=np.float64)


class _Columns:
    """A chunk's slots (N, M) <-> id columns (N, K) in one array library (differentiable in torch)."""

    def __init__(self, sc: language.SlotColumns, lib: str, device: Any):
        import numpy as np

        self.lib, self.n, self.m, self.k = lib, sc.column.shape[0], sc.column.shape[1], sc.k
        rows, slots = np.nonzero(sc.column >= 0)
        cols = sc.column[rows, slots]
        self.rows: Any
        self.slots: Any
        self.cols: Any
        self.present: Any  # index arrays of numpy or torch (`lib`)
        if lib == "torch":
            import torch

            def index(a):
                return torch.as_tensor(a, dtype=torch.int64, device=device)

            self.rows, self.slots, self.cols = index(rows), index(slots), index(cols)
            self.present = torch.as_tensor(sc.valid, device=device)
        else:
            self.rows, self.slots, self.cols, self.present = rows, slots, cols, sc.valid

    def to_columns(self, v: Any) -> Any:
        if self.lib == "torch":
            import torch

            t_out = torch.zeros((self.n, self.k), dtype=v.dtype, device=v.device)
            return t_out.index_put((self.rows, self.cols), v[self.rows, self.slots])
        import numpy as np

        out = np.zeros((self.n, self.k), dtype=v.dtype)
        out[self.rows, self.cols] = v[self.rows, self.slots]
        return out

    def to_slots(self, v: Any) -> Any:
        if self.lib == "torch":
            import torch

            tv = torch.broadcast_to(v, (self.n, self.k))
            t_out = torch.zeros((self.n, self.m), dtype=tv.dtype, device=tv.device)
            return t_out.index_put((self.rows, self.slots), tv[self.rows, self.cols])
        import numpy as np

        nv = np.broadcast_to(v, (self.n, self.k))
        out = np.zeros((self.n, self.m), dtype=nv.dtype)
        out[self.rows, self.slots] = nv[self.rows, self.cols]
        return out


def stack_roots(ev: VectorizedEvaluator) -> list[ir.Node]:
    """Every root the evaluator compiled: definitions, rules, controllers."""
    return [*ev.defs.values(), *ev.rules, *ev.controllers.values()]


def _memoized(fn: Callable[[_Context], Any], key: tuple[int, int]) -> Callable[[_Context], Any]:
    def memo(ctx):
        value = ctx.memo.get(key)
        if value is None:
            value = ctx.memo[key] = fn(ctx)
        return value

    return memo


class _Context:
    """One chunk's world and the values computed on it so far."""

    def __init__(self, ev: VectorizedEvaluator, world: Mapping[str, Any], n: int,
                 timeline: Timeline | None = None, roots: list[ir.Node] | None = None):
        self.world, self.n = world, n
        self.lib = ev.ops.temporal
        self.ev, self.roots = ev, roots
        self._timeline = timeline
        self._windows_checked = False
        self._columns: _Columns | None = None
        self.m = world["obj.valid"].shape[1]
        self.like = world["obj.valid"]
        self.memo: dict[tuple[int, int], Any] = {}
        self.defs: dict[str, Any] = {}
        self.masks: dict[tuple, Any] = {}

    @property
    def timeline(self) -> Timeline:
        """The chunk's time axis: given by the caller, or read from the chunk's `time.*` fields."""
        if self._timeline is None:
            self._timeline = language.world_timeline(self.world, self.n)
        if not self._windows_checked:
            roots = stack_roots(self.ev) if self.roots is None else self.roots
            language.check_windows(roots, self.ev.defs, self.ev.params, self._timeline)
            self._windows_checked = True
        return self._timeline

    def slot_columns(self, what: str) -> _Columns:
        """The chunk's slots <-> id columns, computed once (errors name `obj.id` and `what`)."""
        if self._columns is None:
            sc = language.slot_columns(self.world, self.timeline, f"{what} reads a field of an object")
            self._columns = _Columns(sc, self.lib, getattr(self.like, "device", None))
        return self._columns

    def leaf_shape(self, depth: int, axis: int | None) -> tuple[int, ...]:
        m = self.m
        return (self.n, *(m if k == axis else 1 for k in range(1, depth + 1)))


def chunks(ev: VectorizedEvaluator, world: Mapping[str, Any], n: int, chunk_size: int):
    """(start, stop, Timeline or None) of each chunk: whole episodes of the world's Timeline when the
    program has temporal nodes (an episode longer than chunk_size is one chunk), else fixed slices."""
    if not ev.temporal:
        for start in range(0, n, chunk_size):
            yield start, min(n, start + chunk_size), None
        return
    yield from language.world_timeline(world, n).chunks(chunk_size)
