"""The Ray Data engine gives the local engine's output files bit for bit (totals and --per-state), on a local
Ray with 2 CPUs (one ray.init for the module), with batches small enough that logs are cut across batches;
a worker always holds whole files (so whole logs), and checks order across batches as the local engine."""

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


def test_per_state_with_ray_equals_local_byte_for_byte(local_ray, fleet, tmp_path):
    local, local_states = tmp_path / "local.parquet", tmp_path / "local_states.parquet"
    logs.score_logs(BOOK, [fleet], local, per_state=local_states, batch_size=333)
    distributed, ray_states = tmp_path / "ray.parquet", tmp_path / "ray_states.parquet"
    logs.score_logs(BOOK, [fleet], distributed, engine="ray", per_state=ray_states, batch_size=333)
    assert ray_states.read_bytes() == local_states.read_bytes()
    assert distributed.read_bytes() == local.read_bytes()
    import pyarrow.parquet as pq

    rows = pq.read_table(ray_states)
    assert rows.num_rows == 24 * 150 and rows.column_names == ["log_id", "t", *BOOK.rule_names]


def test_per_state_rows_travel_in_chunks_and_come_back_in_order(local_ray, fleet, tmp_path, monkeypatch):
    """A file's per-state rows leave the worker in chunks (no one object near Arrow's 2 GiB limit); with
    chunks of 4 KiB the fleet's files send many each, and the file is still the local engine's, byte for byte."""
    from rulebook import ray_engine

    local_states = tmp_path / "local_states.parquet"
    logs.score_logs(BOOK, [fleet], tmp_path / "local.parquet", per_state=local_states, batch_size=50)
    received = []
    real = ray_engine._ipc_tables
    monkeypatch.setattr(ray_engine, "STATES_CHUNK_BYTES", 4096)
    monkeypatch.setattr(ray_engine, "_ipc_tables", lambda data: received.append(len(data)) or real(data))
    ray_states = tmp_path / "ray_states.parquet"
    logs.score_logs(BOOK, [fleet], tmp_path / "ray.parquet", engine="ray", per_state=ray_states, batch_size=50)
    assert ray_states.read_bytes() == local_states.read_bytes()
    chunks = [n for n in received if n > 0]
    assert len(chunks) > 2 * len(logs.log_files([fleet])) + 1  # several chunks per file, plus the totals rows


def test_a_worker_sends_each_chunk_while_it_is_still_reading_the_file(fleet, monkeypatch):
    """The worker's generator yields a file's first per-state chunk before it has scored the file's later
    batches (it holds at most one chunk, not a file's worth); the chunks and totals it sends are the local
    engine's. Called without Ray: the callable class is plain Python."""
    import numpy as np
    import pyarrow as pa

    from rulebook import ray_engine

    path = logs.log_files([fleet])[0]  # 8 logs x 150 states, read 50 rows at a time: 24 batches
    scored = []
    real = logs.score_batch
    monkeypatch.setattr(logs, "score_batch", lambda *a, **k: scored.append(1) or real(*a, **k))
    scorer = ray_engine._FileScorer(BOOK.program, BOOK.params, "numpy", None, 50, True, chunk_bytes=4096)
    rows = scorer({ray_engine.INDEX: np.array([7]), ray_engine.PATH: np.array([str(path)], dtype=object)})
    first = next(rows)
    assert first[ray_engine.SEQ][0] == 0 and first[ray_engine.STATES][0] and not first[ray_engine.TOTALS][0]
    assert 0 < len(scored) < 24  # the file's later batches are not read yet
    rest = list(rows)
    assert len(scored) == 24 and len(rest) > 2
    assert [int(r[ray_engine.SEQ][0]) for r in [first, *rest]] == list(range(len(rest) + 1))
    states = [t for r in [first, *rest[:-1]] for t in ray_engine._ipc_tables(r[ray_engine.STATES][0])]
    local = []
    totals = logs.score_file(BOOK, path, 50,
                             per_state=lambda b, s: local.append(logs.states_table(b, s, BOOK.rule_names)))
    assert [t.equals(u) for t, u in zip(states, local)] == [True] * len(local) and len(states) == len(local)
    (sent,) = ray_engine._ipc_tables(rest[-1][ray_engine.TOTALS][0])
    assert sent.equals(pa.table(totals.to_columns()))


