"""Every registered backend covers every IR node kind, op and aggregate, or refuses it by name
(autodidax-style: the IR's own lists against each backend's tables, then made-up kinds and ops).

The lists come from the IR (`ir.NODE_KINDS`, `ir.UNARY_OPS`, ...) and the backends from
`rulebook.backends.registry`: a node kind or an op added there, or a backend added to the registry,
is checked here without a change to this file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
import z3

import rulebook
from rulebook import ir
from rulebook.api import Rulebook
from rulebook.backends import registry
from rulebook.errors import BackendError
from rulebook.units import Dim

OPS = {"unary": ir.UNARY_OPS, "binary": ir.BINARY_OPS, "call": ir.CALL_OPS, "aggregate": ir.AGGREGATE_OPS}
BACKENDS = registry.names()
FLOAT = ir.FloatT(Dim())
BOOL = ir.BoolT()


def _subclasses(cls: type) -> set[type]:
    out = set()
    for sub in cls.__subclasses__():
        out |= {sub} | _subclasses(sub)
    return out


def test_node_kinds_lists_every_node_class_of_the_ir():
    """A node class added to ir.py but not to NODE_KINDS would escape every check below."""
    declared = {c for c in _subclasses(ir.Node) if c.__module__ == "rulebook.ir"}
    assert declared == set(ir.NODE_KINDS)


def test_the_registry_has_the_backends_the_api_and_cli_offer():
    assert set(registry.names("scorer")) == {"numpy", "torch", "reference", "fused"}
    assert {"sympy", "z3", "nonneg"} <= set(BACKENDS)
    assert registry.names("scorer") == rulebook.api.BACKENDS


@pytest.mark.parametrize("name", BACKENDS)
def test_every_visitor_has_a_method_per_node_kind_and_semantics(name):
    """One `<semantics>_<Node>` method per node kind in every visitor class of the backend."""
    coverage = registry.get(name).coverage()
    assert coverage.visitors, f"backend {name} declares no visitor class"
    for cls in coverage.visitors:
        prefixes = [None] if coverage.node_methods else cls.semantics
        for kind in ir.NODE_KINDS:
            for prefix in prefixes:
                method = coverage.node_methods(kind.__name__) if coverage.node_methods else f"{prefix}_{kind.__name__}"
                assert callable(getattr(cls, method, None)), f"{name}: {cls.__name__} has no {method}"


@pytest.mark.parametrize("name", BACKENDS)
def test_every_op_table_covers_the_irs_ops(name):
    """Each op table of each semantics holds exactly the IR's ops of its kind (no missing, no stale)."""
    coverage = registry.get(name).coverage()
    assert set(coverage.tables) == set(OPS), f"backend {name} declares tables for {set(coverage.tables)}"
    for kind, tables in coverage.tables.items():
        for table in tables:
            assert set(table) == set(OPS[kind]), f"{name}: a {kind} table covers {sorted(table)}"


def test_the_message_spelling_of_ir_covers_every_kind_and_binary_op():
    """z3_backend.text spells nodes in counterexamples and hazards: every kind and binary op by name."""
    from rulebook.backends import z3_backend

    assert set(z3_backend.TEXT) == set(ir.NODE_KINDS)
    assert set(z3_backend._TEXT_BINARY) == set(ir.BINARY_OPS)
    x = ir.EgoField(FLOAT, "v")
    assert z3_backend.text(ir.Binary(FLOAT, "div", x, ir.Const(FLOAT, 2.0))) == "(ego.v / 2)"


# ---------------------------------------------------------------- made-up kinds and ops, refused by name

SOURCE = """
param k "a gain" = 2.0 where k > 0
world {
  ego { v: float m/s }
  object { d: float m  near: bool }
}
rule r "a placeholder the tests replace" = max(0, ego.v) * k
controller c "a placeholder" = ego.v / 1 [s]
"""


@dataclass(frozen=True)
class Sign(ir.Node):
    """A node kind no backend knows (as `sign(x)` would be before its backends had a method)."""

    operand: ir.Node


def _program(body: ir.Node) -> ir.Program:
    program = rulebook.loads(SOURCE, verify=False, name="cover.rb").program
    return replace(program, rules=(replace(program.rules[0], body=body),),
                   controllers=(replace(program.controllers[0], body=body),))


def _ego_v() -> ir.Node:
    return ir.EgoField(FLOAT, "v")


def _aggregate(op: str, body: ir.Node) -> ir.Aggregate:
    return ir.Aggregate(FLOAT if op in ("sum", "min", "max", "count") else BOOL, op, "o1", "O", (), body)


