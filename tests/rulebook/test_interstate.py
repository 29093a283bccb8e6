"""rules/examples/interstate.rb (CommonRoad's R_G1..R_G4) on hand-built traces, in every scoring backend,
online through rulebook.monitor, and through the CLI (lint, score, show --latex)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import rulebook
from rulebook import cli

PATH = "rules/examples/interstate.rb"
DT = 0.1
A_MIN, T_REACT, V_ERR = -10.5, 0.3, 15 / 3.6


@pytest.fixture(scope="module")
def book():
    return rulebook.load(PATH)


def trace(n: int, m: int, **fields) -> dict:
    """n states every DT, m object slots; defaults: 30 m/s on a 40 m/s lane, nothing ahead."""
    world = {"ego.v": np.full(n, 30.0), "ego.a": np.zeros(n), "ego.v_lane": np.full(n, 40.0),
             "ego.d_fov": np.full(n, 500.0), "obj.d": np.full((n, m), 100.0), "obj.v": np.full((n, m), 30.0),
             "obj.a": np.zeros((n, m)), "obj.same_lane": np.ones((n, m), bool),
             "obj.cutting_in": np.zeros((n, m), bool), "obj.valid": np.ones((n, m), bool),
             "obj.id": np.tile(np.arange(m) + 10, (n, 1)), "time.t": np.arange(n) * DT}
    for key, value in fields.items():
        name = key.replace("_", ".", 1)  # ego_v -> ego.v, obj_cutting_in -> obj.cutting_in
        world[name] = np.broadcast_to(np.asarray(value), world[name].shape).copy()
    return world


def d_safe(v_ego: float, v_o: float) -> float:
    return max(0.0, v_o**2 / (2 * A_MIN) - v_ego**2 / (2 * A_MIN) + v_ego * T_REACT)


RULE = {"R_G1": 0, "R_G2": 1, "R_G3": 2, "R_G4": 3}
BACKENDS = ["numpy", "reference", "torch"]


def scores(book, world, backend="numpy") -> np.ndarray:
    out = book.score(world, backend=backend)
    return np.asarray(out.detach().numpy() if hasattr(out, "detach") else out)


@pytest.mark.parametrize("backend", BACKENDS)
def test_r_g1_safe_distance(book, backend):
    world = trace(5, 1, obj_d=[[10.0], [4.0], [6.0], [5.9], [100.0]], obj_v=20.0, ego_v=20.0)
    need = d_safe(20, 20)  # 6 m: the reaction distance alone, both braking alike
    got = scores(book, world, backend)[:, RULE["R_G1"]]
    np.testing.assert_allclose(got, [0, need - 4, 0, need - 5.9, 0], atol=1e-12)
    # a vehicle behind the ego (d < 0) or in another lane is not R_G1's business
    world["obj.d"][:] = -2.0
    assert scores(book, world, backend)[:, RULE["R_G1"]].max() == 0
    world["obj.d"][:], world["obj.same_lane"][:] = 2.0, False
    assert scores(book, world, backend)[:, RULE["R_G1"]].max() == 0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("shuffle", [False, True])
def test_r_g1_cut_in_exempts_for_t_c_after_its_start(book, backend, shuffle):
    """Car 10 keeps 4 m (too close: d_safe = 6 m) all along; it starts to cut in at t = 1 s and is exempt
    until t = 4 s (once[0, 3 s] of the start), then violates again. Car 11, also too close, never cut in."""
    n = 60
    cutting = np.zeros((n, 2), bool)
    cutting[10:15, 0] = True  # the lane change takes 0.5 s
    world = trace(n, 2, obj_d=4.0, obj_v=20.0, ego_v=20.0, obj_cutting_in=cutting)
    world["obj.d"][:, 1] = 5.0
    if shuffle:  # slots swap every other state: the rule follows the cars by id
        swap = np.arange(n) % 2 == 1
        for key in ("obj.d", "obj.cutting_in", "obj.id", "obj.v"):
            world[key][swap] = world[key][swap][:, ::-1]
    got = scores(book, world, backend)[:, RULE["R_G1"]]
    t = np.arange(n) * DT
    exempt = (t >= 1.0 - 1e-9) & (t <= 4.0 + 1e-9)
    expected = np.where(exempt, 0.0, 2.0) + 1.0  # car 10 (2 m short) unless exempt, car 11 (1 m short) always
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_r_g1_needs_object_ids(book):
    world = trace(3, 1)
    del world["obj.id"]
    with pytest.raises(rulebook.WorldError, match="`obj.id`"):
        book.score(world)


@pytest.mark.parametrize("backend", BACKENDS)
def test_r_g2_unnecessary_braking(book, backend):
    # state 0: brakes at -3 with nobody ahead (1 m/s^2 beyond abrupt); 1: a lead too close justifies it;
    # 2: a lead far away that brakes at -2.5 justifies it (relative braking -0.5 is not abrupt);
    # 3: a lead far away at constant speed does not; 4: gentle braking (-1.5) is never abrupt
    world = trace(5, 1, ego_a=[-3.0, -3.0, -3.0, -3.0, -1.5], obj_d=[[200.0], [3.0], [200.0], [200.0], [200.0]],
                  obj_a=[[0.0], [0.0], [-2.5], [0.0], [0.0]])
    world["obj.valid"][0] = False
    np.testing.assert_allclose(scores(book, world, backend)[:, RULE["R_G2"]], [1, 0, 0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_r_g3_speed_limits(book, backend):
    v_fov = math.sqrt(-2 * A_MIN * 20.0)  # 20.5 m/s: stops within the 20 m it sees
    world = trace(3, 0, ego_v=[33.0, 25.0, 71.0], ego_v_lane=[30.0, 40.0, 1000.0], ego_d_fov=[500.0, 20.0, 1000.0])
    got = scores(book, world, backend)[:, RULE["R_G3"]]
    np.testing.assert_allclose(got, [3.0, 25.0 - v_fov, 1.0], atol=1e-12)  # lane, field of view, brakes (70 m/s)
    assert book.total(world)[RULE["R_G3"]] == pytest.approx(25.0 - v_fov)  # over max


@pytest.mark.parametrize("backend", BACKENDS)
def test_r_g4_traffic_flow(book, backend):
    # 20 m/s on a 30 m/s lane: 10 m/s below, v_err = 4.17 m/s -> 5.83 m/s too slow, unless a slow
    # vehicle leads (state 1: 20 m/s ahead); state 2: 27 m/s is within v_err of the limit
    world = trace(3, 1, ego_v=[20.0, 20.0, 27.0], ego_v_lane=30.0, obj_v=[[30.0], [20.0], [30.0]])
    got = scores(book, world, backend)[:, RULE["R_G4"]]
    np.testing.assert_allclose(got, [30 - V_ERR - 20, 0.0, 0.0], atol=1e-12)


def test_online_monitor_equals_offline_on_the_cut_in_trace(book):
    n = 60
    cutting = np.zeros((n, 2), bool)
    cutting[10:15, 0] = True
    world = trace(n, 2, obj_d=4.0, obj_v=20.0, ego_v=20.0, obj_cutting_in=cutting, ego_a=-3.0)
    m = rulebook.monitor(book, DT)
    assert m.horizon["R_G1"] == 0 and m.depth["R_G1"] == 31  # once[0, 3 s] of a prev: 30 + 1 samples back
    online = np.zeros((n, 4))
    for i in range(n):
        state = {k: v[i:i + 1] for k, v in world.items() if not k.startswith("time.")}
        for name, d in m.step(state).items():
            online[d.samples, RULE[name]] = d.values[:, 0]
    for name, d in m.finish().items():
        online[d.samples, RULE[name]] = d.values[:, 0]
    np.testing.assert_array_equal(online, book.score(world))
    assert m.buffered_states == 32


def test_cli_lint_score_and_latex(tmp_path, capsys):
    assert cli.main(["lint", PATH]) == 0
    assert "every rule proved >= 0" in capsys.readouterr().out
    world = trace(5, 1, obj_d=[[10.0], [4.0], [6.0], [5.9], [100.0]], obj_v=20.0, ego_v=20.0)
    path = tmp_path / "w.npz"
    np.savez(path, **world)
    assert cli.main(["score", PATH, str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    totals = {r["rule"]: r["total"] for r in out["rules"]}
    assert totals["R_G1"] == pytest.approx(2 + 0.1)
    assert cli.main(["show", "--latex", PATH]) == 0
    text = capsys.readouterr().out
    assert r"\mathbf{O}_{[0, \mathrm{t\_c}]}" in text and r"\ominus" in text
