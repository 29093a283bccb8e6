"""`rulebook.monitor(book, dt)`: online scores equal offline `book.score` bit for bit, each decided at
sample n - H, with memory bounded by the longest window; refusals by name."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import rulebook
from rulebook.api import Rulebook
from rulebook.errors import RulebookError
from tests.rulebook.programs import program_settings, rule_files
from tests.rulebook.worlds import params, worlds

SCHEMA = "world { ego { x: float m } object { d: float m } }\n"


def _runs(world: dict, n_runs: int, steps: int) -> list[dict]:
    """Per step, the state of every run: run r is rows r*steps .. r*steps + steps - 1 of `world`."""
    keys = [k for k in world if not k.startswith("time.")]
    return [{k: np.stack([world[k][r * steps + t] for r in range(n_runs)]) for k in keys} for t in range(steps)]


def _online(book: Rulebook, states: list[dict], dt: float, n_runs: int) -> tuple[np.ndarray, list[int]]:
    m = rulebook.monitor(book, dt, n_runs)
    steps = len(states)
    out = np.full((n_runs * steps, len(book.rule_names)), np.nan)
    seen = np.zeros_like(out, dtype=int)
    sizes = []
    for t, state in enumerate(states):
        decided = m.step(state)
        sizes.append(m.buffered_states)
        for k, name in enumerate(book.rule_names):
            if name in decided:
                d = decided[name]
                assert list(d.samples) == [t - m.horizon[name]]  # as soon as decided, not later
                for r in range(n_runs):
                    out[r * steps + d.samples, k] = d.values[:, r]
                    seen[r * steps + d.samples, k] += 1
    final = m.finish()
    for k, name in enumerate(book.rule_names):
        if name in final:
            for r in range(n_runs):
                out[r * steps + final[name].samples, k] = final[name].values[:, r]
                seen[r * steps + final[name].samples, k] += 1
    assert (seen == 1).all()  # every sample decided exactly once
    return out, sizes


@program_settings(0.1)
@given(data=st.data())
def test_online_equals_offline_on_random_temporal_programs(data):
    text = data.draw(rule_files(temporal=True), label="program")
    program = rulebook.loads(text, verify=False, name="random.rb").program
    book = Rulebook(program, data.draw(params(program), label="params"))
    n_runs, steps = data.draw(st.integers(1, 3), label="runs"), data.draw(st.integers(2, 7), label="steps")
    base = data.draw(worlds(program, max_states=1, max_objects=3), label="shape")
    m = base["obj.valid"].shape[1]
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16), label="seed"))
    n = n_runs * steps
    world = {}
    for f in program.ego:
        world[f"ego.{f.name}"] = np.resize(base[f"ego.{f.name}"], n) if rng.random() < 0.2 else \
            _draw_like(base[f"ego.{f.name}"], (n,), rng)
    for f in program.objects:
        world[f"obj.{f.name}"] = _draw_like(base[f"obj.{f.name}"], (n, m), rng)
    world["obj.valid"] = rng.random((n, m)) < 0.7
    world["obj.id"] = np.array([rng.permutation(m + 2)[:m] for _ in range(n)], dtype=np.int64).reshape(n, m)
    world["time.t"] = np.tile(np.arange(steps) * 0.5, n_runs)
    world["time.episode"] = np.repeat(np.arange(n_runs), steps)
    try:
        rulebook.monitor(book, 0.5, n_runs)
    except RulebookError as e:
        assert "reads the whole past" in str(e)
        assume(False)
    try:
        offline = book.score(world)
    except (rulebook.EvaluationError, rulebook.WorldError) as e:
        with pytest.raises(type(e)):
            _online(book, _runs(world, n_runs, steps), 0.5, n_runs)
        return
    online, sizes = _online(book, _runs(world, n_runs, steps), 0.5, n_runs)
    np.testing.assert_array_equal(online, offline)


def _draw_like(example: np.ndarray, shape, rng) -> np.ndarray:
    if example.dtype == bool:
        return rng.random(shape) < 0.5
    if example.dtype.kind in "iu":
        return rng.integers(0, max(int(example.max(initial=0)) + 1, 1), size=shape)
    return rng.choice([-2.0, -0.5, 0.0, 0.5, 1.0, 3.0], size=shape)


def test_memory_is_bounded_by_the_longest_window_and_the_delay_is_the_horizon():
    book = rulebook.loads(SCHEMA + "rule r = if once[0, 3 [s]](ego.x > 1 [m]) and eventually[0, 2 [s]]"
                          "(ego.x < 0 [m]) then 1 else 0\nrule s = max(0, ego.x / 1 [m])\n", verify=False)
    m = rulebook.monitor(book, 0.1, n_runs=4)
    assert m.horizon == {"r": 20, "s": 0} and m.depth == {"r": 30, "s": 0}
    assert m.delay_s("r") == pytest.approx(2.0) and m.memory == 51
    rng = np.random.default_rng(0)
    for t in range(500):
        decided = m.step({"ego.x": rng.normal(size=4), "obj.d": np.zeros((4, 0)), "obj.valid": np.zeros((4, 0), bool)})
        assert ("r" in decided) == (t >= 20) and "s" in decided
    assert m.buffered_states == 51


def test_unbounded_past_is_refused_by_name():
    book = rulebook.loads(SCHEMA + "rule r = if once(ego.x > 1 [m]) then 1 else 0\n", verify=False)
    with pytest.raises(RulebookError, match="rule `r` reads the whole past"):
        rulebook.monitor(book, 0.1)


def test_bad_steps_are_errors_naming_the_field():
    book = rulebook.loads(SCHEMA + "rule r = if prev(ego.x > 1 [m]) then 1 else 0\n", verify=False)
    m = rulebook.monitor(book, 0.1, n_runs=2)
    with pytest.raises(rulebook.WorldError, match="`ego.x` must have 2 row"):
        m.step({"ego.x": np.zeros(3), "obj.d": np.zeros((2, 0)), "obj.valid": np.zeros((2, 0), bool)})
    with pytest.raises(rulebook.WorldError, match="dt must be a positive"):
        rulebook.monitor(book, 0.0)


def test_pending_judges_the_open_samples_without_ending_the_run_and_finish_ends_it():
    """pending() gives what finish() would (the last H samples with the trace-end semantics) and leaves
    the run going: later steps decide those samples from the states that arrive (which may differ);
    after finish() a step is an error."""
    book = rulebook.loads(SCHEMA + "rule r = if eventually[0, 0.2 [s]](ego.x > 1 [m]) then 1 else 0\n",
                          verify=False)
    m = rulebook.monitor(book, 0.1)
    empty = {"obj.d": np.zeros((1, 0)), "obj.valid": np.zeros((1, 0), bool)}
    for x in (0.0, 0.0, 0.0):
        m.step({"ego.x": np.array([x]), **empty})
    open_ = m.pending()["r"]
    assert open_.samples.tolist() == [1, 2] and open_.values[:, 0].tolist() == [0.0, 0.0]  # judged at the end
    decided = m.step({"ego.x": np.array([5.0]), **empty})["r"]  # x > 1 arrives: sample 1 is now satisfied
    assert decided.samples.tolist() == [1] and decided.values[0, 0] == 1.0  # pending said 0
    final = m.finish()["r"]
    assert final.samples.tolist() == [2, 3] and final.values[:, 0].tolist() == [1.0, 1.0]
    m2 = rulebook.monitor(book, 0.1)
    for x in (0.0, 0.0, 0.0):
        m2.step({"ego.x": np.array([x]), **empty})
    assert m2.pending()["r"].values[:, 0].tolist() == m2.finish()["r"].values[:, 0].tolist() == [0.0, 0.0]
    with pytest.raises(RulebookError, match="after finish"):
        m2.step({"ego.x": np.array([0.0]), **empty})


def test_extend_equals_stepping_one_state_at_a_time():
    """`extend(states)` (one evaluation for several states, the closed loop's score=False path) decides
    the same samples with the same values, bit for bit, as `step` per state: interstate.rb on a random
    trace whose object ids move between slots, fed in chunks of 1 to 40 states."""
    from tests.rulebook.test_logs_temporal import interstate_world

    book = rulebook.load("rules/examples/interstate.rb", verify=False)
    world = interstate_world(120, seed=3)
    states = [{k: v[t:t + 1] for k, v in world.items()} for t in range(120)]

    def collect(feed) -> np.ndarray:
        m = rulebook.monitor(book, 0.1)
        out = np.full((120, len(book.rule_names)), np.nan)
        for decided in [*feed(m), m.finish()]:
            for k, name in enumerate(book.rule_names):
                if name in decided:
                    assert np.isnan(out[decided[name].samples, k]).all()  # each sample decided once
                    out[decided[name].samples, k] = decided[name].values[:, 0]
        return out

    one = collect(lambda m: [m.step(s) for s in states])
    cuts = np.cumsum(np.random.default_rng(0).integers(1, 40, 20))
    chunks = np.split(np.arange(120), cuts[cuts < 120])
    many = collect(lambda m: [m.extend([states[t] for t in c]) for c in chunks])
    assert np.array_equal(one, many) and not np.isnan(one).any()
    assert np.array_equal(one, book.score({**world, "time.t": np.arange(120) * 0.1}))
