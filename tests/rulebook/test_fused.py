"""The fused (numba) backend equals the reference interpreter: shipped rule files on random worlds and
parameters, a table of edge cases (infinities, empty sets, NaN rules), and what it must refuse."""

from __future__ import annotations

import math
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rulebook
from rulebook import ir
from rulebook.api import Rulebook
from rulebook.backends import fused
from rulebook.errors import BackendError, EvaluationError, RulebookError, WorldError
from rulebook.world import validate_world
from tests.profiles import examples
from tests.rulebook.worlds import params, worlds

pytest.importorskip("numba")  # the extra `rulebook-av[fast]`; CI installs it (Makefile)

# fused scores one state at a time: a file with temporal operators (rules/examples/interstate.rb) is refused
# by name (tests/rulebook/test_temporal_language.py::test_fused_refuses_temporal_nodes_by_name)
RULE_FILES = [f for f in sorted(str(p) for p in Path("rules").rglob("*.rb"))
              if not any(ir.is_temporal(r.body) for r in rulebook.load(f, verify=False).program.rules)]
BOOKS = {f: rulebook.load(f, verify=False) for f in RULE_FILES}  # one compilation per file, shared below
TOL = dict(rtol=1e-9, atol=1e-9, equal_nan=True)


def _agree(book: Rulebook, world, threads: int) -> None:
    try:
        expected = book.score(world, backend="reference")
    except EvaluationError:
        with pytest.raises(EvaluationError):
            book.score(world, backend="fused", threads=threads)
        return
    np.testing.assert_allclose(book.score(world, backend="fused", threads=threads), expected, **TOL)
    for name in book.controller_names:
        np.testing.assert_allclose(book.control(world, name, backend="fused"),
                                   book.control(world, name, backend="reference"), **TOL)


@pytest.mark.parametrize("path", RULE_FILES)
def test_fused_equals_reference_on_shipped_files(path):
    """Per-state scores and controller commands equal the oracle's (serial kernel), any parameters."""
    base = BOOKS[path]

    @settings(max_examples=examples(1.5 if path.endswith("paper.rb") else 0.6), deadline=None)
    @given(data=st.data())
    def check(data):
        book = base.with_params(data.draw(params(base.program)))
        _agree(book, data.draw(worlds(base.program, max_states=6, max_objects=4)), threads=1)

    check()


@pytest.mark.parametrize("slots", [6, fused.MAX_UNROLLED_SLOTS + 1])  # the unrolled kernel, the compacted one
@pytest.mark.parametrize("path", RULE_FILES)
def test_parallel_kernel_equals_serial_bit_for_bit(path, slots):
    """Splitting states over threads changes nothing: each state's loop is the same code."""
    import numba

    book = BOOKS[path]
    rng = np.random.default_rng(1)
    world = _random_world(book.program, 5000, slots, rng)
    serial = book.score(world, backend="fused", threads=1)
    parallel = book.score(world, backend="fused", threads=min(2, numba.config.NUMBA_NUM_THREADS))
    assert serial.tobytes() == parallel.tobytes()
    np.testing.assert_allclose(serial, book.score(world, backend="numpy"), rtol=1e-12, atol=1e-12)


def _random_world(program: ir.Program, n: int, m: int, rng) -> dict:
    world = {}
    for prefix, fields, shape in (("ego", program.ego, (n,)), ("obj", program.objects, (n, m))):
        for f in fields:
            if isinstance(f.ty, ir.BoolT):
                world[f"{prefix}.{f.name}"] = rng.random(shape) < 0.5
            elif isinstance(f.ty, ir.EnumT):
                world[f"{prefix}.{f.name}"] = rng.integers(0, len(f.ty.members), shape)
            else:
                world[f"{prefix}.{f.name}"] = rng.uniform(-5, 40, shape)
    world["obj.valid"] = rng.random((n, m)) < 0.7
    return world


# ---------------------------------------------------------------- the unrolled kernel and the compacted one


