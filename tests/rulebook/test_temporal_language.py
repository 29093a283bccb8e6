"""Temporal operators in the language (docs/language.md "Time"): parse/type errors, the worked table
through rule files, every backend against the reference on random temporal programs over ragged
batches with objects followed by id, objects through time, untimed worlds, torch gradients, and the
backends that refuse temporal nodes doing so by name."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import rulebook
from rulebook import ir
from rulebook.api import Rulebook
from rulebook.errors import BackendError, RulebookError, WorldError
from tests.rulebook.programs import program_settings, rule_files
from tests.rulebook.worlds import params, worlds

SCHEMA = "world { ego { x: float m  v: float m/s } object { d: float m  fast: bool } }\n"


def book(body: str, extra: str = "") -> Rulebook:
    return rulebook.loads(SCHEMA + extra + body, verify=False)


def controller(expr: str, extra: str = "") -> Rulebook:
    return book(f"controller c = ({expr}) * 1 [m/s^2]\n", extra)


# ------------------------------------------------------------------------ static errors, with a caret
@pytest.mark.parametrize("text, error, words", [
    ("rule r = if eventually[0, inf](ego.x > 0 [m]) then 1 else 0", rulebook.RuleTypeError,
     "unbounded future"),
    ("rule r = if ego.x > 0 [m] until ego.x < 0 [m] then 1 else 0", rulebook.RuleTypeError,
     "`until` needs a bounded interval"),
    ("rule r = if once[0, 3](ego.x > 0 [m]) then 1 else 0", rulebook.UnitError, "must be a duration [s], got [1]"),
    ("rule r = if always[0, 3 [m]](ego.x > 0 [m]) then 1 else 0", rulebook.UnitError, "got [m]"),
    ("rule r = if once[2 [s], 1 [s]](ego.x > 0 [m]) then 1 else 0", rulebook.RuleTypeError, "is empty"),
    ("rule r = if once[0, ego.x / 1 [m/s]](ego.x > 0 [m]) then 1 else 0", rulebook.RuleTypeError,
     "not an expression of the state"),
    ("rule r = sum(if any(once[0, 1 [s]](o.d < p.d) for p in objects) then 1 else 0 for o in objects)",
     rulebook.RuleTypeError, "reads the objects `o`, `p`"),
    ("rule r = max(0, robustness(ego.x > 1 [m] and ego.v > 1 [m/s]))", rulebook.UnitError,
     "robustness(...) compares quantities with dimensions"),
    ("rule r = max(0, robustness(ego.x == 1 [m]))", rulebook.RuleTypeError, "`==` has no signed distance"),
    ("rule r = if next(ego.x) > 0 [m] then 1 else 0", rulebook.RuleTypeError, "needs a condition"),
    ("rule r = max(0, max(ego.x over past 1 [s]))", rulebook.RuleSyntaxError, "`over last` or `over next`"),
    ("rule r = max(0, prev(ego.x, 1 [s]))", rulebook.UnitError, "dimensions differ"),
    ("rule r = max(0, prev(ego.x, ego.x))", rulebook.RuleTypeError, "a number or a parameter"),
    ("rule r = if sometimes[0, 1 [s]](ego.x > 0 [m]) then 1 else 0", rulebook.RuleNameError,
     "not a temporal operator"),
    ("rule r = if prev(ego.x > 0 [m], 1) then 1 else 0", rulebook.RuleTypeError, "takes no initial value"),
    ("rule r = if (ego.x > 0 [m]) since[0, 1 [s]] (ego.x < 0 [m]) until[0, 1 [s]] (ego.x > 1 [m]) then 1 else 0",
     rulebook.RuleSyntaxError, "unexpected `until`"),
])
def test_temporal_static_errors_point_at_the_text(text, error, words, tmp_path):
    path = tmp_path / "bad.rb"
    path.write_text(SCHEMA + text + "\n")
    with pytest.raises(error) as caught:
        rulebook.load(path, verify=False)
    message = str(caught.value)
    assert words in message
    assert f"{path}:2:" in message and "\n    ^" not in message and "^" in message.splitlines()[-1]


# --------------------------------------------------------------- the worked table, through rule files
X = [1.0, 2.0, 0.0, -1.0, 3.0]  # docs/temporal.md's table: one episode, dt = 1 s
WORKED = [  # (expression over x = ego.x / 1 [m], robustness at i = 0..4)
    ("robustness(x > 0)", [1, 2, 0, -1, 3]),
    ("robustness(prev(x > 0))", [np.inf, 1, 2, 0, -1]),
    ("robustness(next(x > 0))", [2, 0, -1, 3, np.inf]),
    ("robustness(once[1 [s], 2 [s]](x > 0))", [-np.inf, 1, 2, 2, 0]),
    ("robustness(historically[0, 1 [s]](x > 0))", [1, 1, 0, -1, -1]),
    ("robustness((x > 0) since[1 [s], 3 [s]] (x < 0))", [-np.inf, -1, -1, -1, 1]),
    ("robustness(eventually[1 [s], 2 [s]](x > 0))", [2, 0, 3, 3, -np.inf]),
    ("robustness(always[0, 2 [s]](x > 0))", [0, -1, -1, -1, 3]),
    ("robustness((x > 0) until[0, 2 [s]] (x < 0))", [0, 0, 0, 1, -3]),
    ("robustness(prev(x) < x)", [0, 1, -2, -1, 4]),
    ("robustness(prev(x, 0) < x)", [1, 1, -2, -1, 4]),
    ("robustness(sum(x over last [0, 1 [s]]) > 0)", [1, 3, 2, -1, 2]),
    ("robustness(max(x over next 2 [s]) > 0)", [2, 2, 3, 3, 3]),
    ("sum(x over last 1 [s])", [1, 3, 2, -1, 2]),
    ("min(x over next [1 [s], 2 [s]])", [0, -1, -1, 3, np.inf]),
    ("prev(x)", [1, 1, 2, 0, -1]),
]


def _worked_world(n_objects: int = 0) -> dict:
    n = len(X)
    return {"ego.x": np.array(X), "ego.v": np.zeros(n), "obj.d": np.zeros((n, n_objects)),
            "obj.fast": np.zeros((n, n_objects), bool), "obj.valid": np.ones((n, n_objects), bool),
            "time.t": np.arange(n, dtype=float)}


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
@pytest.mark.parametrize("expr, expected", WORKED, ids=[w[0] for w in WORKED])
def test_worked_table_through_the_language(expr, expected, backend):
    b = controller(re.sub(r"\bx\b", "(ego.x / 1 [m])", expr))
    got = np.asarray(b.control(_worked_world(), "c", backend=backend))
    np.testing.assert_array_equal(got, np.array(expected, dtype=float))


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
def test_conditions_use_the_exact_boolean_semantics(backend):
    """x < 0 and x <= 0 have the same robustness (0 at x = 0) but different truth: a rule sees the truth."""
    b = book("rule strict = if once[0, 1 [s]](ego.x < 0 [m]) then 1 else 0\n"
             "rule weak = if once[0, 1 [s]](ego.x <= 0 [m]) then 1 else 0\n")
    got = np.asarray(b.score(_worked_world(), backend=backend))
    np.testing.assert_array_equal(got[:, 0], [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(got[:, 1], [0, 0, 1, 1, 1])


# ----------------------------------------------------------------------------- worlds with time axes
@st.composite
def timed_worlds(draw, program: ir.Program, max_states: int = 9, max_objects: int = 3):
    """A random world (tests/rulebook/worlds.py) made a ragged batch sampled every 0.5 s, with object
    ids that move between slots and come and go."""
    world = draw(worlds(program, max_states=max_states, max_objects=max_objects))
    n, m = world["obj.valid"].shape
    cuts = sorted(draw(st.sets(st.integers(1, max(n - 1, 1)), max_size=3)) if n > 1 else [])
    episode = np.zeros(n, dtype=np.int64)
    for c in cuts:
        episode[c:] += 1
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    position = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    world["time.t"] = 100.0 * episode + 0.5 * position  # episodes may start anywhere
    world["time.episode"] = episode * 3 + 1  # ids need not be 0..E-1
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    world["obj.id"] = np.array([rng.permutation(m + 2)[:m] for _ in range(n)], dtype=np.int64).reshape(n, m)
    return world


TOL = dict(rtol=1e-9, atol=1e-9)


def _array(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=float)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_array_backends_equal_the_reference_on_random_temporal_programs(backend):
    """Random programs with temporal operators (programs.py, temporal=True) over random ragged batches
    with shuffled object ids: scores, their errors, and controllers equal the oracle's; chunked too."""

    @program_settings(0.15 if backend == "numpy" else 0.05)
    @given(data=st.data())
    def check(data):
        text = data.draw(rule_files(temporal=True), label="program")
        program = rulebook.loads(text, verify=False, name="random.rb").program
        b = Rulebook(program, data.draw(params(program), label="params"))
        world = data.draw(timed_worlds(program), label="world")
        chunk = data.draw(st.sampled_from([1 << 14, 1, 4]), label="chunk")
        try:
            expected = b.score(world, backend="reference")
        except (rulebook.EvaluationError, WorldError) as e:
            with pytest.raises(type(e)):
                b.score(world, backend=backend, chunk_size=chunk)
        else:
            np.testing.assert_allclose(_array(b.score(world, backend=backend, chunk_size=chunk)), expected, **TOL)
        for name in b.controller_names:
            try:
                want = b.control(world, name, backend="reference")
            except WorldError as e:
                with pytest.raises(type(e)):
                    b.control(world, name, backend=backend, chunk_size=chunk)
                continue
            np.testing.assert_allclose(_array(b.control(world, name, backend=backend, chunk_size=chunk)), want,
                                       equal_nan=True, **TOL)

    check()


