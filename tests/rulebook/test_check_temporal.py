"""`prev` in z3 and in `rulebook check` (issue 16): earlier states as z3 variables of the world's shape,
x_t's index in its realization (`time.pos`, the first-state value at 0), connected by the one-step model
in the checker and arbitrary in the non-negativity proof. False lemmas must be refused (a replayed
counterexample, or unknown), true ones proved; windows, future operators and robustness stay refused by
name. docs/check.md, "Earlier states"."""

from __future__ import annotations

import numpy as np
import pytest
import z3

import rulebook
from rulebook import ir
from rulebook.backends import z3_backend
from rulebook.check.run import check_file, verdict_ok
from rulebook.errors import BackendError, RulebookError

# A one-object world; `brake` never accelerates, `go` always does (1 m/s^2), `held` brakes once it braked.
HEAD = """
param a_brake = 3.0 m/s^2 where a_brake > 0
param dt = 0.1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
rule speedup "the ego sped up over the last step" = max(0, ego.v - prev(ego.v)) / 1 [m/s]
controller brake = if any(o.d < 30 [m] for o in O) then -a_brake else 0
controller go = 1 [m/s^2]
"""


def _rows(tmp_path, body: str, model: str = "exact", **kw) -> dict[str, dict]:
    path = tmp_path / "lemmas.rb"
    path.write_text(HEAD + body)
    return {r["lemma"]: r for r in check_file(str(path), model, timeout_s=10, **kw)}


def _refuted(row: dict) -> None:
    """A false lemma: a counterexample whose replay violates the statement, never proved."""
    assert row["status"] == "counterexample", row
    assert row["replay"]["confirmed"], row["replay"]
    assert verdict_ok(row)


# ---------------------------------------------------------------------------- true lemmas: proved
def test_true_lemmas_over_the_previous_state_are_proved_with_the_history_in_the_record(tmp_path):
    rows = _rows(tmp_path, """
lemma no_speedup "brake never accelerates: the speed did not grow over the last step" { show ego.v <= prev(ego.v) }
lemma two_back "nor over the last two" { show ego.v <= prev(prev(ego.v)) }
lemma earlier_speed "the earlier speed is >= 0 (the model's)" { show prev(ego.v) >= 0 }
lemma rule_zero "the temporal rule is 0 under brake, now and next" { show speedup == 0 and next(speedup) == 0 }
lemma next_prev "prev at x_t+dt is x_t" { show next(prev(ego.v)) == ego.v }
lemma initial "prev(x, x0) at the first state is x0" {
  assume ego.v <= 100 [m/s]
  show prev(ego.v, 100 [m/s]) >= ego.v
}
""")
    for name, row in rows.items():
        assert row["status"] == "proved", (name, row["reason"])
    history = [a for a in rows["no_speedup"]["assumptions"] if a.startswith("earlier states")]
    assert len(history) == 1 and "`exact` model" in history[0] and "ego.a = brake(that state)" in history[0]
    assert "any n (n = 0: the first" in history[0] and "1 state(s)" in history[0]
    assert "2 state(s)" in next(a for a in rows["two_back"]["assumptions"] if a.startswith("earlier states"))
    # next(prev(x)) is x: no earlier state is read, so the record has none
    assert not any(a.startswith("earlier states") for a in rows["next_prev"]["assumptions"])


def test_a_gap_to_a_standing_object_never_grew_under_every_model(tmp_path):
    """An object at rest now and a step ago did not move; the ego moves forward: the gap did not grow.
    At rest now only, it may have moved during the last step (exact, Euler), but not under semi-implicit
    Euler, which moves a body by its end speed: the earlier states are the model's."""
    body = """
lemma gap_shrinks {
  for o in O
  assume o.v == 0 and prev(o.v, 0 [m/s]) == 0
  show o.d <= prev(o.d)
}
lemma gap_shrinks_wrong "wrong unless the model moves a body by its end speed" expect counterexample "exact" "euler" {
  for o in O
  assume o.v == 0
  show o.d <= prev(o.d)
}
"""
    for model in ("exact", "semi-implicit", "euler"):
        rows = _rows(tmp_path, body, model)
        assert rows["gap_shrinks"]["status"] == "proved", (model, rows["gap_shrinks"]["reason"])
        if model == "semi-implicit":
            assert rows["gap_shrinks_wrong"]["status"] == "proved", rows["gap_shrinks_wrong"]["reason"]
        else:
            _refuted(rows["gap_shrinks_wrong"])


