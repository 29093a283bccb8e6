"""fused backend: the IR compiled (with numba) into one loop per rulebook over states x objects.

Where the vectorized backends (numpy, torch) evaluate one IR node at a time over whole arrays, this
backend generates the Python source of one kernel per set of roots (all the rules, or one controller)
and lets numba compile it:

    for c in prange(chunks):                  # chunks of 1,024 states, in parallel (numba threads)
      for i in range(c's states):
        for j in range(m):                    # per set: its members' slots, listed without a branch
            slots[k] = j; k += <j is a member>
        for q in range(k): j = slots[q]       # the bodies of every aggregate of the stage over that set
            acc = <fold acc with body(j)>
        <definitions, in dependency order>
        out[i, k] = <rule k>                  # scalars only: no temporary of size N x M

Every state-level aggregate whose inputs are ready is computed in the same pass over the objects
(`sum(... for o in O)` of r1 and r2, `all(far(o) for o in O)`, `empty(O)` and `v_max` of the paper
share one loop, and one membership test per set); aggregates nested inside an aggregate's body run
as an inner loop. Equal subtrees are computed once per scope (the IR is hash-consed as for numpy).
The serial kernel (one thread) is the same body in one `for i in range(n)`.

That is the compacted kernel, for any number of object slots m. Worlds of 1 to MAX_UNROLLED_SLOTS slots
whose program nests no aggregate in another's body get the unrolled kernel instead, generated for that m:

    for i in range(n):                        # innermost: LLVM vectorizes it, 4 states per AVX2 op
        <slot 0: member test, bodies, folds as selects>  ...  <slot m-1: the same>
        <definitions>; out[i].s{k} = <rule k>

Every slot's bodies are computed and folded where the slot is a member, in slot order, with the same
operations per state as the compacted kernel: the same bits (tested), in ~0.5x its time on the paper's
rules (docs/logs.md). Numeric object fields and `out` are passed as record views (one field per slot),
whose constant offsets LLVM can vectorize where a 2-D index's run-time row length stops it; boolean
fields as words of up to 8 slots' bytes (`bool_words`), one load per word; a piecewise of
one unary call in every branch (`if o.vehicle then sqrt(a) else sqrt(b)`) is one call of the selected
argument; the parallel kernel calls the serial one on chunks of states.

Semantics are the reference interpreter's (backends/reference.py): IEEE division (x/0 = +-inf,
0/0 = nan; numba's error model "numpy"), sqrt of a negative is 0, min/max of a NaN is NaN, empty
aggregates are sum 0, min +inf, max -inf, all true, any false, count 0, `x ^ y` as IEEE pow (0 ^ negative
is +-inf, a negative base with a fractional exponent NaN). Two documented differences in rounding only: a sum
is accumulated left to right (the reference uses `math.fsum`; numpy also rounds), and a sum of +inf
and -inf is NaN where `math.fsum` raises.

The world's NaN/inf check (`validate_world`'s: ego fields everywhere, object fields in valid slots)
is done by the kernel as it reads: a boolean per chunk says whether a value it read was NaN or +-inf,
and only then does the check run again over the arrays, to name the field and the first bad index
(the same WorldError as the numpy scorer's); one pass over the data instead of two.

Parameters are kernel arguments (not constants baked into the code), so one compilation serves every
parameter valuation: `Rulebook.with_params` hands the compiled kernels to the new book.
numba is an optional extra (`pip install 'rulebook-av[fast]'`); the rest of rulebook never needs it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.backends.vectorized import intern
from rulebook.errors import BackendError, RulebookError
from rulebook.world import check_finite_fields, required_fields

MISSING_NUMBA = ("backend `fused` needs numba, which is not installed: pip install 'rulebook-av[fast]' "
                 "(or pip install numba)")

# An index masked with this is unchanged and known to LLVM to be >= 0, which removes numba's
# negative-index wraparound from every array access (about 10% of the paper's kernel).
NONNEGATIVE = "0x7FFFFFFFFFFFFFFF"
CHUNK = 1024  # states per unit of work of the parallel kernel (and per allocation of its slot lists)
MAX_UNROLLED_SLOTS = 16  # worlds with more object slots get the compacted kernel (see `unrollable`)

# ---------------------------------------------------------------- op tables (one entry per IR op)
# Each entry formats Python source from the source of its operands (temporaries or literals).
UNARY: dict[str, str] = {"neg": "(-{0})", "not": "(not {0})"}
BINARY: dict[str, str] = {
    "add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})", "div": "({0} / {1})",
    "pow": "_pow({0}, {1})",
    "lt": "({0} < {1})", "le": "({0} <= {1})", "gt": "({0} > {1})", "ge": "({0} >= {1})",
    "eq": "({0} == {1})", "ne": "({0} != {1})", "and": "({0} and {1})", "or": "({0} or {1})",
}
CALL: dict[str, str] = {"sqrt": "_sqrt({0})", "abs": "abs({0})", "min": "_min2", "max": "_max2",
                        "clip": "_clip({0}, {1}, {2})"}
ONE_CALL = {"sqrt", "abs"}  # unary functions a piecewise of calls is hoisted out of (unrolled kernels)
# Aggregates: (initial value, the statement that folds one slot's value `b` into `acc` where `member`).
# Selects, not branches: a non-member's `b` may be anything (NaN included) and is never used.
# min/max keep the first of equal values (Python's min/max) and stick at NaN once one is seen.
AGGREGATE: dict[str, tuple[str, str]] = {
    "sum": ("0.0", "{acc} += {b} if {member} else 0.0"),
    "min": ("inf", "{acc} = {b} if {member} & (not ({b} >= {acc})) & ({acc} == {acc}) else {acc}"),
    "max": ("-inf", "{acc} = {b} if {member} & (not ({b} <= {acc})) & ({acc} == {acc}) else {acc}"),
    "all": ("True", "{acc} = {acc} & ((not {member}) | {b})"),
    "any": ("False", "{acc} = {acc} | ({member} & {b})"),
    "count": ("0.0", "{acc} += 1.0 if {member} & {b} else 0.0"),
}


# The scalar functions the generated kernels call (the reference's semantics), written into the same
# generated module as the kernels so that numba's on-disk cache holds the whole thing.
HELPERS_SOURCE = """
import math