# --------------------------------------------------------------------------------- objects through time
CUT_IN = ("rule fresh over sum = sum(if once[0, 1 [s]](o.d < 5 [m]) and o.d > 5 [m] then 1 else 0 "
          "for o in objects)\n")


def _cut_in_world(shuffle: bool) -> dict:
    """Car 7 at 4 m at t = 0 s then 6 m; car 9 always at 8 m; car 3 appears at t = 1 s at 4 m."""
    d = {7: [4, 6, 6, 6, 6], 9: [8, 8, 8, 8, 8], 3: [None, 4, 6, 6, 6]}
    n, m = 5, 3
    ids, dist, valid = np.zeros((n, m), np.int64), np.zeros((n, m)), np.zeros((n, m), bool)
    rng = np.random.default_rng(1)
    for i in range(n):
        present = [k for k in d if d[k][i] is not None]
        order = rng.permutation(m) if shuffle else np.arange(m)
        for slot, k in zip(order, present):
            ids[i, slot], dist[i, slot], valid[i, slot] = k, d[k][i], True
    return {"ego.x": np.zeros(n), "ego.v": np.zeros(n), "obj.d": dist, "obj.fast": np.zeros((n, m), bool),
            "obj.valid": valid, "obj.id": ids, "time.t": np.arange(n) * 0.5}


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
@pytest.mark.parametrize("shuffle", [False, True])
def test_a_temporal_operator_follows_the_object_by_id(backend, shuffle):
    b = book(CUT_IN)
    got = _array(b.score(_cut_in_world(shuffle), backend=backend))[:, 0]
    # car 7 was under 5 m within the last second at t = 0.5, 1.0 s; car 3 at t = 1.5, 2.0 s (appeared at 1.0 s)
    np.testing.assert_array_equal(got, [0, 1, 2, 1, 0])


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
def test_a_temporal_operator_over_objects_needs_obj_id(backend):
    world = _cut_in_world(False)
    del world["obj.id"]
    with pytest.raises(WorldError, match="needs `obj.id`"):
        book(CUT_IN).score(world, backend=backend)


