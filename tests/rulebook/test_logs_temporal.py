"""Temporal rules on Parquet logs (docs/logs.md, "Temporal rules"): each log is scored whole as one
realization with its time axis, and the per-state rows and per-log totals equal `book.score` /
`book.episode_totals` of the whole file as one world, whatever the batch size; bad time axes and
missing or duplicate object ids are errors naming the file, the column, the row and the log."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

import rulebook  # noqa: E402
from rulebook import logs  # noqa: E402
from rulebook.api import Rulebook  # noqa: E402
from rulebook.errors import EvaluationError  # noqa: E402
from rulebook.logs import LogError, LogFile  # noqa: E402
from tests.profiles import examples  # noqa: E402
from tests.rulebook.programs import rule_files  # noqa: E402
from tests.rulebook.worlds import worlds  # noqa: E402

INTERSTATE = rulebook.load("rules/examples/interstate.rb", verify=False)
DT = 0.1


def interstate_world(n: int, m: int = 3, seed: int = 0) -> dict:
    """A random interstate trace: ids move between slots and come and go; cut-ins start and stop."""
    rng = np.random.default_rng(seed)
    return {"ego.v": rng.uniform(0, 35, n), "ego.a": rng.uniform(-7, 2, n), "ego.v_lane": np.full(n, 30.0),
            "ego.d_fov": rng.uniform(20, 200, n), "obj.d": rng.uniform(-5, 60, (n, m)),
            "obj.v": rng.uniform(0, 35, (n, m)), "obj.a": rng.uniform(-7, 2, (n, m)),
            "obj.same_lane": rng.random((n, m)) < 0.6, "obj.cutting_in": rng.random((n, m)) < 0.3,
            "obj.valid": rng.random((n, m)) < 0.8,
            "obj.id": np.array([rng.permutation(m + 2)[:m] for _ in range(n)], dtype=np.int64).reshape(n, m)}


def write(path: Path, book: Rulebook, named: list[tuple[str, dict]], dt: float = DT, row_group_size: int = 16) -> Path:
    logs.write_logs(path, book.program, [(i, w, 3.0 + np.arange(len(w["obj.valid"])) * dt) for i, w in named],
                    row_group_size=row_group_size)
    return path


def as_one_world(named: list[tuple[str, dict]], dt: float = DT) -> dict:
    """The file's logs as one in-memory world: one `time.episode` per log."""
    world = {k: np.concatenate([w[k] for _, w in named]) for k in named[0][1]}
    world["time.t"] = np.concatenate([3.0 + np.arange(len(w["obj.valid"])) * dt for _, w in named])
    world["time.episode"] = np.concatenate([np.full(len(w["obj.valid"]), e) for e, (_, w) in enumerate(named)])
    return world


def score_both(book: Rulebook, path: Path, tmp: Path, batch_size: int, engine: str = "local"):
    out, states = tmp / f"out{batch_size}{engine}.parquet", tmp / f"states{batch_size}{engine}.parquet"
    logs.score_logs(book, [path], out, batch_size=batch_size, per_state=states, engine=engine)
    table = pq.read_table(out).to_pydict()
    rows = pq.read_table(states).to_pydict()
    return table, np.array([rows[r] for r in book.rule_names], dtype=np.float64).reshape(len(book.rule_names), -1).T


def check_equal_in_memory(book: Rulebook, named: list[tuple[str, dict]], table: dict, per_state: np.ndarray,
                          world: dict | None = None) -> None:
    world = as_one_world(named) if world is None else world
    expected = np.asarray(book.score(world))
    np.testing.assert_array_equal(per_state, expected)  # bit for bit
    totals = book.episode_totals(world)
    offsets = np.cumsum([0] + [len(w["obj.valid"]) for _, w in named])
    for e, (log_id, _) in enumerate(named):
        row = table["log_id"].index(log_id)
        got = [table[r][row] for r in book.rule_names]
        # exact per-log sums rounded once (math.fsum), maxima as they are; episode_totals' numpy sum
        # differs from the correctly rounded sum by rounding only
        exact = [math.fsum(expected[offsets[e]:offsets[e + 1], k]) if r.over == "sum"
                 else expected[offsets[e]:offsets[e + 1], k].max() for k, r in enumerate(book.rules)]
        assert got == exact, (log_id, got, exact)
        np.testing.assert_allclose(got, totals[e], rtol=1e-12, atol=0)


