"""The step program: a rule program extended to speak of two states, x_t and x_{t+dt}.

Every ego and object field `f` gets a twin `next:f`; objects get `acc`, their acceleration during the
step; the ego and objects get `travel`, the distance each covers during the step (so that a lemma can
speak of one body's motion apart from the gap: next(o.d) = o.d + o.travel - ego.travel); every
definition `d` (rules as `rule:NAME`, controllers as `ctrl:NAME`) gets `next:d`, the same expression
over the `next:` fields. All backends evaluate it unchanged: numpy for replays and
falsification, z3 for proofs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from rulebook import ir
from rulebook.check.models import MODELS
from rulebook.errors import RuleNameError, did_you_mean
from rulebook.units import ACCELERATION, LENGTH

STEP_FIELDS = ("d", "v")  # the object fields a one-step model changes; the others are carried over


def check_expected_models(program: ir.Program) -> None:
    """Every model a lemma's `expect ... "MODEL"` names is one of the checker's (check/models.py): the
    language reads the names, the checker owns them."""
    for lemma in program.lemmas:
        for m in lemma.expect[1]:
            if m not in MODELS:
                raise RuleNameError(f"unknown model `{m}`{did_you_mean(m, MODELS)}", lemma.span)


def step_program(program: ir.Program) -> ir.Program:
    """The program over a step x_t -> x_{t+dt} (fields at `next:`), its lemmas' expected models checked."""
    check_expected_models(program)
    span = program.ego[0].span
    ego = tuple(program.ego) + tuple(replace(f, name=ir.NEXT + f.name) for f in program.ego)
    if not any(f.name == "travel" for f in program.ego):
        ego += (ir.FieldInfo("travel", ir.FloatT(LENGTH), span),)
    objects = list(program.objects)
    if not any(f.name == "acc" for f in objects):
        objects.append(ir.FieldInfo("acc", ir.FloatT(ACCELERATION), span))
    if not any(f.name == "travel" for f in objects):
        objects.append(ir.FieldInfo("travel", ir.FloatT(LENGTH), span))
    objects += [replace(f, name=ir.NEXT + f.name) for f in program.objects]
    objects.append(ir.FieldInfo(ir.NEXT + "valid", ir.BoolT(), program.ego[0].span))
    defs = tuple(program.defs) + tuple((ir.NEXT + n, ir.to_next(b)) for n, b in program.defs)
    return replace(program, ego=tuple(ego), objects=tuple(objects), defs=defs)


def free_vars(node: ir.Node) -> frozenset[str]:
    """The object variables a node reads that no aggregate inside it binds (iterative: shared subtrees
    of inlined per-object functions are computed once)."""
    memo: dict[int, frozenset[str]] = {}
    stack = [(node, False)]
    while stack:
        n, done = stack.pop()
        if id(n) in memo:
            continue
        kids = n.children()
        if not done and kids:
            stack.append((n, True))
            stack.extend((c, False) for c in kids if id(c) not in memo)
            continue
        out: frozenset[str] = frozenset().union(*(memo[id(c)] for c in kids)) if kids else frozenset()
        if isinstance(n, ir.ObjField):
            out = out | {n.var}
        elif isinstance(n, ir.Aggregate):
            out = out - {n.var}
        memo[id(n)] = out
    return memo[id(node)]


def _conjuncts(node: ir.Node) -> list[ir.Node]:
    if isinstance(node, ir.Binary) and node.op == "and":
        return _conjuncts(node.left) + _conjuncts(node.right)
    return [node]


def _outer(node: ir.Node, memo: dict[int, ir.Node]) -> ir.Node:
    """A node written inside `for o1` with o1 not free, moved out: o2 -> o1, o3 -> o2... (a variable's
    number is its aggregate's depth in the vectorized backends)."""
    if id(node) in memo:
        return memo[id(node)]
    out = ir.map_children(node, lambda child: _outer(child, memo))
    if isinstance(out, ir.ObjField | ir.Aggregate) and out.var.startswith("o") and out.var[1:].isdigit():
        out = replace(out, var=f"o{int(out.var[1:]) - 1}")
    memo[id(node)] = out
    return out


def _world_part(node: ir.Node | None) -> ir.Node | None:
    """The conjuncts of a `for` lemma's statement that do not speak of the member (None: none), moved
    out of the `for`."""
    if node is None:
        return None
    memo: dict[int, ir.Node] = {}
    kept = [_outer(c, memo) for c in _conjuncts(node) if "o1" not in free_vars(c)]
    if not kept:
        return None
    out = kept[0]
    for c in kept[1:]:
        out = ir.Binary(ir.BoolT(), "and", out, c)
    return out


def empty_case(lemma: ir.LemmaIR, lemmas: Mapping[str, ir.LemmaIR]) -> ir.LemmaIR | None:
    """A `for o in S` lemma on a world where S is empty, as a lemma without `for`; None when that case
    is vacuous. The conjuncts that do not speak of o are statements about the world: they must hold
    when S has no member too (audit 2026-12-15, finding 3). A lemma is checked there when its conclusion
    does not speak of o (its assumptions keep their conjuncts about the world); an invariant always
    (its rules must be 0 on an empty S; init and INV keep their conjuncts about the world)."""
    if lemma.for_var is None:
        return None
    t = ir.BoolT()
    if lemma.kind == "lemma" and lemma.show is not None and "o1" in free_vars(lemma.show):
        return None
    # the body must read the object (a constant one does not broadcast over objects in the numpy backend):
    # o.d == o.d, true of every world (its fields are finite; `rulebook check` needs object.d)
    gap = ir.ObjField(ir.FloatT(LENGTH), "o1", "d")
    nonempty = ir.Aggregate(t, "any", "o1", lemma.for_set or "", lemma.member, ir.Binary(t, "eq", gap, gap))
    assumptions = [(label, w) for label, a in lemma.assumptions if (w := _world_part(a)) is not None]
    assumptions.append((f"{lemma.for_set} is empty", ir.Unary(t, "not", nonempty)))
    true = ir.Const(t, True)
    # `member` stays: without `for` it names the set that is empty (LemmaEncoder.empty_sets)
    return replace(lemma, for_var=None, for_set=None, assumptions=tuple(assumptions),
                   show=_world_part(lemma.show) or true,
                   init=_world_part(lemma.init) or (true if lemma.init is not None else None),
                   cites=tuple(c for c in lemma.cites if lemmas[c].for_var is None),
                   cite_spans=())
