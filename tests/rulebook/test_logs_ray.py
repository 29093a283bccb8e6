"""The Ray Data engine gives the local engine's output file bit for bit, on a local Ray with 2 CPUs
(one ray.init for the module), with batches small enough that logs are cut across batches and workers."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("pyarrow")
ray = pytest.importorskip("ray")

import rulebook  # noqa: E402
from rulebook import logs  # noqa: E402
from rulebook.fleet import FleetConfig, write_fleet  # noqa: E402

BOOK = rulebook.load("rules/paper.rb", verify=False)


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    out = tmp_path_factory.mktemp("fleet")
    write_fleet(FleetConfig(logs=24, steps=150, seed=5, logs_per_file=8), out)
    return out


def test_ray_output_equals_local_bit_for_bit(local_ray, fleet, tmp_path):
    local = tmp_path / "local.parquet"
    logs.score_logs(BOOK, [fleet], local)
    distributed = tmp_path / "ray.parquet"
    summary = logs.score_logs(BOOK, [fleet], distributed, engine="ray", batch_size=333)  # 333: logs are cut
    assert summary.logs == 24 and summary.states == 24 * 150
    assert distributed.read_bytes() == local.read_bytes()


def test_ray_engine_reports_bad_logs_by_name(local_ray, tmp_path):
    import pyarrow.parquet as pq

    table = logs.table_from_world(BOOK.program, {k: v[:4] for k, v in _world().items()}, "a")
    pq.write_table(table.drop_columns(["obj.v"]), tmp_path / "bad.parquet")
    with pytest.raises(logs.LogError, match="missing column"):
        logs.score_logs(BOOK, [tmp_path / "bad.parquet"], tmp_path / "o.parquet", engine="ray")


def test_per_state_with_ray_is_refused_by_name(fleet, tmp_path):
    with pytest.raises(logs.LogError, match="local engine only"):
        logs.score_logs(BOOK, [fleet], tmp_path / "o.parquet", engine="ray", per_state=tmp_path / "s.parquet")


def test_missing_ray_names_the_extra(fleet, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(logs.LogError, match=r"rulebook-av\[ray\]"):
        logs.score_logs(BOOK, [fleet], tmp_path / "o.parquet", engine="ray")


def _world():
    import numpy as np

    rng = np.random.default_rng(0)
    n, m = 8, 2
    return {"ego.v": rng.uniform(0, 20, n), "ego.a": rng.uniform(-6, 2, n), "obj.d": rng.uniform(0, 80, (n, m)),
            "obj.v": rng.uniform(0, 20, (n, m)), "obj.a_brake": rng.uniform(3, 8, (n, m)),
            "obj.vehicle": rng.random((n, m)) < 0.7, "obj.in_path": rng.random((n, m)) < 0.5,
            "obj.valid": rng.random((n, m)) < 0.8}


def test_the_cli_contract_local_and_ray_give_equal_files(local_ray, fleet, tmp_path):
    """`rulebook score rules/paper.rb DIR --out A.parquet` and the same with `--engine ray`."""
    from rulebook.cli import main

    assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / "A.parquet")]) == 0
    assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / "B.parquet"), "--engine", "ray",
                 "--backend", "fused"]) == 0
    assert (tmp_path / "A.parquet").read_bytes() == (tmp_path / "B.parquet").read_bytes()