@pytest.mark.parametrize("batch_size", [1, 5, 16, 64, 10_000])
@pytest.mark.parametrize("row_group_size", [16, 4096])  # 4096: a row group per log, batches start at logs
def test_interstate_logs_equal_in_memory_scoring_for_any_batch_size(tmp_path, batch_size, row_group_size):
    """R_G1..R_G4 (R_G1 follows each vehicle by `obj.id`), logs of 1 to 60 states (one-state logs
    among them): per-state rows and per-log totals equal book.score / episode_totals of one world."""
    named = [(f"L{i}", interstate_world(n, seed=i)) for i, n in enumerate([30, 1, 60, 7, 1, 1, 45, 2])]
    path = write(tmp_path / "a.parquet", INTERSTATE, named, row_group_size=row_group_size)
    table, per_state = score_both(INTERSTATE, path, tmp_path, batch_size)
    check_equal_in_memory(INTERSTATE, named, table, per_state)
    assert per_state[:, 0].sum() > 0  # R_G1 is violated somewhere: the comparison is not of zeros


def test_the_time_axis_matters_on_logs(tmp_path):
    """A rule with `prev` scores differently with the logs' time axis than state by state (the old
    streaming path would have read no previous state anywhere)."""
    book = rulebook.loads("world { ego { a: float m/s^2 } object { d: float m } }\n"
                          "rule jerk = if prev(ego.a) < 0 [m/s^2] and ego.a > 0 [m/s^2] then 1 else 0\n",
                          verify=False)
    a = np.array([-1.0, 1.0, -1.0, 1.0, 1.0])
    named = [("x", {"ego.a": a, "obj.d": np.zeros((5, 1)), "obj.valid": np.zeros((5, 1), bool)}),
             ("y", {"ego.a": a[::-1].copy(), "obj.d": np.zeros((5, 1)), "obj.valid": np.zeros((5, 1), bool)})]
    path = write(tmp_path / "a.parquet", book, named)
    table, per_state = score_both(book, path, tmp_path, 3)
    np.testing.assert_array_equal(per_state[:, 0], [0, 1, 0, 1, 0, 0, 0, 0, 1, 0])
    assert dict(zip(table["log_id"], table["jerk"])) == {"x": 2.0, "y": 1.0}


@st.composite
def timed_logs(draw, program):
    """A random world (worlds.py; at least one object slot: the format has no 0-byte columns) cut into
    1-4 logs, object ids shuffled between slots."""
    world = draw(worlds(program, max_states=10, max_objects=3).filter(lambda w: w["obj.valid"].shape[1] > 0))
    n, m = world["obj.valid"].shape
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    world["obj.id"] = np.array([rng.permutation(m + 2)[:m] for _ in range(n)], dtype=np.int64).reshape(n, m)
    cuts = [0, *sorted(draw(st.sets(st.integers(1, n - 1), max_size=3)) if n > 1 else []), n]
    return [(f"log{i}", {k: v[a:b] for k, v in world.items()}) for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]