# ---------------------------------------------------------------------------- false lemmas: refuted
def test_false_lemmas_over_the_previous_state_are_refuted_by_replayed_realizations(tmp_path):
    rows = _rows(tmp_path, """
lemma same_speed "wrong: brake changes the speed" expect counterexample { show prev(ego.v) == ego.v }
lemma two_equal "wrong: needs three states to refute" expect counterexample { show prev(prev(ego.v)) == prev(ego.v) }
lemma go_no_speedup "wrong: go accelerates" expect counterexample { using go  show speedup == 0 }
lemma lane_left "wrong: the lane is the same one state earlier" expect counterexample {
  for o in O
  show prev(not o.in_path)
}
lemma lane_kept "wrong: an object may have cut in (objects change lane between earlier states)" expect counterexample {
  for o in O
  show prev(o.in_path)
}
""")
    for row in rows.values():
        _refuted(row)
    # each needs earlier states that exist: the replay stepped through them
    assert rows["same_speed"]["counterexample"]["time.pos"] >= 1
    assert rows["two_equal"]["counterexample"]["time.pos"] >= 2
    assert "2 earlier state(s) replayed" in rows["two_equal"]["replay"]["note"]
    assert rows["lane_left"]["counterexample"]["time.pos"] >= 1
    # the replayed rule values are the realization's: go sped up by 1 m/s^2 * dt
    r = rows["go_no_speedup"]
    assert r["replay"]["speedup"] == pytest.approx(r["counterexample"]["param.dt"], rel=1e-9)


def test_the_first_state_value_is_part_of_every_statement(tmp_path):
    """prev(x, x0) at the first state is x0: a lemma false only there is refuted at time.pos = 0."""
    rows = _rows(tmp_path, """
lemma first_state "wrong at the first state only, where prev gives 0 m/s" expect counterexample {
  show prev(ego.v, 0 [m/s]) > 0 [m/s] or ego.v == 0 [m/s]
}
lemma unbounded "wrong: at the first state prev gives 100 m/s, and ego.v may be faster" expect counterexample {
  show prev(ego.v, 100 [m/s]) >= ego.v
}
""")
    for row in rows.values():
        _refuted(row)
        assert row["counterexample"]["time.pos"] == 0
        assert "earlier state(s) replayed" not in row["replay"]["note"]


def test_the_history_is_the_models_not_arbitrary(tmp_path):
    """With `go` (always +1 m/s^2) the speed grew by exactly a dt each earlier step: proved, which is false
    of arbitrary earlier states; and a statement that needs more than the model gives is refuted."""
    rows = _rows(tmp_path, """
lemma grew "every earlier step of go added a dt" {
  using go
  assume prev(ego.v) > 0 [m/s]
  show ego.v == prev(ego.v) + 1 [m/s^2] * dt or prev(ego.v) == ego.v
}
lemma grew_wrong "wrong: the previous state need not exist" expect counterexample {
  using go
  show ego.v == prev(ego.v) + 1 [m/s^2] * dt
}
""")
    assert rows["grew"]["status"] == "proved", rows["grew"]["reason"]
    _refuted(rows["grew_wrong"])
    assert rows["grew_wrong"]["counterexample"]["time.pos"] == 0


def test_falsification_judges_a_prev_lemma_over_the_trajectory(tmp_path):
    """--falsify evaluates prev over the trajectory as one realization (not each state alone)."""
    pytest.importorskip("hypothesis")
    rows = _rows(tmp_path, """lemma no_speedup { show ego.v <= prev(ego.v) }""", falsify_n=20)
    f = rows["no_speedup"]["falsify"]
    assert f["failure"] is None and f["steps_checked"] == 20 * 30