def test_a_temporal_operator_of_ego_fields_alone_needs_no_ids():
    world = _cut_in_world(False)
    del world["obj.id"]
    b = book("rule r = if once[0, 1 [s]](ego.x > 0 [m]) then 1 else 0\n"
             "rule s = sum(if o.d > 5 [m] then 1 else 0 for o in objects)\n")
    np.testing.assert_array_equal(b.score(world), b.score(world, backend="reference"))


@pytest.mark.parametrize("field, value, words", [
    ("time.t", np.array([0, 0.5, 0.5, 1.0, 1.5]), "duplicate time stamp at row 2"),
    ("time.t", np.array([0, 0.5, 1.5, 2.0, 2.5]), "non-uniform step at row 2"),
    ("time.t", np.array([0, 0.5, 0.25, 1.0, 1.5]), "`time.t` is not sorted: row 2"),
    ("time.episode", np.array([0, 0, 1, 0, 1]), "`time.episode` is not sorted: row 3"),
    ("time.tt", np.zeros(5), "not a time field"),
    ("obj.id", np.zeros((5, 3)), "`obj.id` must hold ints"),
    ("obj.id", np.zeros((5, 2), np.int64), "`obj.id` must have shape"),
])
def test_bad_time_axes_are_errors_naming_the_field(field, value, words):
    world = _cut_in_world(False)
    world[field] = value
    with pytest.raises(WorldError) as caught:
        book(CUT_IN).score(world)
    assert words in str(caught.value)


