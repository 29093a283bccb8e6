"""`rulebook score` on a .npz world (per-rule values, strict JSON, --per-state) and on Parquet logs, and
`rulebook fleet`: the synthetic fleet is deterministic under a seed and scores end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

pq = pytest.importorskip("pyarrow.parquet")

import rulebook  # noqa: E402
from rulebook.cli import main  # noqa: E402

BOOK = rulebook.load("rules/paper.rb", verify=False)


def _world_npz(path, n=5, m=2):
    world = {"ego.v": np.full(n, 10.0), "ego.a": np.array([-1.0, 0, -2, 0, 0])[:n],
             "obj.d": np.full((n, m), 20.0), "obj.v": np.full((n, m), 10.0), "obj.a_brake": np.full((n, m), 3.0),
             "obj.vehicle": np.ones((n, m), bool), "obj.in_path": np.zeros((n, m), bool),
             "obj.valid": np.ones((n, m), bool)}
    np.savez(path, **world)
    return world


def test_score_npz_prints_per_rule_statistics(tmp_path, capsys):
    _world_npz(tmp_path / "w.npz")
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz")]) == 0
    out = capsys.readouterr().out
    assert "max/state" in out and "states>0" in out and "unnecessary_brake" in out


def test_score_json_is_strict_and_has_per_rule_values(tmp_path, capsys):
    _world_npz(tmp_path / "w.npz")
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--json"]) == 0
    text = capsys.readouterr().out
    out = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON token {c}"))
    assert out["totals"]["unnecessary_brake"] == 3.0
    rule = next(r for r in out["rules"] if r["rule"] == "unnecessary_brake")
    assert rule == {"rule": "unnecessary_brake", "over": "sum", "total": 3.0, "max": 2.0, "violating_states": 2,
                    "first_violation": 0}


def test_score_json_writes_infinity_as_a_string(tmp_path, capsys):
    rules = tmp_path / "inf.rb"
    rules.write_text("world { ego { x: float 1 } object { d: float 1 } }\n"
                     "rule nearest = min(max(0, o.d) for o in objects)\n")  # +inf on an empty road
    np.savez(tmp_path / "w.npz", **{"ego.x": np.zeros(2), "obj.d": np.zeros((2, 0)),
                                    "obj.valid": np.zeros((2, 0), bool)})
    assert main(["score", str(rules), str(tmp_path / "w.npz"), "--json"]) == 0
    captured = capsys.readouterr()
    assert "Infinity" not in captured.out
    out = json.loads(captured.out, parse_constant=lambda c: pytest.fail(f"non-JSON token {c}"))
    assert out["totals"]["nearest"] == "inf"


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_score_per_state_writes_the_matrix(tmp_path, suffix):
    world = _world_npz(tmp_path / "w.npz")
    out = tmp_path / f"scores{suffix}"
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--per-state", str(out)]) == 0
    expected = BOOK.score(world)
    if suffix == ".npz":
        with np.load(out) as data:
            np.testing.assert_array_equal(data["scores"], expected)
            assert list(data["rules"]) == list(BOOK.rule_names)
    else:
        table = pq.read_table(out).to_pydict()
        np.testing.assert_array_equal(np.array([table[r] for r in BOOK.rule_names]).T, expected)


def test_score_usage_errors_exit_2(tmp_path, capsys):
    _world_npz(tmp_path / "w.npz")
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--per-state", str(tmp_path / "x.csv")]) == 2
    assert "--per-state writes .npz or .parquet" in capsys.readouterr().err
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--out", str(tmp_path / "o.parquet")]) == 2
    assert main(["score", "rules/paper.rb", str(tmp_path)]) == 2
    assert "--out scores.parquet" in capsys.readouterr().err
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--threads", "2"]) == 2


def test_score_fused_backend_from_the_cli(tmp_path, capsys):
    pytest.importorskip("numba")
    _world_npz(tmp_path / "w.npz")
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--backend", "fused", "--json"]) == 0
    fused = json.loads(capsys.readouterr().out)
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == fused


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fleet")
    assert main(["fleet", "--logs", "12", "--steps", "60", "--seed", "3", "--logs-per-file", "5",
                 "--out", str(out)]) == 0
    return out


def test_fleet_is_deterministic_under_a_seed(fleet_dir, tmp_path):
    assert main(["fleet", "--logs", "12", "--steps", "60", "--seed", "3", "--logs-per-file", "5",
                 "--out", str(tmp_path)]) == 0
    files = sorted(p.name for p in fleet_dir.glob("*.parquet"))
    assert files == ["fleet-00000.parquet", "fleet-00001.parquet", "fleet-00002.parquet"]
    for name in files:
        assert (fleet_dir / name).read_bytes() == (tmp_path / name).read_bytes()
    assert main(["fleet", "--logs", "12", "--steps", "60", "--seed", "4", "--logs-per-file", "5",
                 "--out", str(tmp_path / "other")]) == 0
    assert (tmp_path / "other" / files[0]).read_bytes() != (fleet_dir / files[0]).read_bytes()


def test_fleet_ego_follows_the_controller(fleet_dir):
    """ego.a of every state is the rule file's controller at that state (the (state, action) pair)."""
    from rulebook.logs import LogFile

    log = LogFile(fleet_dir / "fleet-00000.parquet", BOOK.program)
    for batch in log.batches(1000):
        np.testing.assert_array_equal(batch.world["ego.a"], BOOK.control(batch.world))
        assert np.all(batch.world["ego.v"] >= 0)