def test_the_driver_writes_each_chunk_as_it_arrives(local_ray, fleet, tmp_path, monkeypatch):
    """The driver gets a file's per-state chunks one event at a time, before the file's totals, and has
    written the previous chunk into the file's open part before it takes the next: it never holds a file's
    rows. The output is still the local engine's, byte for byte."""
    from rulebook import ray_engine

    local_states = tmp_path / "local_states.parquet"
    logs.score_logs(BOOK, [fleet], tmp_path / "local.parquet", per_state=local_states, batch_size=50)
    monkeypatch.setattr(ray_engine, "STATES_CHUNK_BYTES", 4096)
    out = tmp_path / "ray.parquet"
    events, open_parts = [], []
    real = ray_engine.score_files_ray

    def spy(*args, **kwargs):
        for index, kind, payload in real(*args, **kwargs):
            if kind == "states" and events.count((index, "states")) >= 1:  # the previous chunk is written by now
                open_parts.append(len(list(out.with_name(out.name + ".partial").glob("*.states.parquet.tmp"))))
            events.append((index, kind))
            yield index, kind, payload

    monkeypatch.setattr(ray_engine, "score_files_ray", spy)
    ray_states = tmp_path / "ray_states.parquet"
    logs.score_logs(BOOK, [fleet], out, engine="ray", per_state=ray_states, batch_size=50)
    assert ray_states.read_bytes() == local_states.read_bytes()
    for index in {i for i, _ in events}:
        mine = [k for i, k in events if i == index]
        assert mine[-1] == "totals" and mine.count("totals") == 1 and mine.count("states") > 2
    assert open_parts and min(open_parts) >= 1