MADE_UP = {
    "the node kind `Sign`": (lambda: Sign(FLOAT, _ego_v()), "Sign"),
    "the unary op `sign`": (lambda: ir.Unary(FLOAT, "sign", _ego_v()), "sign"),
    "the binary op `xor`": (lambda: ir.Binary(BOOL, "xor", ir.Const(BOOL, True), ir.Const(BOOL, False)), "xor"),
    "the function `log`": (lambda: ir.Call(FLOAT, "log", (_ego_v(),)), "log"),
    "the aggregate `median`": (lambda: _aggregate("median", ir.ObjField(FLOAT, "o1", "d")), "median"),
}


def _world(n: int = 2, m: int = 2) -> dict:
    return {"ego.v": np.ones(n), "obj.d": np.ones((n, m)), "obj.near": np.zeros((n, m), dtype=bool),
            "obj.valid": np.ones((n, m), dtype=bool)}


def _run(name: str, node: ir.Node) -> None:
    """The backend's own entry points on a program whose rule (and controller) is `node`."""
    wrapped = ir.Binary(FLOAT, "add", ir.Const(FLOAT, 1.0), node) if isinstance(node.ty, ir.FloatT) else \
        ir.Piecewise(FLOAT, ((node, ir.Const(FLOAT, 1.0)),), ir.Const(FLOAT, 0.0))
    program = _program(wrapped)
    body = program.rules[0].body
    backend = registry.get(name)
    if backend.role == "scorer":
        book = Rulebook(program)
        with pytest.raises(BackendError) as scored:
            book.score(_world(), backend=name)
        with pytest.raises(BackendError) as controlled:
            book.control(_world(), backend=name)
        assert str(scored.value) == str(controlled.value)
        raise scored.value
    if name == "sympy":
        from rulebook.backends import sympy_backend

        with pytest.raises(BackendError) as shown:
            sympy_backend.display(program, body)
        assert name in str(shown.value)
        sympy_backend.lambdify_rule(program, body, 2)
    elif name == "z3":
        from rulebook.backends import z3_backend

        with pytest.raises(BackendError) as defined:
            z3_backend.Z3Encoder(program, {"k": 2.0}, 2).defined(body)
        assert name in str(defined.value)
        z3_backend.Z3Encoder(program, {"k": 2.0}, 2).encode(body)
    elif name == "nonneg":
        from rulebook import nonneg

        with pytest.raises(BackendError) as searched:
            nonneg._search(program, program.rules[0])  # over concrete objects
        assert name in str(searched.value)
        nonneg._prove_any_objects(program, program.rules[0])  # through generic members
    else:
        pytest.fail(f"backend {name}: this test does not know how to run it; add it to _run")


@pytest.mark.parametrize("made_up", sorted(MADE_UP))
@pytest.mark.parametrize("name", BACKENDS)
def test_a_made_up_kind_or_op_is_refused_by_name(name, made_up):
    """A kind or op the backend has no rule for is a BackendError that names it and the backend, never
    a value computed by some default branch."""
    make, word = MADE_UP[made_up]
    if name == "fused":
        pytest.importorskip("numba")
    with pytest.raises(BackendError) as refused:
        _run(name, make())
    message = str(refused.value)
    assert word in message and name in message, message


def test_visitor_refuses_a_kind_without_a_method_and_names_it():
    class Half(ir.Visitor[float]):
        backend = "backend `half`"

        def visit_Const(self, node, env):
            return float(node.value)

    v = Half()
    assert v.visit(ir.Const(FLOAT, 2.0), {}) == 2.0
    with pytest.raises(BackendError, match=r"backend `half`: no rule for node kind `Param`"):
        v.visit(ir.Param(FLOAT, "k"), {})


def test_an_unknown_backend_is_refused_with_the_registered_names():
    book = rulebook.loads(SOURCE, verify=False)
    with pytest.raises(rulebook.RulebookError, match=r"unknown backend `nmupy` \(did you mean `numpy`\?\)"):
        book.score(_world(), backend="nmupy")
    with pytest.raises(rulebook.RulebookError, match=r"backend `sympy` is not a scorer"):
        book.score(_world(), backend="sympy")


# ---------------------------------------------------------------- the shared child mapping


def _one_of_each() -> list[ir.Node]:
    x, y = _ego_v(), ir.Const(FLOAT, 2.0)
    cond = ir.Binary(BOOL, "lt", x, y)
    return [y, ir.Param(FLOAT, "k"), x, ir.ObjField(FLOAT, "o1", "d"), ir.DefRef(FLOAT, "v_max"),
            ir.Unary(FLOAT, "neg", x), ir.Binary(FLOAT, "add", x, y), ir.Call(FLOAT, "clip", (x, y, x)),
            ir.Piecewise(FLOAT, ((cond, x), (cond, y)), y),
            ir.Aggregate(FLOAT, "sum", "o1", "O", (cond,), x, written_var="p", set_conds=1),
            ir.Temporal(BOOL, "once", (cond,), ir.Const(FLOAT, 0.0), y), ir.PrevValue(FLOAT, x, y, False),
            ir.WindowAggregate(FLOAT, "max", x, ir.Const(FLOAT, 0.0), y, False), ir.Robustness(FLOAT, cond)]