def test_fleet_then_score_writes_one_row_per_log(fleet_dir, tmp_path, capsys):
    out = tmp_path / "A.parquet"
    assert main(["score", "rules/paper.rb", str(fleet_dir), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["logs"] == 12 and summary["states"] == 720 and summary["files"] == 3
    table = pq.read_table(out)
    assert table.column_names == ["log_id", *BOOK.rule_names]
    assert sorted(table.column("log_id").to_pylist()) == [f"s3-{i:06d}" for i in range(12)]
    assert summary["ranking"] == table.column("log_id").to_pylist()
    # a rerun finds the work done... and writes the same file again
    again = tmp_path / "B.parquet"
    assert main(["score", "rules/paper.rb", str(fleet_dir), "--out", str(again), "--batch-size", "17"]) == 0
    assert again.read_bytes() == out.read_bytes()


def test_fleet_refuses_a_schema_it_does_not_model(tmp_path, capsys):
    assert main(["fleet", "--logs", "2", "--steps", "3", "--rules", "rules/examples/headway.rb",
                 "--out", str(tmp_path)]) == 2
    assert "random-traffic model writes" in capsys.readouterr().err
    assert main(["fleet", "--logs", "0", "--steps", "3", "--out", str(tmp_path)]) == 2


def _episodes_npz(path):
    """interstate.rb's world as a batch of 3 realizations (episode ids 3, 5, 7), R_G1 following ids."""
    from tests.rulebook.test_logs_temporal import as_one_world, interstate_world

    world = as_one_world([("a", interstate_world(30)), ("b", interstate_world(20, seed=1)),
                          ("c", interstate_world(5, seed=2))])
    world["time.episode"] = world["time.episode"] * 2 + 3
    np.savez(path, **world)
    return world


def test_score_npz_of_several_episodes_prints_each_episode(tmp_path, capsys):
    """A world with `time.episode`: per episode x rule, each rule's total over that realization alone
    (equal to book.episode_totals), in the table and under `episodes` in --json."""
    book = rulebook.load("rules/examples/interstate.rb", verify=False)
    world = _episodes_npz(tmp_path / "w.npz")
    expected = book.episode_totals(world)
    assert expected.shape == (3, 4) and (expected[:, 0] > 0).sum() >= 1 and len(set(expected[:, 3])) == 3
    assert main(["score", "rules/examples/interstate.rb", str(tmp_path / "w.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["episode"] for e in out["episodes"]] == [3, 5, 7]
    assert [e["states"] for e in out["episodes"]] == [30, 20, 5]
    for e, row in enumerate(out["episodes"]):
        assert [row["totals"][name] for name in book.rule_names] == expected[e].tolist()
    scores = book.score(world)
    assert out["totals"]["R_G1"] == scores[:, 0].sum()  # the batch's totals stay as they were
    assert main(["score", "rules/examples/interstate.rb", str(tmp_path / "w.npz")]) == 0
    text = capsys.readouterr().out
    assert "per episode" in text and "3 episodes" in text
    lines = [line for line in text.splitlines() if line.strip("│ ").startswith(("3 ", "5 ", "7 "))]
    assert len(lines) == 3 and f"{expected[1, 3]:.6g}" in lines[1]


def test_score_npz_without_episodes_has_no_episode_output(tmp_path, capsys):
    _world_npz(tmp_path / "w.npz")
    assert main(["score", "rules/paper.rb", str(tmp_path / "w.npz"), "--json"]) == 0
    assert "episodes" not in json.loads(capsys.readouterr().out)


def test_score_npz_with_a_bad_time_axis_exits_2(tmp_path, capsys):
    world = _episodes_npz(tmp_path / "w.npz")
    world["time.episode"][10] = 99
    np.savez(tmp_path / "bad.npz", **world)
    assert main(["score", "rules/examples/interstate.rb", str(tmp_path / "bad.npz")]) == 2
    assert "`time.episode` is not sorted: row 11" in capsys.readouterr().err