def _both_kernels(book: Rulebook, world, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(unrolled, compacted) scores of a validated world: the same program compiled both ways."""
    unrolled = fused.FusedProgram(book.program)
    compacted = fused.FusedProgram(book.program, unroll=False)
    return tuple(ev.evaluate([*ev.rules, *ev.controllers.values()], world, book.params, threads=threads)
                 for ev in (unrolled, compacted))  # type: ignore[return-value]


def _same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Equal values, NaN where NaN, and the same sign of every zero."""
    np.testing.assert_array_equal(a, b)
    assert np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("path", RULE_FILES)
def test_unrolled_kernel_equals_compacted_bit_for_bit_on_shipped_files(path):
    """The unrolled kernel (every loop over the m slots written out, states vectorized) computes the same
    operations in the same order per state as the compacted one: the same bits, NaN and -0.0 included."""
    book = BOOKS[path]
    world = validate_world(book.program, _random_world(book.program, 3000, 8, np.random.default_rng(4)))
    _same_bits(*_both_kernels(book, world))


def test_unrolled_kernel_equals_compacted_bit_for_bit_on_random_programs():
    from tests.rulebook.programs import program_settings, rule_files

    @program_settings(0.01)
    @given(data=st.data())
    def check(data):
        program = rulebook.loads(data.draw(rule_files(), label="program"), verify=False, name="random.rb").program
        book = Rulebook(program, data.draw(params(program), label="params"))
        world = data.draw(worlds(program, max_states=5, max_objects=4), label="world")
        try:
            world = validate_world(program, world)
        except RulebookError:
            return  # a world the scorers refuse: no kernel runs
        _same_bits(*_both_kernels(book, world))

    check()


def test_which_worlds_get_the_unrolled_kernel():
    """1 to MAX_UNROLLED_SLOTS slots and no aggregate nested in another's body; otherwise compacted."""
    ev = BOOKS["rules/paper.rb"]._fused
    assert [fused.unrollable(ev.rules, ev.defs, m) for m in (0, 1, 8, fused.MAX_UNROLLED_SLOTS,
                                                             fused.MAX_UNROLLED_SLOTS + 1)] == [
        False, True, True, True, False]
    nested = rulebook.loads("world { ego { x: float 1 } object { d: float 1 } }\n"
                            "rule r = sum(count(p.d < o.d for p in objects) for o in objects)\n", verify=False)
    nev = fused.FusedProgram(nested.program)
    assert not fused.unrollable(nev.rules, nev.defs, 3)
    world = _random_world(nested.program, 40, 3, np.random.default_rng(0))
    np.testing.assert_allclose(nested.score(world, backend="fused"), nested.score(world, backend="reference"), **TOL)


def test_the_unrolled_paper_kernel_is_vectorized_with_one_sqrt_per_slot(tmp_path):
    """Why the unrolled kernel exists: LLVM vectorizes its loop over states (vector types in the optimized
    IR of the serial kernel). `if o.vehicle then sqrt(a) else sqrt(b)` is compiled as one sqrt of the
    selected argument, and O's membership is tested once per slot."""
    book = BOOKS["rules/paper.rb"]
    ev = fused.FusedProgram(book.program, cache_dir=tmp_path)  # compiled here: numba cannot inspect cached code
    world = _random_world(book.program, 64, 8, np.random.default_rng(0))
    ev.evaluate(ev.rules, validate_world(book.program, world), book.params, threads=1)
    kernel = ev.kernel(ev.rules, parallel=False, slots=8)
    assert "x double>" in kernel.inspect_llvm(kernel.signatures[0])
    serial = ev.source(ev.rules, 8).text.split("def kernel_serial")[1].split("def kernel_parallel")[0]
    assert serial.count("_sqrt(") == 8 and "range(m)" not in serial
    assert all(serial.count(f"f_obj_in_path[i].w0) >> np.uint64({8 * j}))") == 1 for j in range(8))


@pytest.mark.parametrize("m", range(1, fused.MAX_UNROLLED_SLOTS + 1))
def test_boolean_slots_read_as_words_are_the_slots(m):
    """The unrolled kernel reads a row of m booleans as words of 8/4/2/1 bytes: each slot's byte, decoded
    as the kernel does, is that slot, and the view shares the array's memory."""
    x = np.random.default_rng(m).random((50, m)) < 0.5
    words = fused.bool_words(x)
    assert words.shape == (50,) and np.shares_memory(words, x)
    for j in range(m):
        word, byte = fused.bool_slot(m, j)
        assert np.array_equal((words[f"w{word}"].astype(np.uint64) >> np.uint64(8 * byte)) & np.uint64(255) != 0,
                              x[:, j])


# ---------------------------------------------------------------- edge cases, as a table

SCHEMA = """
param k = 2
world {
  ego { x: float 1  flag: bool }
  object { d: float 1  kind: enum(car, walker)  near: bool }
}
set C = objects where o.kind == "car"
"""

# (rule body, ego.x, [(d, kind, near, valid), ...], expected score, or "nan")
EDGE_CASES = [
    ("min(o.d for o in objects)", 1.0, [], math.inf),  # empty min is +inf
    ("-max(o.d for o in objects)", 1.0, [], math.inf),  # empty max is -inf
    ("sum(o.d for o in objects)", 1.0, [(5.0, 0, True, False)], 0.0),  # padded slots are not members
    ("count(C)", 1.0, [(1.0, 0, True, True), (2.0, 1, True, True), (3.0, 0, False, True)], 2.0),
    ("if all(o.d > 100 for o in C) then 1 else 0", 1.0, [], 1.0),  # all over an empty set is true
    ("if any(o.near for o in C) then 1 else 0", 1.0, [], 0.0),
    ("if empty(C) then 1 else 0", 1.0, [(1.0, 1, True, True)], 1.0),
    ("1 / ego.x", 0.0, [], math.inf),  # IEEE division
    ("-1 / ego.x", 0.0, [], -math.inf),
    ("ego.x / ego.x", 0.0, [], "nan"),  # 0/0 in a taken branch: the rule is NaN
    ("if ego.x > 0 then ego.x / ego.x else 3", 0.0, [], 3.0),  # ... in an untaken branch: no harm
    ("sqrt(ego.x)", -4.0, [], 0.0),  # sqrt of a negative is 0
    ("ego.x ^ (0 - 1)", 0.0, [], math.inf),  # IEEE pow: 0 ^ -1 = +inf (math.pow raises)
    ("ego.x ^ (0 - 2)", 0.0, [], math.inf),
    ("ego.x ^ 0.5", -4.0, [], "nan"),
    ("ego.x ^ 2", -3.0, [], 9.0),
    ("min(1 / ego.x, 2)", 0.0, [], 2.0),
    ("max(0, 0 / ego.x)", 0.0, [], "nan"),  # min/max of NaN is NaN
    ("clip(ego.x, 0, inf)", 7.0, [], 7.0),
    ("sum(1 / o.d for o in objects)", 1.0, [(0.0, 0, True, True), (0.0, 0, True, True)], math.inf),
    ("sum(o.d / o.d for o in objects)", 1.0, [(0.0, 0, True, True)], "nan"),
    ("min(o.d / o.d for o in objects)", 1.0, [(1.0, 0, True, True), (0.0, 0, True, True)], "nan"),
    ("sum(sum(abs(p.d - o.d) for p in objects) for o in C)", 1.0,
     [(1.0, 0, True, True), (4.0, 1, True, True), (9.0, 0, True, False)], 3.0),  # nested: |1-1| + |4-1|
    ("sum(o.d for o in C if o.near and o.d > k)", 1.0,
     [(3.0, 0, True, True), (1.0, 0, True, True), (5.0, 0, False, True), (7.0, 1, True, True)], 3.0),
    ("if ego.flag or ego.x > 1 then 1 elif ego.x > 0 then 2 else 3", 0.5, [], 2.0),
]


def _edge_world(x: float, objects: list) -> dict:
    m = len(objects)
    return {
        "ego.x": np.array([x]), "ego.flag": np.array([False]),
        "obj.d": np.array([[o[0] for o in objects]], dtype=float).reshape(1, m),
        "obj.kind": np.array([[o[1] for o in objects]], dtype=np.int64).reshape(1, m),
        "obj.near": np.array([[o[2] for o in objects]], dtype=bool).reshape(1, m),
        "obj.valid": np.array([[o[3] for o in objects]], dtype=bool).reshape(1, m),
    }


@pytest.fixture(scope="module")
def edge_book() -> Rulebook:
    text = SCHEMA + "".join(f"rule r{i} = {body}\n" for i, (body, *_rest) in enumerate(EDGE_CASES))
    return rulebook.loads(text, verify=False)


@pytest.mark.parametrize("case", range(len(EDGE_CASES)), ids=[c[0] for c in EDGE_CASES])
def test_edge_semantics_equal_reference(edge_book, case):
    """Each edge case scores what the table says, in the fused backend and in the reference alike."""
    body, x, objects, expected = EDGE_CASES[case]
    world = _edge_world(x, objects)
    ev = edge_book._fused
    got = ev.evaluate(ev.rules, world, edge_book.params, threads=1)[0, case]
    ref = edge_book._reference.rule_scores(
        rulebook.backends.reference.states_from_world(world, edge_book.program)[0])[case]
    if expected == "nan":
        assert math.isnan(got) and math.isnan(ref)
    else:
        assert got == expected == ref


def test_a_nan_rule_is_an_error_naming_the_rule_and_state():
    book = rulebook.loads(SCHEMA + "rule fine = abs(ego.x)\nrule bad = ego.x / ego.x\n", verify=False)
    world = _edge_world(0.0, [])
    with pytest.raises(EvaluationError, match=r"rule `bad` is NaN at state 0"):
        book.score(world, backend="fused")


# ---------------------------------------------------------------- refusals, threads, cache


def test_an_unknown_operator_is_refused_by_name():
    program = BOOKS["rules/paper.rb"].program
    bad = ir.Binary(ir.FloatT(None), "xor", ir.Const(ir.FloatT(None), 1.0), ir.Const(ir.FloatT(None), 2.0))
    with pytest.raises(BackendError, match="cannot compile the operator `xor`"):
        fused.generate(program, [bad])
    bad_agg = ir.Aggregate(ir.FloatT(None), "median", "o1", "objects", (), ir.Const(ir.FloatT(None), 1.0))
    with pytest.raises(BackendError, match="cannot compile the aggregate `median`"):
        fused.generate(program, [bad_agg])


def test_lemma_only_fields_are_refused_by_name():
    program = BOOKS["rules/paper.rb"].program
    nxt = ir.EgoField(ir.FloatT(None), ir.NEXT + "v")
    with pytest.raises(BackendError, match="lemma-only"):
        fused.generate(program, [nxt])


def test_missing_numba_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # `import numba` now raises ImportError
    book = rulebook.load("rules/paper.rb", verify=False)
    with pytest.raises(BackendError, match=r"rulebook-av\[fast\]"):
        book.score(_random_world(book.program, 3, 2, np.random.default_rng(0)), backend="fused")
    assert book.score(_random_world(book.program, 3, 2, np.random.default_rng(0))).shape == (3, 4)


@pytest.mark.parametrize("threads", [0, -1, 1000, 1.5, True])
def test_bad_thread_counts_are_refused(threads):
    book = BOOKS["rules/paper.rb"]
    with pytest.raises(RulebookError, match="threads must be an integer"):
        book.score(_random_world(book.program, 3, 2, np.random.default_rng(0)), backend="fused", threads=threads)


def test_compiled_kernels_are_owned_by_the_book_and_shared_with_param_copies():
    book = rulebook.load("rules/paper.rb", verify=False)
    world = _random_world(book.program, 50, 3, np.random.default_rng(0))
    first = book.score(world, backend="fused", threads=1)
    kernels = dict(book._fused._kernels)
    assert len(kernels) == 1
    book.score(world, backend="fused", threads=1)
    assert book._fused._kernels == kernels  # no recompilation
    other = book.with_params({"a_brake": 2.0})
    assert other._fused is book._fused
    changed = other.score(world, backend="fused", threads=1)
    np.testing.assert_allclose(changed, other.score(world, backend="reference"), **TOL)
    assert not np.array_equal(changed, first)  # the parameter reached the kernel
    assert rulebook.load("rules/paper.rb", verify=False)._fused is not book._fused


@pytest.mark.parametrize("m", [fused.MAX_UNROLLED_SLOTS, 32])  # the unrolled kernel, the compacted one
def test_no_temporaries_of_size_n_by_m(m):
    """The kernel allocates nothing per object: peak traced memory (the (N, K) output and its NaN check)
    is far below one N x M array; the compacted kernel's only allocations are its slot lists."""
    book = BOOKS["rules/paper.rb"]
    n = 100_000
    world = _random_world(book.program, n, m, np.random.default_rng(0))
    book.score({k: v[:10] for k, v in world.items()}, backend="fused", threads=1)  # compile first
    tracemalloc.start()
    out = book.score(world, backend="fused", threads=1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert out.shape == (n, 4)
    assert peak < out.nbytes + 0.05 * n * m * 8, f"peak {peak / 2**20:.1f} MiB"  # the output, not one N x M array
    slots = m if fused.unrollable(book._fused.rules, book._fused.defs, m) else None
    assert (slots is None) == (m > fused.MAX_UNROLLED_SLOTS)
    kernel = book._fused.source(book._fused.rules, slots).text
    allocations = [line.strip() for line in kernel.splitlines() if "np." in line and "np.uint64" not in line]
    if slots is None:
        assert allocations and all(a.endswith("= np.empty(m, np.int64)") for a in allocations), allocations
    else:
        assert not allocations, allocations


def test_an_empty_world_and_no_objects():
    book = BOOKS["rules/paper.rb"]
    rng = np.random.default_rng(0)
    for n, m in ((0, 4), (5, 0), (0, 0)):
        world = _random_world(book.program, n, m, rng)
        np.testing.assert_array_equal(book.score(world, backend="fused"), book.score(world, backend="reference"))


def test_tables_cover_every_op():
    assert set(fused.UNARY) == set(ir.UNARY_OPS)
    assert set(fused.BINARY) == set(ir.BINARY_OPS)
    assert set(fused.CALL) == set(ir.CALL_OPS)
    assert set(fused.AGGREGATE) == set(ir.AGGREGATE_OPS)


def test_the_paper_rules_are_one_pass_over_the_objects():
    """r1-r4, v_max, a_target, empty(O) and all(far(o)) share one loop over the slots and one
    membership test for O (the kernel is fused, not one loop per aggregate)."""
    ev = BOOKS["rules/paper.rb"]._fused
    serial = ev.source(ev.rules).text.split("def kernel_serial")[1]
    assert serial.count("for j1 in range(m):") == 1
    assert serial.count("f_obj_in_path[i, j1]") == 1


def test_threads_are_refused_for_other_backends():
    book = BOOKS["rules/paper.rb"]
    with pytest.raises(RulebookError, match="`threads` is for backend `fused`"):
        book.score(_random_world(book.program, 3, 2, np.random.default_rng(0)), backend="numpy", threads=2)


def test_an_unwritable_cache_directory_only_costs_time(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    ev = fused.FusedProgram(BOOKS["rules/examples/speed_limit.rb"].program, cache_dir=blocker / "cache")
    book = BOOKS["rules/examples/speed_limit.rb"]
    world = _random_world(book.program, 20, 2, np.random.default_rng(0))
    np.testing.assert_allclose(ev.evaluate(ev.rules, world, book.params, threads=1),
                               book.score(world, backend="reference"), **TOL)


def test_the_generated_module_is_cached_on_disk_under_its_hash(tmp_path):
    # a program of its own: a module compiled earlier in this process would be reused from memory
    book = rulebook.loads("world { ego { x: float 1 } object { d: float 1 } }\n"
                          "rule r = sum(abs(o.d - 7.25) for o in objects)\n", verify=False)
    ev = fused.FusedProgram(book.program, cache_dir=tmp_path)
    ev.evaluate(ev.rules, _random_world(book.program, 5, 2, np.random.default_rng(0)), book.params, threads=1)
    files = list(tmp_path.glob("rulebook_fused_*.py"))
    assert len(files) == 1 and "def kernel_serial" in files[0].read_text()
    assert list((tmp_path / "__pycache__").glob("*.nbi"))  # numba's index of the compiled kernel


def test_a_very_deep_expression_is_refused_by_name_not_a_traceback():
    """Code generation recurses over the IR: past Python's recursion limit it refuses by name."""
    f = ir.FloatT(None)
    deep: ir.Node = ir.EgoField(f, "v")
    for _ in range(5000):
        deep = ir.Call(f, "abs", (deep,))
    ev = fused.FusedProgram(BOOKS["rules/paper.rb"].program)
    with pytest.raises(BackendError, match="nested this deeply"):
        ev.source([deep])


# ---------------------------------------------------------------- NaN/inf in the world: checked in the kernel
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("key, index, value", [
    ("obj.d", (4321, 3), math.nan), ("obj.v", (0, 0), math.inf), ("ego.v", (4999,), -math.inf),
    ("obj.a_brake", (2048, 5), math.nan), ("ego.a", (1030,), math.nan),
])
def test_a_bad_world_value_is_the_same_named_error_as_numpy(key, index, value, threads):
    """The fused scorer checks NaN/inf while its kernel reads the values (no pass of its own): the error
    names the field and the first bad index exactly as the numpy scorer's does, at any state and slot of
    any chunk, with one thread or two."""
    import numba

    book = BOOKS["rules/paper.rb"]
    world = _random_world(book.program, 5000, 6, np.random.default_rng(2))
    world["obj.valid"][index[0]] = True
    world[key][index] = value
    with pytest.raises(WorldError) as from_numpy:
        book.score(world, backend="numpy")
    with pytest.raises(WorldError) as from_fused:
        book.score(world, backend="fused", threads=min(threads, numba.config.NUMBA_NUM_THREADS))
    assert str(from_fused.value) == str(from_numpy.value)
    assert f"`{key}`" in str(from_fused.value) and str(index) in str(from_fused.value)


def test_nan_in_padded_slots_is_allowed_and_in_unread_fields_is_refused():
    """Padded slots may hold anything; a schema field no rule reads is still checked (as numpy does)."""
    program_text = """
param d0 = 1 m
param v0 = 1 m/s
world { ego { v: float m/s  spare: float m } object { d: float m } }
rule near = sum(max(0, d0 - o.d) for o in objects)
rule fast = max(0, ego.v - v0)
"""
    book = rulebook.loads(program_text)
    rng = np.random.default_rng(3)
    world = {"ego.v": rng.uniform(0, 3, 3000), "ego.spare": rng.uniform(0, 3, 3000),
             "obj.d": rng.uniform(0, 3, (3000, 4)), "obj.valid": rng.random((3000, 4)) < 0.5}
    world["obj.d"][~world["obj.valid"]] = math.nan
    np.testing.assert_array_equal(book.score(world, backend="fused"), book.score(world, backend="numpy"))
    world["ego.spare"][1777] = math.inf
    with pytest.raises(WorldError, match=r"`ego.spare` holds NaN or inf \(first at index \(1777,\)\)"):
        book.score(world, backend="fused")