# ---------------------------------------------------------------------------- refused by name
@pytest.mark.parametrize("statement, fixed, words", [
    ("show once[0, 1 [s]](ego.v > 1 [m/s])", {}, ("`once[0, 1]", "fix dt with --param")),
    ("show max(ego.v over last 1 [s]) >= ego.v", {}, ("`max(ego.v over last [0, 1])`", "fix dt")),
    ("show once(ego.v > 1 [m/s])", {"dt": 0.1}, ("once[0, inf]", "unbounded past window")),
    ("show once[0, 2 [s]](ego.v > 1 [m/s])", {"dt": 0.1}, ("window of 20 states", "more than 16")),
    ("show next(once[0, 0.2 [s]](ego.v > 1 [m/s]))", {"dt": 0.1}, ("at x_t+dt", "window at the next state")),
    ("show once[0, 0.2 [s]](true)", {"dt": 0.1}, ("no field of a state",)),
    ("show eventually[0, 1 [s]](ego.v > 1 [m/s])", {"dt": 0.1}, ("temporal op `eventually`", "bounded-future")),
    ("show max(ego.v over next 1 [s]) >= ego.v", {"dt": 0.1}, ("WindowAggregate", "after x_t")),
    ("show robustness(ego.v > 1 [m/s]) <= 0 [m/s]", {"dt": 0.1}, ("Robustness", "cannot decide")),
])
def test_other_temporal_nodes_are_refused_by_name_with_the_reason(tmp_path, statement, fixed, words):
    with pytest.raises(BackendError) as refused:
        _rows(tmp_path, f"lemma l {{ {statement} }}", params=fixed)
    assert all(w in str(refused.value) for w in words), str(refused.value)


# ---------------------------------------------------------------------------- past windows (dt fixed)
def test_past_windows_with_dt_fixed_are_proved_or_refuted(tmp_path):
    """With dt fixed (--param dt=0.1) a past window is window/dt + 1 states, each reached by the model."""
    rows = _rows(tmp_path, """
lemma least "brake: the speed is the least of the last 0.3 s" { show ego.v <= min(ego.v over last 0.3 [s]) }
lemma never_faster "brake: over the last 0.3 s the speed never grew" {
  show historically[0, 0.3 [s]](ego.v <= prev(ego.v))
}
lemma three_samples "go: each of the (up to) 3 samples of the last 0.2 s is at most the speed now" {
  using go
  show sum(ego.v over last 0.2 [s]) <= 3 * ego.v
}
lemma accelerating "go: the command was positive since some state of the last 0.3 s" {
  using go
  show (ego.a > 0 [m/s^2]) since[0, 0.3 [s]] (ego.v >= 0 [m/s])
}
lemma went_faster "wrong: go was slower before" expect counterexample {
  using go
  show ego.v <= max(ego.v over last [0.1 [s], 0.3 [s]])
}
lemma two_samples "wrong: the last 0.2 s may hold 3 samples" expect counterexample {
  using go
  show sum(ego.v over last 0.2 [s]) <= 2 * ego.v
}
lemma since_needs_a_past "wrong at the first state only, where the window [0.1 s, 0.3 s] is empty"
    expect counterexample {
  using go
  show (ego.v >= 0 [m/s]) since[0.1 [s], 0.3 [s]] (ego.v >= 0 [m/s])
}
lemma since_with_a_past "true where a state 0.1 s back exists (prev(v, 0) > 0 says one does)" {
  using go
  assume prev(ego.v, 0 [m/s]) > 0 [m/s]
  show (ego.v >= 0 [m/s]) since[0.1 [s], 0.3 [s]] (ego.v >= 0 [m/s])
}
""", params={"dt": 0.1})
    for name in ("least", "never_faster", "three_samples", "accelerating", "since_with_a_past"):
        assert rows[name]["status"] == "proved", (name, rows[name]["reason"])
    for name in ("went_faster", "two_samples", "since_needs_a_past"):
        _refuted(rows[name])
    assert rows["two_samples"]["counterexample"]["time.pos"] >= 2
    assert rows["since_needs_a_past"]["counterexample"]["time.pos"] == 0
    assert "3 state(s)" in next(a for a in rows["least"]["assumptions"] if a.startswith("earlier states"))