def test_a_worker_checks_time_order_across_batches(local_ray, tmp_path):
    """t falls back between two batches of one log (batch_size 3): the worker scores the whole file and
    refuses it naming the row, as the local engine does (Ray's wrapping is taken off the error)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = logs.table_from_world(BOOK.program, _world(), "a")  # (the writer itself refuses unsorted t)
    t = pa.array([0.0, 0.1, 0.2, 0.15, 0.3, 0.4, 0.5, 0.6])
    table = table.set_column(table.schema.get_field_index("t"), "t", t)
    pq.write_table(table, tmp_path / "unsorted.parquet")
    with pytest.raises(logs.LogError) as local:
        logs.score_logs(BOOK, [tmp_path / "unsorted.parquet"], tmp_path / "o.parquet", batch_size=3)
    with pytest.raises(logs.LogError) as distributed:
        logs.score_logs(BOOK, [tmp_path / "unsorted.parquet"], tmp_path / "o.parquet", engine="ray", batch_size=3)
    assert type(distributed.value) is logs.LogError
    assert "row 3, log `a`" in str(local.value) and "does not increase" in str(local.value)
    assert str(distributed.value).endswith(str(local.value).split(": column")[1])


def test_a_worker_gets_whole_files(local_ray, fleet, tmp_path, monkeypatch):
    """Each work item is one file and each file is scored by one call: its logs are never split."""
    from rulebook import ray_engine

    seen = []
    real = ray_engine.score_files_ray

    def spy(book, files, indices, *args, **kwargs):
        for item in real(book, files, indices, *args, **kwargs):
            if item[1] == "totals":
                seen.append(item[0])
            yield item

    monkeypatch.setattr(ray_engine, "score_files_ray", spy)
    summary = logs.score_logs(BOOK, [fleet], tmp_path / "o.parquet", engine="ray", batch_size=50)
    assert sorted(seen) == [0, 1, 2]  # 3 files of 8 logs: one result per file, with all of its logs
    assert summary.logs == 24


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


def test_temporal_rules_with_ray_equal_local_byte_for_byte(local_ray, tmp_path):
    """interstate.rb (R_G1 follows vehicles by `obj.id`) on 3 files of whole logs, logs cut across read
    batches: Ray's totals and --per-state files equal the local engine's, byte for byte."""
    from tests.rulebook.test_logs_temporal import INTERSTATE, interstate_world, write

    for f in range(3):
        write(tmp_path / f"in{f}.parquet", INTERSTATE,
              [(f"f{f}l{i}", interstate_world(n, seed=10 * f + i)) for i, n in enumerate([40, 1, 25, 60])])
    inputs = sorted(tmp_path.glob("in*.parquet"))
    out = {}
    for engine in ("local", "ray"):
        out[engine] = (tmp_path / f"{engine}.parquet", tmp_path / f"{engine}_states.parquet")
        logs.score_logs(INTERSTATE, inputs, out[engine][0], engine=engine, per_state=out[engine][1], batch_size=17)
    assert out["ray"][0].read_bytes() == out["local"][0].read_bytes()
    assert out["ray"][1].read_bytes() == out["local"][1].read_bytes()


def test_the_cli_contract_local_and_ray_give_equal_files(local_ray, fleet, tmp_path):
    """`rulebook score rules/paper.rb DIR --out A.parquet` and the same with `--engine ray`."""
    from rulebook.cli import main

    assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / "A.parquet")]) == 0
    assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / "B.parquet"), "--engine", "ray",
                 "--backend", "fused"]) == 0
    assert (tmp_path / "A.parquet").read_bytes() == (tmp_path / "B.parquet").read_bytes()
    for name, engine in (("C", "local"), ("D", "ray")):  # --per-state through the CLI, both engines
        assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / f"{name}.parquet"), "--engine",
                     engine, "--backend", "fused", "--per-state", str(tmp_path / f"{name}_states.parquet")]) == 0
    assert (tmp_path / "C_states.parquet").read_bytes() == (tmp_path / "D_states.parquet").read_bytes()
    assert (tmp_path / "D.parquet").read_bytes() == (tmp_path / "B.parquet").read_bytes()


def test_address_connects_to_a_running_cluster(fleet, tmp_path):
    """`--address HOST:PORT` scores on a cluster started beforehand (`ray start --head`, 2 CPUs, here),
    in a fresh process; the output equals the local engine's. An address only connects (Ray never starts
    a cluster of its own for one), so success means the head was used."""
    import os
    import shutil
    import signal
    import socket
    import subprocess
    import tempfile
    import time
    from pathlib import Path

    from rulebook.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root), "RAY_USAGE_STATS_ENABLED": "0"}
    ray_bin = Path(sys.executable).with_name("ray")
    temp = tempfile.mkdtemp(prefix="rbray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    head = subprocess.Popen([str(ray_bin), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
                             "--include-dashboard=false", f"--temp-dir={temp}", "--node-ip-address=127.0.0.1"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:  # the head's GCS listens once it is up
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        else:
            pytest.fail("ray start --head did not come up within 60 s")
        out = tmp_path / "B.parquet"
        run = subprocess.run([sys.executable, "-m", "rulebook.cli", "score", "rules/paper.rb", str(fleet), "--out",
                              str(out), "--engine", "ray", "--address", f"127.0.0.1:{port}"], cwd=root, env=env,
                             capture_output=True, text=True, timeout=240)
        assert run.returncode == 0, run.stderr[-2000:]
    finally:
        os.killpg(head.pid, signal.SIGTERM)  # the head and the processes it started (its own session)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)
    assert main(["score", "rules/paper.rb", str(fleet), "--out", str(tmp_path / "A.parquet")]) == 0
    assert out.read_bytes() == (tmp_path / "A.parquet").read_bytes()
