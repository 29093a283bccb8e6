"""Parquet logs: the format round-trips worlds, bad logs are refused naming the file, column, log and row,
per-log totals are exact (independent of batching), and scoring resumes after a kill."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.profiles import examples

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

import rulebook  # noqa: E402
from rulebook import ir, logs  # noqa: E402
from rulebook.logs import LogError, LogFile, LogTotals, exact_sums, exact_to_float  # noqa: E402
from rulebook.priority import Comparison  # noqa: E402

BOOK = rulebook.load("rules/paper.rb", verify=False)


def world(n: int, m: int = 3, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"ego.v": rng.uniform(0, 20, n), "ego.a": rng.uniform(-6, 2, n), "obj.d": rng.uniform(-2, 80, (n, m)),
            "obj.v": rng.uniform(-5, 20, (n, m)), "obj.a_brake": rng.uniform(3, 8, (n, m)),
            "obj.vehicle": rng.random((n, m)) < 0.7, "obj.in_path": rng.random((n, m)) < 0.5,
            "obj.valid": rng.random((n, m)) < 0.8}


def write(path, worlds: list[tuple[str, dict]]):
    logs.write_logs(path, BOOK.program, [(i, w, None) for i, w in worlds], row_group_size=64)
    return path


def test_a_world_round_trips_through_parquet(tmp_path):
    w = world(100)
    path = write(tmp_path / "a.parquet", [("x", w)])
    log = LogFile(path, BOOK.program)
    batches = list(log.batches(37))
    assert sum(len(b.t) for b in batches) == 100 and max(len(b.t) for b in batches) <= 37
    for key, value in w.items():
        np.testing.assert_array_equal(np.concatenate([b.world[key] for b in batches]), value)
    assert set(np.concatenate([b.log_ids for b in batches])) == {"x"}
    np.testing.assert_array_equal(np.concatenate([b.t for b in batches]), np.arange(100.0))


def test_float_object_columns_are_read_without_a_copy(tmp_path):
    path = write(tmp_path / "a.parquet", [("x", world(50))])
    batch = next(LogFile(path, BOOK.program).batches(1000))
    d = batch.world["obj.d"]
    assert d.shape == (50, 3) and d.dtype == np.float64
    assert not d.flags.owndata  # a view of Arrow's buffer


def test_npz_worlds_convert(tmp_path):
    for name, seed in (("first", 1), ("second", 2)):
        np.savez(tmp_path / f"{name}.npz", **world(10, seed=seed))
    out = tmp_path / "logs.parquet"
    assert logs.npz_to_parquet(BOOK.program, [tmp_path / "first.npz", tmp_path / "second.npz"], out) == 20
    ids = pq.read_table(out, columns=["log_id"]).column(0).to_pylist()
    assert ids == ["first"] * 10 + ["second"] * 10


# ---------------------------------------------------------------- bad logs


def _table(path, n=6, **changes):
    table = logs.table_from_world(BOOK.program, world(n), np.array(["a"] * (n // 2) + ["b"] * (n - n // 2)),
                                  np.concatenate([np.arange(n // 2), np.arange(n - n // 2)]).astype(float))
    for name, column in changes.items():
        if column is None:
            table = table.drop_columns([name])
        else:
            table = table.set_column(table.schema.get_field_index(name), name, column)
    pq.write_table(table, path)
    return path


def _score_error(tmp_path, path) -> str:
    with pytest.raises(LogError) as e:
        logs.score_logs(BOOK, [path], tmp_path / "out.parquet")
    return str(e.value)


def test_missing_column_is_named(tmp_path):
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", **{"obj.a_brake": None}))
    assert "x.parquet" in msg and "missing column(s) `obj.a_brake`" in msg


def test_wrong_types_are_named(tmp_path):
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", **{"ego.v": pa.array(["fast"] * 6)}))
    assert "column `ego.v` must hold float64, got string" in msg
    lists = pa.array([[1.0, 2.0, 3.0]] * 6, pa.list_(pa.float64()))  # variable-length lists
    msg = _score_error(tmp_path, _table(tmp_path / "y.parquet", **{"obj.d": lists}))
    assert "column `obj.d` must be fixed_size_binary(M * 8)" in msg and "got list<" in msg
    raw = pa.FixedSizeBinaryArray.from_buffers(pa.binary(3), 6, [None, pa.py_buffer(bytes([0, 1, 2] * 6))])
    msg = _score_error(tmp_path, _table(tmp_path / "z.parquet", **{"obj.vehicle": raw}))
    assert "column `obj.vehicle`, row 0, log `a`, slot 2: byte 2 is not a bool" in msg
    raw = pa.FixedSizeBinaryArray.from_buffers(pa.binary(20), 6, [None, pa.py_buffer(bytes(120))])
    msg = _score_error(tmp_path, _table(tmp_path / "w.parquet", **{"obj.d": raw}))
    assert "20 bytes per row is not a whole number of 8-byte slots" in msg


def test_fixed_size_list_columns_are_read_too(tmp_path):
    """Other tools may write object fields as fixed_size_list<T>[M]: same worlds, slower decoding."""
    w = world(7)
    table = logs.table_from_world(BOOK.program, w, "a")
    for key in [k for k in w if k.startswith("obj.")]:
        flat = pa.array(w[key].reshape(-1))
        table = table.set_column(table.schema.get_field_index(key), key,
                                 pa.FixedSizeListArray.from_arrays(flat, 3))
    pq.write_table(table, tmp_path / "x.parquet")
    batch = next(LogFile(tmp_path / "x.parquet", BOOK.program).batches(100))
    for key, value in w.items():
        np.testing.assert_array_equal(batch.world[key], value)


def test_nan_in_a_valid_slot_names_column_log_and_row(tmp_path):
    d = world(6)["obj.d"]
    v = world(6)["obj.valid"]
    i, j = np.argwhere(v)[-1]
    d[i, j] = np.nan
    col = pa.FixedSizeListArray.from_arrays(pa.array(d.reshape(-1)), 3)
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", **{"obj.d": col}))
    assert f"column `obj.d`, row {i}, log `b`" in msg and f"slot {j}" in msg and "NaN" in msg


def test_nan_in_a_padded_slot_is_fine(tmp_path):
    w = world(6)
    w["obj.valid"][0, 0] = False
    w["obj.d"][0, 0] = np.nan
    d = pa.FixedSizeListArray.from_arrays(pa.array(w["obj.d"].reshape(-1)), 3)
    valid = pa.FixedSizeListArray.from_arrays(pa.array(w["obj.valid"].reshape(-1)), 3)
    path = _table(tmp_path / "x.parquet", **{"obj.d": d, "obj.valid": valid})
    summary = logs.score_logs(BOOK, [path], tmp_path / "out.parquet")
    assert summary.logs == 2 and summary.states == 6


def test_unsorted_time_names_log_and_row(tmp_path):
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", t=pa.array([0.0, 2.0, 1.0, 0.0, 1.0, 2.0])))
    assert "column `t`, row 2, log `a`" in msg and "does not increase" in msg


def test_a_log_split_in_two_runs_is_refused(tmp_path):
    ids = pa.array(["a", "a", "b", "b", "a", "a"])
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", log_id=ids, t=pa.array([0.0, 1, 0, 1, 2, 3])))
    assert "row 4, log `a`" in msg and "contiguous" in msg


def test_nulls_are_refused(tmp_path):
    msg = _score_error(tmp_path, _table(tmp_path / "x.parquet", **{"ego.a": pa.array([0.0, None, 1, 1, 1, 1])}))
    assert "column `ego.a`, row 1, log `a`: null value" in msg


def test_a_file_that_is_not_parquet(tmp_path):
    (tmp_path / "x.parquet").write_bytes(b"")
    assert "not a Parquet log file" in _score_error(tmp_path, tmp_path / "x.parquet")
    with pytest.raises(LogError, match="no such file"):
        logs.score_logs(BOOK, [tmp_path / "nope.parquet"], tmp_path / "out.parquet")
    (tmp_path / "sub").mkdir()
    with pytest.raises(LogError, match=r"no \*.parquet log files"):
        logs.score_logs(BOOK, [tmp_path / "sub"], tmp_path / "out.parquet")


def test_an_empty_log_file_scores_to_no_rows(tmp_path):
    """A file with the schema and no rows holds no logs: documented as contributing nothing."""
    table = logs.table_from_world(BOOK.program, world(4), "a").slice(0, 0)
    pq.write_table(table, tmp_path / "empty.parquet")
    write(tmp_path / "full.parquet", [("z", world(5))])
    summary = logs.score_logs(BOOK, [tmp_path / "empty.parquet", tmp_path / "full.parquet"], tmp_path / "o.parquet")
    assert summary.logs == 1 and summary.states == 5
    assert pq.read_table(tmp_path / "o.parquet").num_rows == 1


def test_a_log_in_two_files_is_refused(tmp_path):
    write(tmp_path / "a.parquet", [("same", world(3))])
    write(tmp_path / "b.parquet", [("same", world(3))])
    with pytest.raises(LogError, match="log `same` is in two files"):
        logs.score_logs(BOOK, [tmp_path], tmp_path / "out.parquet")


# ---------------------------------------------------------------- totals, ranking, streaming


@settings(max_examples=examples(2), deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=0, max_size=60),
       st.integers(1, 7))
def test_exact_sums_are_correctly_rounded_whatever_the_batching(values, pieces):
    """Summing in any number of batches gives the correctly rounded exact sum (rational arithmetic's),
    which is math.fsum's wherever fsum does not overflow in an intermediate step."""
    from fractions import Fraction

    arr = np.array(values, dtype=np.float64)
    total = 0
    for chunk in np.array_split(arr, pieces):
        sums, pos, neg = exact_sums(np.zeros(len(chunk), dtype=np.int64), 1, chunk)
        assert not pos[0] and not neg[0]
        total += sums[0]
    exact = sum((Fraction(v) for v in values), Fraction(0))
    try:
        expected = float(exact)
    except OverflowError:
        expected = math.inf if exact > 0 else -math.inf
    assert exact_to_float(total, False, False) == expected
    with contextlib.suppress(OverflowError):  # fsum may overflow in an intermediate step
        assert expected == math.fsum(values)


def test_exact_sums_of_infinities():
    sums, pos, neg = exact_sums(np.array([0, 0, 1, 1]), 2, np.array([np.inf, 1.0, np.inf, -np.inf]))
    assert exact_to_float(sums[0], pos[0], neg[0]) == math.inf
    assert math.isnan(exact_to_float(sums[1], pos[1], neg[1]))


def test_totals_equal_the_realization_totals_of_each_log(tmp_path):
    worlds = [(f"log{i}", world(40 + i, seed=i)) for i in range(5)]
    path = write(tmp_path / "a.parquet", worlds)
    for batch_size in (7, 64, 10_000):
        out = tmp_path / f"out{batch_size}.parquet"
        logs.score_logs(BOOK, [path], out, batch_size=batch_size)
        table = pq.read_table(out).to_pydict()
        assert list(table) == ["log_id", *BOOK.rule_names]
        for log_id, w in worlds:
            row = table["log_id"].index(log_id)
            per_state = BOOK.score(w)
            expected = [math.fsum(per_state[:, k]) if r.over == "sum" else per_state[:, k].max()
                        for k, r in enumerate(BOOK.rules)]
            assert [table[name][row] for name in BOOK.rule_names] == expected
    assert pq.read_table(tmp_path / "out7.parquet").equals(pq.read_table(tmp_path / "out10000.parquet"))


def test_ranking_is_consistent_with_compare(tmp_path):
    """Rows are a linear extension of the rulebook's order: a log better than another comes first."""
    worlds = [(f"log{i}", world(int(n), seed=i)) for i, n in enumerate(np.random.default_rng(3).integers(1, 30, 25))]
    path = write(tmp_path / "a.parquet", worlds)
    logs.score_logs(BOOK, [path], tmp_path / "out.parquet")
    table = pq.read_table(tmp_path / "out.parquet").to_pydict()
    totals = [np.array([table[r][i] for r in BOOK.rule_names]) for i in range(len(table["log_id"]))]
    better = 0
    for i in range(len(totals)):
        for j in range(len(totals)):
            if BOOK.compare(totals[i], totals[j], tol=0) == Comparison.BETTER:
                assert i < j, (table["log_id"][i], table["log_id"][j])
                better += 1
    assert better > 0


def test_per_state_rows(tmp_path):
    worlds = [("a", world(9, seed=1)), ("b", world(4, seed=2))]
    path = write(tmp_path / "a.parquet", worlds)
    logs.score_logs(BOOK, [path], tmp_path / "out.parquet", per_state=tmp_path / "states.parquet", batch_size=5)
    states = pq.read_table(tmp_path / "states.parquet").to_pydict()
    assert states["log_id"] == ["a"] * 9 + ["b"] * 4
    expected = np.concatenate([BOOK.score(w) for _, w in worlds])
    np.testing.assert_array_equal(np.array([states[r] for r in BOOK.rule_names]).T, expected)


def test_memory_is_bounded_by_the_batch_size_not_the_log(tmp_path):
    """One huge log: decoding it in batches keeps the working set to a few batches."""
    import tracemalloc

    big = world(50_000, m=8)
    path = write(tmp_path / "big.parquet", [("huge", big)])
    tracemalloc.start()
    logs.score_logs(BOOK, [path], tmp_path / "out.parquet", batch_size=2048)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    size = sum(v.nbytes for v in big.values())
    assert peak < size / 4, f"peak {peak / 2**20:.1f} MiB for a {size / 2**20:.1f} MiB log"


def test_a_killed_run_resumes_and_gives_the_same_file(tmp_path, monkeypatch):
    for i in range(3):
        write(tmp_path / f"in{i}.parquet", [(f"log{i}{k}", world(20, seed=10 * i + k)) for k in range(3)])
    inputs = sorted(tmp_path.glob("in*.parquet"))
    logs.score_logs(BOOK, inputs, tmp_path / "clean.parquet")

    calls = []
    real = logs.score_file

    def dies_on_third_file(*args, **kwargs):
        calls.append(args[1])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(logs, "score_file", dies_on_third_file)
    with pytest.raises(KeyboardInterrupt):
        logs.score_logs(BOOK, inputs, tmp_path / "out.parquet")
    assert not (tmp_path / "out.parquet").exists()  # no half-written output
    monkeypatch.setattr(logs, "score_file", real)
    summary = logs.score_logs(BOOK, inputs, tmp_path / "out.parquet")
    assert summary.skipped == 2
    assert (tmp_path / "out.parquet").read_bytes() == (tmp_path / "clean.parquet").read_bytes()
    assert not (tmp_path / "out.parquet.partial").exists()


def test_resume_state_is_dropped_when_the_rules_change(tmp_path, monkeypatch):
    path = write(tmp_path / "a.parquet", [("x", world(10))])
    work = tmp_path / "out.parquet.partial"
    work.mkdir()
    (work / "manifest.json").write_text('{"config": "something else", "done": {}}')
    summary = logs.score_logs(BOOK.with_params({"a_brake": 2.0}), [path], tmp_path / "out.parquet")
    assert summary.skipped == 0


def test_log_totals_columns_round_trip():
    totals = LogTotals(("r1", "r2"), ("sum", "max"))
    totals.add(np.array(["a", "b", "a"], dtype=object), np.array([[1e-300, 2.0], [np.inf, 1.0], [1e300, 5.0]]))
    back = LogTotals.from_columns(("r1", "r2"), ("sum", "max"), totals.to_columns())
    assert back.totals("a") == totals.totals("a") == [1e300, 5.0]
    assert back.totals("b") == [math.inf, 1.0]


def test_resume_with_the_inputs_in_another_order(tmp_path, monkeypatch):
    """Finished inputs are recognised by what they are, not by their position in the argument list."""
    for i in range(3):
        write(tmp_path / f"in{i}.parquet", [(f"log{i}", world(10, seed=i))])
    inputs = sorted(tmp_path.glob("in*.parquet"))
    logs.score_logs(BOOK, inputs, tmp_path / "clean.parquet", per_state=tmp_path / "clean-states.parquet")
    real = logs.score_file
    calls = []

    def dies_on_second_file(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(logs, "score_file", dies_on_second_file)
    with pytest.raises(KeyboardInterrupt):
        logs.score_logs(BOOK, inputs, tmp_path / "out.parquet", per_state=tmp_path / "states.parquet")
    monkeypatch.setattr(logs, "score_file", real)
    summary = logs.score_logs(BOOK, inputs[::-1], tmp_path / "out.parquet", per_state=tmp_path / "states.parquet")
    assert summary.skipped == 1
    assert (tmp_path / "out.parquet").read_bytes() == (tmp_path / "clean.parquet").read_bytes()
    states = pq.read_table(tmp_path / "states.parquet").to_pydict()
    assert sorted(set(states["log_id"])) == ["log0", "log1", "log2"] and len(states["log_id"]) == 30


def test_one_file_holds_one_number_of_slots(tmp_path):
    with pytest.raises(LogError, match="has 5 object slots, the file's earlier logs 3"):
        write(tmp_path / "a.parquet", [("x", world(4, m=3)), ("y", world(4, m=5))])
    assert not (tmp_path / "a.parquet").exists()


def test_decoding_a_table_with_no_rows(tmp_path):
    table = logs.table_from_world(BOOK.program, world(3), "a").slice(0, 0)
    decoder = LogFile.for_schema("mem", BOOK.program, table.schema)
    batch = decoder.decode(table)
    assert batch.world["obj.d"].shape == (0, 3) and len(batch.log_ids) == 0


def test_temporal_rules_on_logs_read_each_logs_time_axis(tmp_path):
    """A `prev` rule (through a def) is scored per log with the log's time axis, not state by state: its
    per-state rows equal book.score of each log with `time.t` (tests/rulebook/test_logs_temporal.py has
    the rest); the rules without temporal operators keep their values."""
    worlds = [("a", world(20)), ("b", world(9, seed=4))]
    path = write(tmp_path / "a.parquet", worlds)
    text = Path("rules/paper.rb").read_text().replace("rulebook paper {", "def braked = prev(ego.a) < 0 [m/s^2]\n"
                                                  "rule jerk = if braked and ego.a > 0 [m/s^2] then 1 else 0\n"
                                                  "rulebook paper {").replace("progress\n}", "progress, jerk\n}")
    book = rulebook.loads(text, verify=False)
    assert ir.temporal_rules(book.program) == ["jerk"] and ir.temporal_rules(BOOK.program) == []
    logs.score_logs(book, [path], tmp_path / "out.parquet", per_state=tmp_path / "states.parquet", batch_size=7)
    states = pq.read_table(tmp_path / "states.parquet").to_pydict()
    expected = np.concatenate([book.score({**w, "time.t": np.arange(len(w["ego.v"]), dtype=float)}) for _, w in worlds])
    got = np.array([states[r] for r in book.rule_names]).T
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(got[:, :4], np.concatenate([BOOK.score(w) for _, w in worlds]))
    untimed = np.concatenate([book.score(w) for _, w in worlds])[:, 4]
    assert (got[:, 4] != untimed).any()  # state by state, `prev` would have read no previous state


KMH = """
param v_lim = 36 km/h
world { ego { v: float km/h } object { d: float m } }
rule overspeed = max(0, ego.v - v_lim)
"""


def test_a_field_in_km_h_scores_the_same_from_a_log_as_in_memory(tmp_path):
    """A log holds values in the declared unit, as a world does: 72 km/h over a 36 km/h limit is 10 m/s
    whether the world is scored in memory or written to Parquet and scored from there (the writer once
    stored the SI values and the reader converted them again: 0 from the log)."""
    book = rulebook.loads(KMH)
    w = {"ego.v": np.array([72.0, 30.0, 54.0]), "obj.d": np.zeros((3, 1)), "obj.valid": np.zeros((3, 1), bool)}
    path = tmp_path / "kmh.parquet"
    logs.write_logs(path, book.program, [("x", w, None)])
    np.testing.assert_allclose(book.score(w)[:, 0], [10.0, 0.0, 5.0])
    batch = next(LogFile(path, book.program).batches(100))
    np.testing.assert_array_equal(batch.world["ego.v"], w["ego.v"])
    logs.score_logs(book, [path], tmp_path / "scores.parquet")
    np.testing.assert_allclose(pq.read_table(tmp_path / "scores.parquet").column("overspeed").to_numpy(), [15.0])


def test_a_log_written_in_another_unit_is_refused_naming_both(tmp_path):
    kmh, ms = rulebook.loads(KMH), rulebook.loads(KMH.replace("v: float km/h", "v: float m/s"))
    path = tmp_path / "kmh.parquet"
    logs.write_logs(path, kmh.program, [("x", {"ego.v": np.array([72.0]), "obj.d": np.zeros((1, 1)),
                                               "obj.valid": np.zeros((1, 1), bool)}, None)])
    with pytest.raises(LogError, match=r"`ego.v` was written in km/h, but the rule file declares `ego.v` in m/s"):
        LogFile(path, ms.program)