WINDOWS = """
param dt = 1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s } }
controller once_ = if once[1 [s], 2 [s]](ego.v > 0 [m/s]) then 1 [m/s^2] else 0 [m/s^2]
controller hist = if historically[0, 1 [s]](ego.v > 0 [m/s]) then 1 [m/s^2] else 0 [m/s^2]
controller since_ = if (ego.v > 0 [m/s]) since[1 [s], 3 [s]] (ego.v < 0 [m/s]) then 1 [m/s^2] else 0 [m/s^2]
controller since2 = if (ego.v > 1 [m/s]) since[1 [s], 2 [s]] (ego.v < 1 [m/s]) then 1 [m/s^2] else 0 [m/s^2]
controller sum_ = sum(ego.v over last 1 [s]) * 1 [1/s]
controller max_ = max(ego.v over last [1 [s], 2 [s]]) * 1 [1/s]
controller min_ = min(prev(ego.v) over last 2 [s]) * 1 [1/s]
"""


def test_z3_windows_equal_the_reference_at_every_state_of_a_realization():
    """docs/language.md's worked table (x = [1, 2, 0, -1, 3], here ego.v, a field the step moves; dt = 1 s)
    through the checker's encoder: each window's term with x_t = row i and the earlier states' fields the
    rows before equals the reference; an empty max is the encoding's +-inf stand-in, undefined
    (definedness false) exactly there."""
    from rulebook.check.engine import LemmaEncoder
    from rulebook.check.program import step_program

    book = rulebook.loads(WINDOWS, verify=False)
    n = len(X)
    world = {"ego.v": np.array(X), "ego.a": np.zeros(n), "obj.d": np.zeros((n, 0)),
             "obj.v": np.zeros((n, 0)), "obj.valid": np.zeros((n, 0), bool), "time.t": np.arange(n, dtype=float)}
    program = step_program(book.program)
    for c in book.program.controllers:
        expected = np.asarray(book.control(world, c.name, backend="reference"))
        enc = LemmaEncoder(program, {"dt": 1.0}, 0, generic=False)
        term, defined = enc.encode(c.body), enc.defined(c.body)
        for i in range(n):
            subst = [(enc.position(), z3.IntVal(i)), (enc.ego["v"], z3.RealVal(X[i]))]
            subst += [(sym, z3.RealVal(X[i + at] if i + at >= 0 else 99.0))
                      for (at, who), fields in enc.earlier_fields.items() for name, sym in fields.items()
                      if name == "v"]
            solver = z3.Solver()
            solver.add(*enc.side, *(a == b for a, b in subst))
            assert solver.check() == z3.sat
            model = solver.model()
            if not np.isfinite(expected[i]):  # an empty window: not a number of the encoding
                assert z3.is_false(model.eval(defined, model_completion=True)), (c.name, i)
                continue
            assert z3.is_true(model.eval(defined, model_completion=True)), (c.name, i)
            got = model.eval(term, model_completion=True)
            assert float(got.as_fraction()) == expected[i], (c.name, i)


def test_prev_of_next_is_an_error_at_its_place(tmp_path):
    with pytest.raises(RulebookError, match=r"lemmas.rb:\d+:\d+.*prev\(next"):
        _rows(tmp_path, "lemma l { show prev(next(ego.v)) >= 0 }")


# ---------------------------------------------------------------------------- the z3 terms themselves
TERMS = """
world { ego { x: float m  v: float m/s } object { d: float m } }
controller hold = prev(ego.x / 1 [m]) * 1 [m/s^2]
controller initial = prev(ego.x / 1 [m], 7) * 1 [m/s^2]
controller twice = prev(prev(ego.x / 1 [m])) * 1 [m/s^2]
controller cond = if prev(ego.x > 1 [m]) then 1 [m/s^2] else 0 [m/s^2]
controller obj = sum(prev(o.d / 1 [m], 7) for o in objects) * 1 [m/s^2]
controller objcond = sum(if prev(o.d > 1 [m]) then 1 else 0 for o in objects) * 1 [m/s^2]
"""
X = [1.0, 2.0, 0.0, -1.0, 3.0]
D = [5.0, 4.0, 0.5, 2.0, 6.0]
PRESENT = [True, False, True, True, True]  # the object is absent at row 1