def test_an_untimed_world_is_one_state_realizations():
    """Today's worlds: prev sees no previous state (hold / weak), a [0, 0] window is the state, and a
    real duration is refused naming `time.t`."""
    world = {"ego.x": np.array([1.0, -1.0, 2.0]), "ego.v": np.zeros(3), "obj.d": np.zeros((3, 0)),
             "obj.fast": np.zeros((3, 0), bool), "obj.valid": np.zeros((3, 0), bool)}
    b = controller("prev(ego.x / 1 [m]) + (if prev(ego.x < 0 [m]) then 10 else 0)")
    for backend in ("reference", "numpy", "torch"):
        np.testing.assert_array_equal(_array(b.control(world, "c", backend=backend)), [11, 9, 12])
        with pytest.raises(WorldError, match="time.t"):
            controller("max(ego.x / 1 [m] over last 1 [s])").control(world, "c", backend=backend)


def test_rules_aggregate_per_episode():
    world = _cut_in_world(False)
    world["time.episode"] = np.array([0, 0, 0, 1, 1])
    world["time.t"] = np.array([0, 0.5, 1.0, 0, 0.5])
    b = book(CUT_IN + "rule worst over max = sum(if o.d > 5 [m] then 1 else 0 for o in objects)\n")
    totals = b.episode_totals(world)
    assert totals.shape == (2, 2)
    scores = b.score(world)
    np.testing.assert_array_equal(totals[:, 0], [scores[:3, 0].sum(), scores[3:, 0].sum()])
    np.testing.assert_array_equal(totals[:, 1], [scores[:3, 1].max(), scores[3:, 1].max()])
    with pytest.raises(RulebookError, match="episode_totals"):
        b.total(world)


def test_torch_robustness_is_differentiable():
    b = controller("robustness(always[0, 1 [s]](ego.x < 2.5 [m])) / 1 [m]")
    x = torch.tensor(X, dtype=torch.float64, requires_grad=True)
    world = {k: torch.as_tensor(v) for k, v in _worked_world().items()}
    world["ego.x"] = x
    out = b.control(world, "c", backend="torch")
    out[0].backward()  # rho at 0 = min(2.5 - x0, 2.5 - x1) = 2.5 - x1 (x1 = 2): d/dx1 = -1
    assert x.grad is not None
    np.testing.assert_array_equal(x.grad.numpy(), [0, -1, 0, 0, 0])