def test_random_temporal_programs_on_logs_equal_in_memory(tmp_path_factory):
    """Random temporal programs (programs.py) on random logs: the log scorer's per-state rows and totals
    equal book.score / episode_totals of the file's data as one world (or both raise the same error)."""

    @settings(max_examples=examples(0.3, minimum=5), deadline=None, suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def check(data):
        text = data.draw(rule_files(temporal=True), label="program")
        book = rulebook.loads(text, verify=False, name="random.rb")
        named = data.draw(timed_logs(book.program), label="logs")
        batch_size = data.draw(st.sampled_from([1, 3, 64]), label="batch size")
        tmp = tmp_path_factory.mktemp("random")
        path = write(tmp / "a.parquet", book, named, dt=0.5, row_group_size=4)
        # the in-memory world is the file's data as read back (the writer stores SI values)
        decoded = LogFile(path, book.program).decode(pq.read_table(path))
        world = {**decoded.world, "time.t": decoded.t,
                 "time.episode": np.repeat(np.arange(len(named)), [len(w["obj.valid"]) for _, w in named])}
        try:
            book.score(world)
        except (EvaluationError, rulebook.WorldError):
            with pytest.raises((EvaluationError, LogError)):
                score_both(book, path, tmp, batch_size)
            return
        table, per_state = score_both(book, path, tmp, batch_size)
        check_equal_in_memory(book, named, table, per_state, world)

    check()


# ---------------------------------------------------------------------------------- errors, by name
def _error(tmp_path, path, book=INTERSTATE, batch_size=4) -> str:
    with pytest.raises(LogError) as e:
        logs.score_logs(book, [path], tmp_path / "out.parquet", batch_size=batch_size)
    return str(e.value)


def test_a_gap_in_t_is_an_error_naming_the_row_and_log(tmp_path):
    named = [("a", interstate_world(6)), ("b", interstate_world(8, seed=1))]
    t = np.r_[np.arange(6) * 0.1, [0, .1, .2, .4, .5, .6, .7, .8]]
    table = logs.table_from_world(INTERSTATE.program, as_one_world(named), np.array(["a"] * 6 + ["b"] * 8), t)
    pq.write_table(table, tmp_path / "gap.parquet")
    msg = _error(tmp_path, tmp_path / "gap.parquet")
    assert "gap.parquet: column `t`, row 9, log `b`: t = 0.4 is 0.2 s after the previous state" in msg
    assert "the file's step is dt = 0.1 s" in msg


def test_logs_of_one_file_share_one_step(tmp_path):
    path = tmp_path / "steps.parquet"
    logs.write_logs(path, INTERSTATE.program, [("a", interstate_world(5), np.arange(5) * 0.1),
                                               ("b", interstate_world(5, seed=1), np.arange(5) * 0.2)])
    assert "column `t`, row 6, log `b`: t = 0.2 is 0.2 s after the previous state, the file's step is dt = 0.1 s" \
        in _error(tmp_path, path)


@pytest.mark.parametrize("t, words", [
    ([0.0, 0.1, 0.1, 0.2, 0.3], "column `t`, row 2, log `a`: t = 0.1 does not increase (previous 0.1)"),
    ([0.0, 0.1, 0.3, 0.2, 0.4], "column `t`, row 3, log `a`: t = 0.2 does not increase (previous 0.3)"),
])
def test_duplicate_or_unsorted_t_names_the_row_and_log(tmp_path, t, words):
    table = logs.table_from_world(INTERSTATE.program, interstate_world(5), "a")
    table = table.set_column(table.schema.get_field_index("t"), "t", pa.array(t))
    pq.write_table(table, tmp_path / "bad.parquet")
    assert words in _error(tmp_path, tmp_path / "bad.parquet", batch_size=2)


def test_a_rule_that_follows_objects_needs_the_obj_id_column(tmp_path):
    """R_G1 follows vehicles through time: without `obj.id` the file is refused before scoring, naming
    the column and the rule; rules that do not follow objects score without it."""
    world = interstate_world(10)
    del world["obj.id"]
    path = write(tmp_path / "noid.parquet", INTERSTATE, [("a", world)])
    assert "obj.id" not in pq.read_schema(path).names
    msg = _error(tmp_path, path)
    assert "noid.parquet: missing column `obj.id`: rule(s) `R_G1` apply a temporal operator to an object" in msg
    ego_only = rulebook.loads("world { ego { a: float m/s^2 } object { d: float m } }\n"
                              "rule jerk = if prev(ego.a) < 0 [m/s^2] and ego.a > 0 [m/s^2] then 1 else 0\n",
                              verify=False)
    path = write(tmp_path / "ego.parquet", ego_only, [("a", {"ego.a": world["ego.a"], "obj.d": world["obj.d"],
                                                             "obj.valid": world["obj.valid"]})])
    logs.score_logs(ego_only, [path], tmp_path / "out.parquet")
    assert pq.read_table(tmp_path / "out.parquet").num_rows == 1


def test_an_id_twice_at_one_state_names_the_row_and_log(tmp_path):
    named = [("a", interstate_world(4)), ("b", interstate_world(6, seed=1))]
    named[1][1]["obj.id"][3] = [7, 7, 1]
    named[1][1]["obj.valid"][3] = True
    path = write(tmp_path / "dup.parquet", INTERSTATE, named)
    assert "dup.parquet: row 7, log `b`: `obj.id` holds id 7 twice at row" in _error(tmp_path, path, batch_size=100)


def test_obj_id_round_trips_and_is_read_only_for_temporal_rules(tmp_path):
    world = interstate_world(12)
    path = write(tmp_path / "a.parquet", INTERSTATE, [("a", world)])
    field = pq.read_schema(path).field("obj.id")
    assert field.type == pa.binary(3 * 8) and field.metadata[b"rulebook.slot_type"] == b"<i8"
    batch = next(LogFile(path, INTERSTATE.program).batches(100))
    np.testing.assert_array_equal(batch.world["obj.id"], world["obj.id"])
    assert "obj.id" in LogFile(path, INTERSTATE.program).columns
    # a rule file without temporal operators reads the columns it read before (its path is unchanged)
    still = rulebook.loads(Path("rules/examples/interstate.rb").read_text().split("rule R_G1")[0]
                           + "rule near over sum = sum(max(0 [m], 10 [m] - o.d) for o in objects)\n", verify=False)
    assert "obj.id" not in LogFile(path, still.program).columns
    with pytest.raises(LogError, match="has no object ids"):
        no_id = dict(world)
        del no_id["obj.id"]
        logs.write_logs(tmp_path / "mixed.parquet", INTERSTATE.program, [("a", world, None), ("b", no_id, None)])


def test_memory_is_bounded_by_the_largest_log_plus_a_batch(tmp_path):
    """Logs of 400 states read 256 rows at a time (row groups end at each log, so a batch often starts
    a new log): whole logs are held a few at a time, so the traced peak stays far below the file's size
    and does not grow with the number of logs (40 -> 160 logs: the file 4x, the peak under 2x)."""
    import tracemalloc

    warm = write(tmp_path / "warm.parquet", INTERSTATE, [("w", interstate_world(20, m=8))])
    logs.score_logs(INTERSTATE, [warm], tmp_path / "out.parquet", batch_size=256)  # compile outside the trace
    peaks, sizes = [], []
    for n_logs in (40, 160):
        named = [(f"L{i}", interstate_world(400, m=8, seed=i)) for i in range(n_logs)]
        path = write(tmp_path / f"many{n_logs}.parquet", INTERSTATE, named, row_group_size=4096)
        sizes.append(sum(v.nbytes for _, w in named for v in w.values()))
        del named
        tracemalloc.start()
        logs.score_logs(INTERSTATE, [path], tmp_path / "out.parquet", batch_size=256)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[0] < sizes[0] / 4, f"peak {peaks[0] / 2**20:.1f} MiB for a {sizes[0] / 2**20:.1f} MiB file"
    assert peaks[1] < 2 * peaks[0], f"peaks {peaks} for files of {sizes} bytes"


def test_npz_worlds_with_a_time_axis_convert_with_their_stamps(tmp_path):
    world = as_one_world([("a", interstate_world(12))])
    np.savez(tmp_path / "timed.npz", **world)
    logs.npz_to_parquet(INTERSTATE.program, [tmp_path / "timed.npz"], tmp_path / "out.parquet")
    table = pq.read_table(tmp_path / "out.parquet")
    np.testing.assert_array_equal(table.column("t").to_numpy(), world["time.t"])
    assert "obj.id" in table.column_names
    two = as_one_world([("a", interstate_world(5)), ("b", interstate_world(4, seed=1))])
    np.savez(tmp_path / "two.npz", **two)
    with pytest.raises(LogError, match="holds 2 realizations"):
        logs.npz_to_parquet(INTERSTATE.program, [tmp_path / "two.npz"], tmp_path / "out2.parquet")