def test_z3_terms_equal_the_reference_at_every_state_of_a_realization():
    """Each controller's z3 term with x_t = row i, time.pos = i and the earlier states' fields set to the rows
    before (absent ones arbitrary) equals the reference interpreter at row i (first-state values, an
    object's absence included)."""
    book = rulebook.loads(TERMS, verify=False)
    n = len(X)
    world = {"ego.x": np.array(X), "ego.v": np.zeros(n), "obj.d": np.array(D)[:, None],
             "obj.valid": np.array(PRESENT)[:, None], "obj.id": np.zeros((n, 1), dtype=int),
             "time.t": np.arange(n, dtype=float)}
    for c in book.program.controllers:
        expected = np.asarray(book.control(world, c.name, backend="reference"))
        enc = z3_backend.Z3Encoder(book.program, {}, 1)
        term = enc.encode(c.body)
        for i in range(n):
            subst = [(enc.position(), z3.IntVal(i)), (enc.ego["x"], z3.RealVal(X[i])),
                     (enc.objects[0]["d"], z3.RealVal(D[i])), (enc.objects[0]["valid"], z3.BoolVal(PRESENT[i]))]
            for (at, who), fields in enc.earlier_fields.items():
                j = i + at
                for name, sym in fields.items():
                    if name == "valid":
                        subst.append((sym, z3.BoolVal(j >= 0 and PRESENT[j])))
                    else:  # before the first state: any value (99) must not matter
                        value = (X if who == "ego" else D)[j] if j >= 0 else 99.0
                        subst.append((sym, z3.RealVal(value)))
            solver = z3.Solver()  # the side facts fix the quotients (x / 1 [m])
            solver.add(*enc.side, *(a == b for a, b in subst))
            assert solver.check() == z3.sat
            got = solver.model().eval(term, model_completion=True)
            assert z3.is_rational_value(got), (c.name, i, got)
            assert float(got.as_fraction()) == expected[i], (c.name, i)


def test_z3_covers_prev_and_refuses_the_other_temporal_kinds_by_name():
    book = rulebook.loads(TERMS, verify=False)
    enc = z3_backend.Z3Encoder(book.program, {}, 1)
    x = ir.EgoField(ir.FloatT(None), "x")
    cond = ir.Binary(ir.BoolT(), "gt", x, ir.Const(ir.FloatT(None), 0.0))
    zero, one = ir.Const(ir.FloatT(None), 0.0), ir.Const(ir.FloatT(None), 1.0)
    assert isinstance(enc.encode(ir.PrevValue(x.ty, x, zero, True)), z3.ArithRef)
    assert isinstance(enc.encode(ir.Temporal(ir.BoolT(), "prev", (cond,), zero, zero)), z3.BoolRef)
    refused = [ir.Temporal(ir.BoolT(), op, (cond,), zero, one) for op in ("next", "once", "historically",
                                                                        "eventually", "always")]
    refused += [ir.Temporal(ir.BoolT(), op, (cond, cond), zero, one) for op in ("since", "until")]
    refused += [ir.WindowAggregate(x.ty, "max", x, zero, one, future) for future in (False, True)]
    refused += [ir.Robustness(x.ty, cond)]
    for node in refused:
        for semantics in (enc.encode, enc.defined):
            with pytest.raises(BackendError, match=r"z3 backend: no rule for .*\(") as e:
                semantics(node)
            assert (f"`{node.op}`" if isinstance(node, ir.Temporal) else type(node).__name__) in str(e.value)


# ---------------------------------------------------------------------------- lint: prev(x) is proved or not
LINT = """
world { ego { x: float m  v: float m/s } object { d: float m } }
"""