def test_one_of_each_kind_is_every_kind():
    assert {type(n) for n in _one_of_each()} == set(ir.NODE_KINDS)


@pytest.mark.parametrize("node", _one_of_each(), ids=lambda n: type(n).__name__)
def test_map_children_replaces_exactly_the_children(node):
    """map_children(f) puts f(c) where children() has c, in the same order, and keeps every other field
    (display-only ones too); the identity map returns the node itself."""
    assert ir.map_children(node, lambda c: c) is node
    marks: list[ir.Node] = []

    def mark(child: ir.Node) -> ir.Node:
        marks.append(ir.Const(FLOAT, float(100 + len(marks))))
        return marks[-1]

    mapped = ir.map_children(node, mark)
    assert len(marks) == len(node.children())
    assert all(a is b for a, b in zip(mapped.children(), marks))
    assert type(mapped) is type(node)
    if isinstance(node, ir.Aggregate):
        assert (mapped.written_var, mapped.set_conds, mapped.op, mapped.var) == ("p", 1, "sum", "o1")
    if not node.children():
        assert mapped is node


def test_a_new_node_kind_declares_its_children_by_its_fields_types():
    node = Sign(FLOAT, _ego_v())
    assert node.children() == (_ego_v(),)
    assert ir.map_children(node, lambda c: ir.Const(FLOAT, 0.0)) == Sign(FLOAT, ir.Const(FLOAT, 0.0))


# ---------------------------------------------------------------- temporal kinds in the proof backends
def _temporal_nodes() -> dict[str, ir.Node]:
    """One node per temporal kind and op, over ego.v (the cover program's world)."""
    x, zero, one = _ego_v(), ir.Const(FLOAT, 0.0), ir.Const(FLOAT, 1.0)
    cond = ir.Binary(BOOL, "gt", x, zero)
    out: dict[str, ir.Node] = {f"Temporal `{op}`": ir.Temporal(BOOL, op, (cond,) * (2 if op in ("since", "until")
                                                                                   else 1), zero,
                                                                zero if op in ("prev", "next") else one)
                               for op in ir.TEMPORAL_OPS}
    out["PrevValue (hold)"] = ir.PrevValue(FLOAT, x, zero, True)
    out["PrevValue (initial)"] = ir.PrevValue(FLOAT, x, one, False)
    out["WindowAggregate (past)"] = ir.WindowAggregate(FLOAT, "max", x, zero, one, False)
    out["WindowAggregate (future)"] = ir.WindowAggregate(FLOAT, "max", x, zero, one, True)
    out["Robustness"] = ir.Robustness(FLOAT, cond)
    return out


# What each proof backend encodes (issue 16): z3 has terms for prev over earlier states, and `rulebook
# check`'s encoder (dt fixed) for the past windows too; the nonneg proof adds every temporal condition as a
# fresh Boolean. Everything else is refused by name, with the reason.
PREV = {"Temporal `prev`", "PrevValue (hold)", "PrevValue (initial)"}
PROOF_COVERS = {
    "z3": PREV,
    "check": PREV | {"Temporal `once`", "Temporal `historically`", "Temporal `since`", "WindowAggregate (past)"},
    "nonneg": {"PrevValue (hold)", "PrevValue (initial)", *(f"Temporal `{op}`" for op in ir.TEMPORAL_OPS)},
}


@pytest.mark.parametrize("name", sorted(PROOF_COVERS))
@pytest.mark.parametrize("kind", sorted(_temporal_nodes()))
def test_proof_backends_cover_the_temporal_kinds_they_handle_and_refuse_the_rest_by_name(name, kind):
    from rulebook.backends import z3_backend, z3_real

    node = _temporal_nodes()[kind]
    program = _program(ir.Const(FLOAT, 0.0))
    if name == "z3":
        enc = z3_backend.Z3Encoder(program, {"k": 2.0}, 1)
        passes = [enc.encode, enc.defined]
        backend = "z3 backend"
    elif name == "check":  # the checker's encoder, over the step program, with the control period fixed
        from rulebook.check.engine import LemmaEncoder
        from rulebook.check.program import step_program

        enc = LemmaEncoder(step_program(program), {"k": 2.0, "dt": 0.1}, 1, generic=False)
        passes = [enc.encode, enc.defined]
        backend = "z3 backend"
    else:
        enc = z3_real.AbstractEncoder(program, {"k": 2.0}, 1)
        passes = [enc.encode, enc.hazard]
        backend = "nonneg proof"
    for semantics in passes:
        if kind in PROOF_COVERS[name]:
            assert isinstance(semantics(node), z3.ExprRef)
            continue
        with pytest.raises(BackendError) as refused:
            semantics(node)
        message = str(refused.value)
        word = f"`{node.op}`" if isinstance(node, ir.Temporal) else type(node).__name__
        assert message.startswith(f"{backend}: ") and word in message and "(" in message, message