import numpy as np
from numba import njit, prange

inf = math.inf
nan = math.nan
_scalar = njit(inline="always", error_model="numpy")


# Written as selects (no branch): sqrt of a negative (or -0.0) is +0.0, of NaN is NaN; min/max return
# the first argument on ties and NaN if either is NaN, as the reference's min/max.
@_scalar
def _sqrt(x):
    return math.sqrt(x if (x > 0.0) | (x != x) else 0.0)


@_scalar
def _min2(a, b):
    return a if (a <= b) | (a != a) else b


@_scalar
def _max2(a, b):
    return a if (a >= b) | (a != a) else b


@_scalar
def _clip(x, lo, hi):
    return _min2(_max2(x, lo), hi)


@_scalar
def _pow(a, b):
    # 0 ^ negative is IEEE pow's +-inf, as in the reference (math.pow raises there); the rest is C pow
    if a == 0.0 and b < 0.0:
        if b > -math.inf and math.floor(b) == b and math.floor(b / 2.0) * 2.0 != b:  # an odd integer
            return math.copysign(math.inf, a)
        return math.inf
    return math.pow(a, b)
"""


def _numba():
    try:
        import numba
    except ImportError:
        raise BackendError(MISSING_NUMBA) from None
    return numba


# ---------------------------------------------------------------- code generation


@dataclass(frozen=True)
class KernelSource:
    """The generated source of one kernel and the names of its arguments, in order.

    `text` defines `kernel_parallel` (states in `prange`) and `kernel_serial` (the same body in `range`).
    """

    text: str
    fields: tuple[str, ...]  # world keys, e.g. ("ego.v", "obj.d", "obj.valid")
    params: tuple[str, ...]
    outputs: int


class KernelGenerator:
    """IR roots -> the Python source of one numba kernel. One method per node kind."""

    def __init__(self, program: ir.Program, defs: Mapping[str, ir.Node], roots: Sequence[ir.Node],
                 slots: int | None = None):
        self.program = program
        self.defs = defs
        self.roots = list(roots)
        # None: compacted loops over a run-time number of slots. An int m: the kernel is for worlds with
        # exactly m object slots, every loop over the objects unrolled (see `unrolled_text`).
        self.unrolled = slots
        self.slot: dict[int, int] = {}  # unrolled: depth -> the slot whose copy of a body is emitted
        self.booleans = {"obj.valid", *(k for k, ty in required_fields(program).items() if isinstance(ty, ir.BoolT))}
        self.lines: list[str] = []
        self.indent = 2  # inside `def` and `for i in prange`
        self.counter = 0
        self.fields: dict[str, str] = {}  # world key -> argument name
        self.params: dict[str, str] = {}  # parameter -> argument name
        self.memo: dict[int, str] = {}  # id(node) -> the temporary holding it in the current scope
        self.keep: list[ir.Node] = []  # holds nodes whose ids key `memo`
        self.defs_done: dict[str, str] = {}  # definition -> its temporary (state level)
        self.scratch: list[str] = []  # the slot lists of the compacted loops (`m` integers each)

    # ------------------------------------------------------------ plumbing
    def emit(self, line: str) -> None:
        self.lines.append("    " * self.indent + line)

    def tmp(self, prefix: str = "t") -> str:
        self.counter += 1
        return f"{prefix}{self.counter}"

    def field(self, key: str) -> str:
        if key not in self.fields:
            self.fields[key] = "f_" + key.replace(".", "_")
        return self.fields[key]

    def param(self, name: str) -> str:
        if name not in self.params:
            self.params[name] = f"p_{name}"
        return self.params[name]

    def scoped(self, indent: bool = True):
        """A nested scope (a branch or a loop body): what it computes is not visible after it."""
        gen, step = self, int(indent)

        class _Scope:
            def __enter__(self):
                self.saved = dict(gen.memo)
                gen.indent += step

            def __exit__(self, *exc):
                gen.memo = self.saved
                gen.indent -= step

        return _Scope()

    # ------------------------------------------------------------ the kernel
    def kernel(self) -> KernelSource:
        valid = self.field("obj.valid")
        body_start = len(self.lines)
        self.schedule_state_level()
        for k, root in enumerate(self.roots):
            value = self.expr(root)
            if isinstance(root.ty, ir.BoolT):
                value = f"(1.0 if {value} else 0.0)"
            self.emit(f"out[i].s{k} = {value}" if self.unrolled is not None else f"out[i, {k}] = {value}")
        # `nonfinite` gets, per chunk of states, whether a numeric value the kernel reads is NaN or +-inf
        # (in a valid slot, or at the ego): the world's NaN/inf check rides on the kernel's own reads
        # instead of a pass over the data of its own.
        body = [*self.finite_check(), *self.lines[body_start:]]
        args = [*self.fields.values(), *self.params.values(), "out", "nonfinite"]
        text = (self.compacted_text if self.unrolled is None else self.unrolled_text)(valid, body, args)
        return KernelSource(text, tuple(self.fields), tuple(self.params), len(self.roots))

    def compacted_text(self, valid: str, body: list[str], args: list[str]) -> str:
        """The module text of the compacted kernels: `kernel_parallel` and `kernel_serial`, one body."""
        # The slot lists of the compacted loops (`m` integers each) are allocated once per call in the
        # serial kernel, once per chunk of states in the parallel one (each thread its own); the loop
        # body is the same code, so that threads change no result.
        alloc = [f"{slots} = np.empty(m, np.int64)" for slots in self.scratch]
        shape = [f"def {{name}}({', '.join(args)}):", f"    n = {valid}.shape[0]", f"    m = {valid}.shape[1]"]
        serial = [*shape, *("    " + a for a in alloc), "    bad = False", "    for i in range(n):", *body,
                  "    nonfinite[0] = bad"]
        parallel = [*shape, f"    for c in prange((n + {CHUNK - 1}) // {CHUNK}):", *("        " + a for a in alloc),
                    "        bad = False",
                    f"        for i in range((c * {CHUNK}) & {NONNEGATIVE}, min(n, (c + 1) * {CHUNK})):",
                    *("    " + line for line in body), "        nonfinite[c] = bad"]
        text = ""
        for name, lines in (("kernel_parallel", parallel), ("kernel_serial", serial)):
            text += "\n\n" + "\n".join([lines[0].format(name=name), *lines[1:]]) + "\n"
        return text

    def unrolled_text(self, valid: str, body: list[str], args: list[str]) -> str:
        """The module text of the kernels for worlds of exactly `m` object slots, every loop over them
        unrolled (m copies of each body, member tests as selects): the loop over states is then the
        innermost loop and has no data-dependent branch, so LLVM vectorizes it, four states per AVX2
        instruction, with the same operations in the same order per state (the results are the
        compacted kernel's, bit for bit).

        Numeric object fields are passed as (n,) record arrays with one field `s{j}` per slot (a zero-copy
        view of the (n, m) array), boolean ones as words (`bool_words`), and `out` as an (n, roots) record
        view: a record's fields are at constant offsets, where a 2-D index `[i, j]` multiplies by the
        run-time row length, which LLVM can only vectorize by guessing that it is 1.
        """
        # The serial kernel is compiled in the module (the parallel one calls it): numba's parfor
        # lowering of the unrolled body itself took 26 s to compile (the paper's, 8 slots) and was not
        # vectorized.
        serial = ["@_kernel", f"def kernel_serial({', '.join(args)}):", f"    n = {valid}.shape[0]",
                  "    bad = False", "    for i in range(n):", *body, "    nonfinite[0] = bad"]
        chunk = [f"{a}[lo:hi]" for a in self.fields.values()] + list(self.params.values())
        parallel = [f"def kernel_parallel({', '.join(args)}):", f"    n = {valid}.shape[0]",
                    f"    for c in prange((n + {CHUNK - 1}) // {CHUNK}):",
                    f"        lo = (c * {CHUNK}) & {NONNEGATIVE}", f"        hi = min(n, lo + {CHUNK})",
                    f"        kernel_serial({', '.join(chunk)}, out[lo:hi], nonfinite[c:c + 1])"]
        return ('\n\n# numba\'s on-disk cache only for a module loaded from a file\n'
                '_kernel = njit(error_model="numpy", nogil=True, cache="__file__" in globals())\n\n\n'
                + "\n".join(serial) + "\n\n\n" + "\n".join(parallel) + "\n")

    def finite_check(self) -> list[str]:
        """The lines (at the state loop's indent) setting `bad` when a numeric field the kernel reads holds
        NaN or +-inf: ego fields at every state, object fields in valid slots only (padded slots may hold
        anything), as `validate_world`'s check does."""
        numeric = {key for key, ty in required_fields(self.program).items() if isinstance(ty, ir.FloatT)}
        ego = [arg for key, arg in self.fields.items() if key in numeric and key.startswith("ego.")]
        obj = [arg for key, arg in self.fields.items() if key in numeric and key.startswith("obj.")]
        pad = "    " * self.indent
        lines = []
        if ego:  # x * 0.0 is NaN exactly when x is NaN or +-inf; the sum of such terms, when one is
            zero = " + ".join(f"{arg}[i] * 0.0" for arg in ego)
            lines += [f"{pad}z = {zero}", f"{pad}bad |= z != z"]
        if obj and self.unrolled is not None:
            valid = self.field("obj.valid")
            for j in range(self.unrolled):
                zero = " + ".join(f"{arg}[i].s{j} * 0.0" for arg in obj)
                lines += [f"{pad}z = {zero}", f"{pad}bad |= ({self.slot_value('obj.valid', j)}) & (z != z)"]
        elif obj:  # branch-free: a boolean OR per slot, no float accumulator (whose chain would serialize)
            valid = self.field("obj.valid")
            zero = " + ".join(f"{arg}[i, jf] * 0.0" for arg in obj)
            lines += [f"{pad}for jf in range(m):", f"{pad}    z = {zero}", f"{pad}    bad |= {valid}[i, jf] & (z != z)"]
        return lines

    def schedule_state_level(self) -> None:
        """Emit the definitions and the state-level aggregates in stages, each stage's aggregates fused.

        A definition's stage is the latest stage of what it reads; an aggregate's stage is one more
        than the latest definition it reads (definitions are computed between the loops).
        """
        used_defs: list[str] = []
        seen: set[str] = set()

        def visit_defs(node: ir.Node) -> None:
            for n in ir.walk(node):
                if isinstance(n, ir.DefRef) and n.name not in seen:
                    seen.add(n.name)
                    visit_defs(self.defs[n.name])
                    used_defs.append(n.name)

        for root in self.roots:
            visit_defs(root)
        order = [name for name, _ in self.program.defs if name in seen]  # dependency order
        stage: dict[str, int] = {}
        aggregates: dict[int, tuple[ir.Aggregate, int]] = {}

        def top_aggregates(node: ir.Node):
            if isinstance(node, ir.Aggregate):
                yield node
                return
            for child in node.children():
                yield from top_aggregates(child)

        def def_refs(node: ir.Node) -> set[str]:
            return {n.name for n in ir.walk(node) if isinstance(n, ir.DefRef)}

        def aggregate_stage(agg: ir.Aggregate) -> int:
            return 1 + max((stage[d] for d in def_refs(agg)), default=0)

        for name in order:
            body = self.defs[name]
            s = max((stage[d] for d in def_refs(body)), default=0)
            for agg in top_aggregates(body):
                a = aggregate_stage(agg)
                aggregates.setdefault(id(agg), (agg, a))
                s = max(s, a)
            stage[name] = s
        for root in self.roots:
            for agg in top_aggregates(root):
                aggregates.setdefault(id(agg), (agg, aggregate_stage(agg)))
        last = max([*stage.values(), *(a for _, a in aggregates.values())], default=0)
        for s in range(last + 1):
            self.fused_loop([agg for agg, a in aggregates.values() if a == s])
            for name in order:
                if stage[name] == s:
                    self.memo_def(name)

    def memo_def(self, name: str) -> None:
        value = self.expr(self.defs[name])
        var = self.tmp("d")
        self.emit(f"{var} = {value}  # def {name}")
        self.defs_done[name] = var

    def fused_loop(self, aggregates: list[ir.Aggregate]) -> None:
        """One loop over the objects computing every aggregate given (all at state level, depth 1)."""
        if not aggregates:
            return
        self.aggregate_loop(aggregates, depth=1)

    def hoist(self, aggregates: Sequence[ir.Aggregate], depth: int) -> None:
        """Compute before the loop over `j{depth}` what does not depend on its object (`ego.v * tau`,
        `v^2 / (2 a_brake)` inside `far(o)`): the loop body then reads temporaries. Pure, so computing
        them even when no object is a member changes no value."""
        varying: dict[int, bool] = {}

        def depends(node: ir.Node) -> bool:
            if id(node) not in varying:
                if isinstance(node, ir.ObjField):
                    varying[id(node)] = int(node.var[1:]) >= depth
                elif isinstance(node, ir.Aggregate):
                    varying[id(node)] = True  # a loop of its own: left where it is
                else:
                    varying[id(node)] = any([depends(c) for c in node.children()])
            return varying[id(node)]

        def visit(node: ir.Node) -> None:
            if not depends(node):
                if node.children() and not isinstance(node, ir.DefRef):
                    self.expr(node)
                return
            for child in node.children():
                visit(child)

        for agg in aggregates:
            for node in (*agg.conds, agg.body):
                visit(node)

    def aggregate_loop(self, aggregates: list[ir.Aggregate], depth: int) -> None:
        """acc_k for each aggregate, in one loop `for j{depth}`; members tested once per set."""
        self.hoist(aggregates, depth)
        accs = []
        for agg in aggregates:
            if agg.op not in AGGREGATE:
                raise BackendError(f"backend `fused` cannot compile the aggregate `{agg.op}`")
            acc = self.tmp("acc")
            self.emit(f"{acc} = {AGGREGATE[agg.op][0]}")
            accs.append(acc)
        groups: dict[tuple[int, ...], list[int]] = {}
        for k, agg in enumerate(aggregates):
            groups.setdefault(tuple(id(c) for c in agg.conds), []).append(k)
        fold = self.compacted_group if self.unrolled is None else self.unrolled_group
        for members in groups.values():
            fold([aggregates[k] for k in members], [accs[k] for k in members], depth)
        for agg, acc in zip(aggregates, accs):
            self.memo[id(agg)] = acc
            self.keep.append(agg)

    def compacted_group(self, aggregates: list[ir.Aggregate], accs: list[str], depth: int) -> None:
        """Fold aggregates over one set into `accs`: first the members' slots, listed without a branch (a
        membership test on random data is a branch mispredicted about once per member), then a loop over
        the members only. The members are visited in slot order, as the reference does."""
        j = f"j{depth}"
        slots, count, q = self.tmp("slots"), self.tmp("k"), self.tmp("q")
        self.scratch.append(slots)
        self.emit(f"{count} = 0")
        self.emit(f"for {j} in range(m):")
        with self.scoped():
            member = self.conjunction(f"{self.field('obj.valid')}[i, {j}]", aggregates[0].conds)
            self.emit(f"{slots}[{count}] = {j}")
            self.emit(f"{count} += {member}")
        self.emit(f"for {q} in range({count}):")
        with self.scoped():
            self.emit(f"{j} = {slots}[{q}] & {NONNEGATIVE}")
            for agg, acc in zip(aggregates, accs):
                self.emit(AGGREGATE[agg.op][1].format(acc=acc, b=self.expr(agg.body), member="True"))

    def unrolled_group(self, aggregates: list[ir.Aggregate], accs: list[str], depth: int) -> None:
        """Fold aggregates over one set into `accs`: every slot's copy of the bodies, folded where the
        slot is a member (a select); slots in order, as the reference visits them."""
        for slot in range(self.unrolled or 0):
            self.slot[depth] = slot
            with self.scoped(indent=False):
                member = self.conjunction(self.slot_value("obj.valid", slot), aggregates[0].conds)
                for agg, acc in zip(aggregates, accs):
                    self.emit(AGGREGATE[agg.op][1].format(acc=acc, b=self.expr(agg.body), member=member))
        self.slot.pop(depth, None)

    def conjunction(self, valid: str, conds: Sequence[ir.Node]) -> str:
        """A boolean temporary: the slot is valid and every condition holds (all computed, no branch)."""
        var = self.tmp("mem")
        self.emit(f"{var} = {valid}")
        for c in conds:
            self.emit(f"{var} = {var} & {self.expr(c)}")
        return var

    # ------------------------------------------------------------ expressions
    def expr(self, node: ir.Node) -> str:
        """Source of an expression holding `node`'s value; statements it needs are emitted first."""
        if id(node) in self.memo:
            return self.memo[id(node)]
        method = getattr(self, f"expr_{type(node).__name__}", None)
        if method is None:
            raise BackendError(f"backend `fused` cannot compile the node `{type(node).__name__}`")
        value = method(node)
        if not _is_atom(value):
            var = self.tmp()
            self.emit(f"{var} = {value}")
            value = var
        self.memo[id(node)] = value
        self.keep.append(node)
        return value

    def expr_Const(self, node: ir.Const) -> str:
        if isinstance(node.ty, ir.BoolT):
            return "True" if node.value else "False"
        if isinstance(node.ty, ir.EnumT):
            return str(int(node.value))
        return _float_literal(float(node.value))

    def expr_Param(self, node: ir.Param) -> str:
        return self.param(node.name)

    def expr_EgoField(self, node: ir.EgoField) -> str:
        if node.name.startswith(ir.NEXT) or node.name in ir.STEP_QUANTITIES:
            raise BackendError(f"backend `fused` scores states, not steps: `ego.{node.name}` is lemma-only")
        return f"{self.field('ego.' + node.name)}[i]"

    def expr_ObjField(self, node: ir.ObjField) -> str:
        if node.name.startswith(ir.NEXT) or node.name in ir.STEP_QUANTITIES:
            raise BackendError(f"backend `fused` scores states, not steps: `{node.var}.{node.name}` is lemma-only")
        depth = int(node.var[1:])
        if self.unrolled is not None:
            return self.slot_value("obj." + node.name, self.slot[depth])
        return f"{self.field('obj.' + node.name)}[i, j{depth}]"

    def slot_value(self, key: str, slot: int) -> str:
        """Unrolled kernels: an object field's value at state i, slot `slot`. A numeric field is a record
        array, one field per slot; a boolean one is read as little-endian words of up to 8 slots' bytes
        (`bool_words`), one load per word instead of a byte inserted into a vector per slot."""
        arg = self.field(key)
        if key not in self.booleans:
            return f"{arg}[i].s{slot}"
        word, byte = bool_slot(self.unrolled or 0, slot)
        return f"((np.uint64({arg}[i].w{word}) >> np.uint64({8 * byte})) & np.uint64(255)) != np.uint64(0)"

    def expr_DefRef(self, node: ir.DefRef) -> str:
        if node.name not in self.defs_done:
            raise BackendError(f"backend `fused`: definition `{node.name}` used before it is computed")
        return self.defs_done[node.name]

    def expr_Unary(self, node: ir.Unary) -> str:
        if node.op not in UNARY:
            raise BackendError(f"backend `fused` cannot compile the operator `{node.op}`")
        return UNARY[node.op].format(self.expr(node.operand))

    def expr_Binary(self, node: ir.Binary) -> str:
        if node.op not in BINARY:
            raise BackendError(f"backend `fused` cannot compile the operator `{node.op}`")
        a, b = self.expr(node.left), self.expr(node.right)
        if node.op == "pow" and isinstance(node.right, ir.Const) and float(node.right.value) == 2.0:
            return f"({a} * {a})"  # v^2: a multiply, as in the numpy backend
        if node.op in ("and", "or"):  # both sides are pure: computing both gives the short-circuit's value
            return f"({a} {'&' if node.op == 'and' else '|'} {b})"
        return BINARY[node.op].format(a, b)

    def expr_Call(self, node: ir.Call) -> str:
        if node.fn not in CALL:
            raise BackendError(f"backend `fused` cannot compile the function `{node.fn}`")
        args = [self.expr(a) for a in node.args]
        if node.fn in ("min", "max"):  # n-ary, folded left as the reference's min(*xs)
            value = args[0]
            for a in args[1:]:
                var = self.tmp()
                self.emit(f"{var} = {CALL[node.fn]}({value}, {a})")
                value = var
            return value
        return CALL[node.fn].format(*args)

    def expr_Piecewise(self, node: ir.Piecewise) -> str:
        """The first true condition wins. Every branch is computed (all are pure and IEEE arithmetic
        never traps) and the result selected, so the loop has no data-dependent branch to mispredict."""
        values = [value for _, value in node.cases] + [node.otherwise]
        fns = {v.fn if isinstance(v, ir.Call) and len(v.args) == 1 else "" for v in values}
        fn = fns.pop() if len(fns) == 1 else ""
        if self.unrolled is not None and fn in ONE_CALL:
            # `if c then sqrt(x) else sqrt(y)` as `sqrt(if c then x else y)`: the same value, one call
            # (a vectorized sqrt costs as much as several multiplies) where both would be computed.
            args = [v.args[0] for v in values if isinstance(v, ir.Call)]
            inner = ir.Piecewise(ty=args[-1].ty, cases=tuple((c, a) for (c, _), a in zip(node.cases, args)),
                                 otherwise=args[-1])
            self.keep.append(inner)
            return CALL[fn].format(self.expr(inner))
        result = _typed(self.expr(node.otherwise), node.ty)
        for cond, value in reversed(node.cases):
            c, v = self.expr(cond), _typed(self.expr(value), node.ty)
            var = self.tmp("pw")
            self.emit(f"{var} = {v} if {c} else {result}")
            result = var
        return result

    # temporal kinds read other states: one kernel pass over independent states cannot compute them
    def expr_Temporal(self, node: ir.Temporal) -> str:
        raise ir.unsupported("fused", f"node kind `Temporal` (the temporal op `{node.op}`: it reads other states)")

    def expr_PrevValue(self, node: ir.PrevValue) -> str:
        raise ir.unsupported("fused", "node kind `PrevValue` (it reads the previous state)")

    def expr_WindowAggregate(self, node: ir.WindowAggregate) -> str:
        raise ir.unsupported("fused", "node kind `WindowAggregate` (it reads other states)")

    def expr_Robustness(self, node: ir.Robustness) -> str:
        raise ir.unsupported("fused", "node kind `Robustness` (it reads other states)")

    def expr_Aggregate(self, node: ir.Aggregate) -> str:
        """An aggregate nested in another's body (state-level ones are scheduled before): a loop here."""
        depth = int(node.var[1:])
        if depth == 1:
            raise BackendError("backend `fused`: a state-level aggregate was not scheduled (internal)")
        self.aggregate_loop_nested(node, depth)
        return self.memo[id(node)]

    def aggregate_loop_nested(self, node: ir.Aggregate, depth: int) -> None:
        if self.unrolled is not None:
            raise BackendError("backend `fused`: nested aggregates are compiled compacted only (internal)")
        if node.op not in AGGREGATE:
            raise BackendError(f"backend `fused` cannot compile the aggregate `{node.op}`")
        self.hoist([node], depth)
        acc = self.tmp("acc")
        self.emit(f"{acc} = {AGGREGATE[node.op][0]}")
        j = f"j{depth}"
        valid = self.field("obj.valid")
        self.emit(f"for {j} in range(m):")
        with self.scoped():
            member = self.conjunction(f"{valid}[i, {j}]", node.conds)
            b = self.expr(node.body)
            self.emit(AGGREGATE[node.op][1].format(acc=acc, b=b, member=member))
        self.memo[id(node)] = acc
        self.keep.append(node)


def _is_atom(source: str) -> bool:
    return source.isidentifier() or source.replace(".", "", 1).lstrip("-").isdigit() or source in (
        "True", "False", "inf", "-inf", "nan") or source.endswith("]") and "(" not in source


def _float_literal(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "(-inf)"
    return repr(x)


def _zero(ty: ir.Type) -> str:
    if isinstance(ty, ir.BoolT):
        return "False"
    if isinstance(ty, ir.EnumT):
        return "0"
    return "0.0"


def _typed(source: str, ty: ir.Type) -> str:
    """A value of the piecewise's type (numba unifies a variable's type across its assignments)."""
    if isinstance(ty, ir.BoolT):
        return f"bool({source})"
    if isinstance(ty, ir.EnumT):
        return f"int({source})"
    return f"float({source})"


def generate(program: ir.Program, roots: Sequence[ir.Node], defs: Mapping[str, ir.Node] | None = None,
             slots: int | None = None) -> KernelSource:
    """The source of the kernel computing `roots` (nodes of `program`, or their interned copies);
    `slots` an int: the unrolled kernel for worlds with exactly that many object slots."""
    return KernelGenerator(program, dict(program.defs) if defs is None else defs, roots, slots).kernel()


def unrollable(roots: Sequence[ir.Node], defs: Mapping[str, ir.Node], slots: int) -> bool:
    """Whether the kernel for `roots` is compiled unrolled for worlds of `slots` object slots: from 1 to
    MAX_UNROLLED_SLOTS slots (code grows with the count), no aggregate nested in another's body (it
    would need m copies per copy), and a little-endian machine (boolean slots are read as words)."""
    if not 1 <= slots <= MAX_UNROLLED_SLOTS or not roots or sys.byteorder != "little":  # see `bool_words`
        return False
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        for n in ir.walk(todo.pop()):
            if isinstance(n, ir.Aggregate) and int(n.var[1:]) > 1:
                return False
            if isinstance(n, ir.DefRef) and n.name not in seen:
                seen.add(n.name)
                todo.append(defs[n.name])
    return True


def _word_sizes(slots: int) -> list[int]:
    """A row of `slots` one-byte booleans cut into words of 8, 4, 2, 1 bytes, largest first."""
    sizes = []
    while slots:
        size = next(b for b in (8, 4, 2, 1) if b <= slots)
        sizes.append(size)
        slots -= size
    return sizes


def bool_slot(slots: int, slot: int) -> tuple[int, int]:
    """(word, byte within the word) holding boolean slot `slot` of a row of `slots` (see `bool_words`)."""
    start = 0
    for word, size in enumerate(_word_sizes(slots)):
        if slot < start + size:
            return word, slot - start
        start += size
    raise IndexError(slot)


def bool_words(x: np.ndarray) -> np.ndarray:
    """An (n, m) C-contiguous boolean array as an (n,) record array of little-endian unsigned words
    w0, w1, ... (8, 4, 2, 1 bytes, largest first): a view, no copy; slot j is byte `bool_slot(m, j)`."""
    sizes = _word_sizes(x.shape[1])
    offsets = [sum(sizes[:k]) for k in range(len(sizes))]
    words = np.dtype({"names": [f"w{k}" for k in range(len(sizes))], "formats": [f"<u{b}" for b in sizes],
                      "offsets": offsets, "itemsize": x.shape[1]})
    return x.view(words).reshape(x.shape[0])


def _records(x: np.ndarray) -> np.ndarray:
    """An (n, m) C-contiguous array as an (n,) record array, fields s0..s{m-1}: a view, no copy."""
    fields = np.dtype([(f"s{j}", x.dtype) for j in range(x.shape[1])])
    return x.view(fields).reshape(x.shape[0])


# ---------------------------------------------------------------- compiled programs


class FusedProgram:
    """A program's kernels, compiled on first use (one per set of roots) and kept for its lifetime.

    Owned by a `Rulebook` (and shared by `with_params` copies: parameters are kernel arguments).
    `rules` and `controllers` mirror the vectorized evaluator's, so `Rulebook._run` picks roots alike.
    The generated module is also written to a content-addressed file under `cache_dir` (default
    $RULEBOOK_CACHE_DIR, else ~/.cache/rulebook/fused), so that numba's on-disk cache can skip the
    compilation in the next process (a CLI run, a Ray worker); an unwritable directory only costs time.
    """

    def __init__(self, program: ir.Program, cache_dir: str | os.PathLike | None = None, unroll: bool = True):
        self.program = program
        self.unroll = unroll  # False: always the compacted kernel (tests compare the two)
        table: dict[ir.Node, ir.Node] = {}
        self.defs = {name: intern(body, table) for name, body in program.defs}
        self.rules = [intern(r.body, table) for r in program.rules]
        self.controllers = {c.name: intern(c.body, table) for c in program.controllers}
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.numeric = {k for k, ty in required_fields(program).items() if isinstance(ty, ir.FloatT)}
        self._sources: dict[tuple[tuple[int, ...], int | None], KernelSource] = {}
        self._kernels: dict[tuple[tuple[int, ...], int | None, bool], Any] = {}
        self._unrolled: dict[tuple[tuple[int, ...], int], bool] = {}  # (roots, m) -> `unrollable` (an IR walk)

    def source(self, roots: Sequence[ir.Node], slots: int | None = None) -> KernelSource:
        """The kernel's source: compacted (`slots` None) or unrolled for `slots` object slots."""
        key = (tuple(id(r) for r in roots), slots)  # roots are this object's own (interned) nodes: ids are stable
        if key not in self._sources:
            try:
                self._sources[key] = generate(self.program, roots, self.defs, slots)
            except RecursionError:
                raise BackendError("backend `fused` cannot compile expressions nested this deeply; use "
                                   "backend `numpy`") from None
        return self._sources[key]

    def kernel(self, roots: Sequence[ir.Node], parallel: bool, slots: int | None = None):
        """The compiled kernel (numba dispatcher) for `roots` (`slots` as in `source`)."""
        key = (tuple(id(r) for r in roots), slots, parallel)
        if key not in self._kernels:
            numba = _numba()
            module = _load_module(HELPERS_SOURCE + self.source(roots, slots).text, self.cache_dir)
            fn = getattr(module, "kernel_parallel" if parallel else "kernel_serial")
            cache = getattr(module, "__file__", None) is not None
            if isinstance(fn, numba.core.dispatcher.Dispatcher):  # compiled in its module (unrolled serial)
                self._kernels[key] = fn
            else:
                self._kernels[key] = numba.njit(parallel=parallel, error_model="numpy", nogil=True, cache=cache)(fn)
        return self._kernels[key]

    def evaluate(self, roots: Sequence[ir.Node], world: Mapping[str, np.ndarray], params: Mapping[str, float],
                 threads: int | None = None) -> np.ndarray:
        """Each root on every state of a validated world: float64 (N, len(roots)).

        `threads` None uses numba's current thread count; 1 runs the serial kernel (no thread pool).
        """
        numba = _numba()
        limit = numba.config.NUMBA_NUM_THREADS
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                    or not 1 <= threads <= limit):
            raise RulebookError(f"threads must be an integer from 1 to {limit} (numba's thread pool), got {threads!r}")
        threads = numba.get_num_threads() if threads is None else threads
        n, m = world["obj.valid"].shape
        key = (tuple(id(r) for r in roots), m)
        if key not in self._unrolled:
            self._unrolled[key] = self.unroll and unrollable(roots, self.defs, m)
        slots = m if self._unrolled[key] else None
        src = self.source(roots, slots)
        out = np.empty((n, len(roots)), dtype=np.float64)
        args: list[Any] = [_contiguous(world[k]) for k in src.fields]  # the kernel's arrays, then its floats
        if slots is not None:  # object fields and `out` as record views (same memory)
            args = [a if not k.startswith("obj.") else bool_words(a) if a.dtype == np.bool_ else _records(a)
                    for k, a in zip(src.fields, args)]
        args += [float(params[p]) for p in src.params]
        result = out if slots is None else _records(out)
        if threads == 1:
            nonfinite = np.zeros(1, dtype=np.bool_)
            self.kernel(roots, parallel=False, slots=slots)(*args, result, nonfinite)
        else:
            nonfinite = np.zeros(max(1, -(-n // CHUNK)), dtype=np.bool_)
            fn = self.kernel(roots, parallel=True, slots=slots)
            previous = numba.get_num_threads()
            numba.set_num_threads(threads)
            try:
                fn(*args, result, nonfinite)
            finally:
                numba.set_num_threads(previous)
        if nonfinite.any():  # a NaN or inf among the values read: name the field and the index
            check_finite_fields(world, [k for k in src.fields if k in self.numeric])
        return out


def default_cache_dir() -> Path:
    env = os.environ.get("RULEBOOK_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "rulebook" / "fused"


def _load_module(text: str, cache_dir: Path) -> types.ModuleType:
    """The generated module, from a file named by its hash (written atomically), or from memory."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:24]
    name = f"rulebook_fused_{digest}"
    path = cache_dir / f"{name}.py"
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        if not path.is_file() or path.read_text() != text:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None  # a path ending in .py always gets a source loader
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba's cache re-imports the module by name when it loads
        spec.loader.exec_module(module)
        return module
    except OSError:
        module = types.ModuleType(name)
        exec(compile(text, f"<{name}>", "exec"), module.__dict__)
        return module


def _contiguous(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype.kind in "iu" and x.dtype != np.int64:
        x = x.astype(np.int64)  # enum codes: one integer type keeps one compiled signature
    return np.ascontiguousarray(x)


def compile_program(program: ir.Program) -> FusedProgram:
    """The fused program (kernels compile lazily, at the first evaluation of each set of roots)."""
    _numba()
    return FusedProgram(program)