@pytest.mark.parametrize("rule, verdict", [
    ("max(0, prev(ego.x / 1 [m]))", "proved"),
    ("max(0, ego.v - prev(ego.v)) / 1 [m/s]", "proved"),
    ("sum(max(0, o.d - prev(o.d, 0 [m])) for o in objects) / 1 [m]", "proved"),
    ("max(0, 1 - prev(ego.v, inf) / 1 [m/s])", "proved"),  # 1 - inf at the first state: max(0, -inf) = 0
    # earlier values are arbitrary: not proved; negative only when the speed fell by > 100 m/s in a step,
    # which neither the probe's grid nor a one-state replay has
    ("1 - (prev(ego.v) - ego.v) / 100 [m/s]", "unknown"),
    ("prev(ego.v / 1 [m/s]) + 5", "counterexample"),
    ("ego.v / 1 [m/s] - prev(ego.v / 1 [m/s])", "counterexample"),
    ("max(0, 1 - (prev(ego.v, inf) - prev(ego.v, inf)) / 1 [m/s])", "counterexample"),  # inf - inf at the first state
])
def test_nonneg_of_prev_numbers(rule, verdict):
    from rulebook.nonneg import prove_nonnegative

    program = rulebook.loads(LINT + f"rule r unproved = {rule}\n", verify=False).program
    result = prove_nonnegative(program)[0]
    assert result.status == verdict, result


def test_nonneg_sees_the_hazard_of_a_first_state_infinity():
    """0 * prev(x, inf) is NaN at the first state: the z3 proof does not prove it (the hazard), before any
    probe."""
    from rulebook import nonneg

    program = rulebook.loads(LINT + "rule r unproved = max(0, 0 * prev(ego.v / 1 [m/s], inf))\n",
                             verify=False).program
    assert nonneg._prove_any_objects(program, program.rules[0]) == "sat"
    program = rulebook.loads(LINT + "rule r unproved = max(0, 0 * prev(ego.v / 1 [m/s], 1))\n",
                             verify=False).program
    assert nonneg._prove_any_objects(program, program.rules[0]) == "unsat"


def test_proofs_temporal_rb_has_its_expected_verdicts():
    """proofs/temporal.rb (docs/check.md): each lemma over CTRL's earlier states has its expected verdict under
    the exact model (the CLI checks all three; each row's verdict is the same under every model)."""
    # 30 s per query: on a loaded machine a query that takes 1 s alone has run past 10 s
    rows = {r["lemma"]: r for r in check_file("proofs/temporal.rb", "exact", timeout_s=30)}
    assert set(rows) == {"speed_rise_bounded", "speed_drop_bounded", "comfortable_drop", "slows_down_over_the_limit",
                         "slows_down_held", "two_steps_over_the_limit"}
    for name, row in rows.items():
        assert verdict_ok(row), (name, row["status"], row["reason"])
    assert rows["slows_down_held"]["counterexample"]["time.pos"] == 0  # false only at the first state
    assert rows["comfortable_drop"]["counterexample"]["time.pos"] >= 1


def test_an_empty_set_is_empty_now_not_at_the_earlier_states(tmp_path):
    """A `for o in near` lemma is also checked with `near` empty at x_t; `near` (o.d < 30 m) may have had a
    member a step ago, when the controller braked for it. (The empty set's identity was once applied to the
    controller's aggregate at the earlier state too, and this false lemma was proved.)"""
    path = tmp_path / "near.rb"
    path.write_text("""
param a_brake = 3.0 m/s^2 where a_brake > 0
param dt = 0.1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s } }
set near = objects where o.d < 30 [m]
controller c = if empty(near) then 1 [m/s^2] else -a_brake
lemma l "wrong: an object near a step ago made the ego brake" expect counterexample {
  for o in near
  show not empty(near) or ego.v >= prev(ego.v)
}
""")
    row = check_file(str(path), "exact", timeout_s=10)[0]
    _refuted(row)
    assert row["case"].startswith("near is empty") and row["counterexample"]["time.pos"] >= 1


def test_falsification_finds_a_false_prev_lemma_over_the_realization(tmp_path):
    """A lemma false only where a previous state exists (prev(v) == v under brake, which brakes near an object)
    fails on some trajectory; each state judged alone (prev = v there) would never fail."""
    pytest.importorskip("hypothesis")
    from rulebook.api import Rulebook
    from rulebook.check.falsify import falsify
    from rulebook.check.models import model
    from rulebook.check.program import step_program

    path = tmp_path / "f.rb"
    path.write_text(HEAD + "lemma same { show prev(ego.v) == ego.v }\n")
    program = rulebook.compile_file(str(path))
    sp = step_program(program)
    book = Rulebook(program, {p.name: p.default for p in program.params})
    found = falsify(book, sp, sp.lemmas[0], model("exact"), 50)
    assert found.failure is not None and found.failure["step"] >= 1