# ---------------------------------------------------------------------------- refused by name elsewhere
TEMPORAL_SOURCES = {
    "Temporal": "if once[0, 1 [s]](ego.x > 0 [m]) then 1 else 0",
    "PrevValue": "max(0, prev(ego.x / 1 [m]))",
    "WindowAggregate": "max(0, max(ego.x / 1 [m] over last 1 [s]))",
    "Robustness": "max(0, robustness(ego.x > 0 [m]))",
}


def test_every_temporal_kind_is_listed():
    assert set(TEMPORAL_SOURCES) == {k.__name__ for k in ir.TEMPORAL_KINDS}
    assert all(k in ir.NODE_KINDS for k in ir.TEMPORAL_KINDS)


@pytest.mark.parametrize("kind", sorted(TEMPORAL_SOURCES))
def test_backends_without_time_refuse_temporal_nodes_by_name(kind):
    from rulebook.backends import sympy_backend, z3_backend

    program = book(f"rule r unproved = {TEMPORAL_SOURCES[kind]}\n").program
    body = program.rules[0].body
    node = next(n for n in ir.walk(body) if type(n).__name__ == kind)
    if kind != "PrevValue":  # z3 encodes prev(x) over an earlier state (tests/rulebook/test_check_temporal.py)
        with pytest.raises(BackendError, match=kind if kind != "Temporal" else "temporal op `once`"):
            z3_backend.Z3Encoder(program, {p.name: p.default for p in program.params}, 1).encode(node, {})
    with pytest.raises(BackendError, match=kind if kind != "Temporal" else "temporal op `once`"):
        sympy_backend.SympyTranslator(program, {}, 1).translate(node)
    # the display form shows it, and refuses to evaluate it on one state
    shown = sympy_backend.display(program, body)
    from rulebook.backends.reference import State

    with pytest.raises(BackendError, match="temporal operator reads other states"):
        sympy_backend.evaluate_display(program, shown, {}, State({"x": 1.0, "v": 0.0}, []))


def test_fused_refuses_temporal_nodes_by_name():
    pytest.importorskip("numba")
    b = book(f"rule r unproved = {TEMPORAL_SOURCES['Temporal']}\n")
    with pytest.raises(BackendError, match="`Temporal`"):
        b.score(_worked_world(), backend="fused")


@pytest.mark.parametrize("kind, latex", [
    ("Temporal", r"\mathbf{O}_{[0, 1\,\mathrm{s}]}"),
    ("WindowAggregate", r"\max^{\mathrm{last}}_{[0, 1\,\mathrm{s}]}"),
    ("Robustness", r"\rho\left("),
    ("PrevValue", r"\mathrm{prev}\left("),
])
def test_latex_of_temporal_nodes(kind, latex):
    from matplotlib.mathtext import MathTextParser

    from rulebook.backends import sympy_backend

    program = book(f"rule r unproved = {TEMPORAL_SOURCES[kind]}\n").program
    text = sympy_backend.latex(program, program.rules[0].body)
    assert latex in text
    MathTextParser("agg").parse(f"${text}$")


def test_nonneg_proves_rules_with_temporal_conditions_and_names_what_it_cannot():
    from rulebook.nonneg import prove_nonnegative

    program = book("rule a = if once[0, 1 [s]](ego.x > 0 [m]) then 1 else 0\n"
                   "rule b unproved = max(0, max(ego.x / 1 [m] over last 1 [s]))\n"
                   "rule c unproved = if once[0, 1 [s]](ego.x > 0 [m]) then -1 else 0\n").program
    results = {r.rule: r for r in prove_nonnegative(program)}
    assert results["a"].status == "proved"
    assert results["b"].status == "unknown" and "WindowAggregate" in results["b"].detail
    assert results["c"].status == "counterexample"
