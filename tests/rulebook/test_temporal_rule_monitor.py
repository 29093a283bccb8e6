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
