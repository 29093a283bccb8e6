"""The distributed engine of `rulebook score --engine ray`: Ray Data over the same scorer as the local one.

Data flow: a Ray Dataset of log files (`ray.data.from_items`: index and path) -> `map_batches(_FileScorer,
batch_size=1, batch_format="numpy")` (a callable class: each worker builds the Rulebook and compiles its
backend once, then scores each file it is given with the local engine's `logs.scored_batches`, row
groups streamed in batches of `--batch-size` rows) -> per file, its exact per-log totals and, with --per-state,
its per-state record batches (Arrow IPC bytes through Ray's object store) -> the driver writes the same
partial files as the local engine -> the local engine's merge and writer.

The unit of work is a whole file, not a block of rows (`ray.data.read_parquet` cuts files into blocks that
carry no row numbers). A log lives in one file (`rulebook fleet` writes it so, and `score_logs` refuses a
log found in two files), so:
- a worker always holds whole logs: temporal rules are given each log whole (`scored_batches` cuts
  its batches at log boundaries for them), and the order of `t` is checked across batches exactly as
  by the local engine;
- per-state rows come back in file order, cut into the same batches: the --per-state file equals the
  local engine's byte for byte, as does the totals file (each log's total is an exact sum rounded once,
  `logs.exact_sums`).
Parallelism is therefore over files (the fleet writer puts 50 logs in a file by default); one huge log is
scored by one worker, in bounded memory: its per-state rows, when asked for, leave the worker in chunks
of about 64 MiB (`STATES_CHUNK_BYTES`), each its own result row sent as soon as it is full (the worker
holds at most one chunk), so no object nears Arrow's 2 GiB limit on a binary column; the driver writes
each chunk to the file's per-state part as it arrives (one held back only while an earlier one of the
same file is still on its way).
Ray is an optional extra: pip install 'rulebook-av[ray]'.
"""

from __future__ import annotations

import logging
import pickle
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rulebook.errors import RulebookError
from rulebook.logs import LogError, LogFile, LogTotals, scored_batches, states_schema, states_table

MISSING_RAY = "--engine ray needs Ray Data, which is not installed: pip install 'rulebook-av[ray]'"
INDEX, PATH, TOTALS, STATES, ERROR = "index", "path", "totals", "states", "error"  # work items' and results' columns
SEQ = "seq"  # a result row's place among its file's rows: per-state chunks 0..k-1, then the totals row (seq k)
# Per-state rows leave a worker in chunks of about this many bytes, each its own result row (and block):
# one row holding a whole file's rows would meet Arrow's 2 GiB limit on a binary column (~4e7 states of
# paper.rb). A chunk leaves as soon as it is full, while the worker goes on reading the file.
STATES_CHUNK_BYTES = 64 << 20


def _ipc_bytes(tables: Sequence[Any], schema) -> bytes:
    """Arrow tables as one IPC stream (record batch boundaries kept: the driver writes them as they were)."""
    import pyarrow as pa

    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, schema) as writer:
        for table in tables:
            writer.write_table(table)
    return sink.getvalue().to_pybytes()


def _ipc_tables(data: bytes) -> list:
    import pyarrow as pa

    return [pa.Table.from_batches([b]) for b in pa.ipc.open_stream(pa.py_buffer(data))]


class _FileScorer:
    """One per Ray worker: the rulebook is built (and its backend compiled) once, files scored many times.

    A call yields, per file, its per-state chunks (with --per-state; each at most about `chunk_bytes` of
    Arrow IPC) and then one row with its totals or its error, each row tagged with the file's index and
    its place (`seq`): the driver puts a file's rows back together in order."""

    def __init__(self, program, params, backend: str, threads: int | None, batch_size: int, per_state: bool,
                 chunk_bytes: int = STATES_CHUNK_BYTES):
        from rulebook.api import Rulebook

        self.book = Rulebook(program, params)
        self.backend, self.threads, self.batch_size, self.per_state = backend, threads, batch_size, per_state
        self.chunk_bytes = chunk_bytes

    @staticmethod
    def _row(index: int, seq: int, totals: bytes = b"", states: bytes = b"", error: bytes = b"") -> dict:
        return {INDEX: np.array([index], dtype=np.int64), SEQ: np.array([seq], dtype=np.int64),
                TOTALS: np.array([totals], dtype=object), STATES: np.array([states], dtype=object),
                ERROR: np.array([error], dtype=object)}

    def __call__(self, items: dict[str, np.ndarray]) -> Iterator[dict[str, np.ndarray]]:
        import pyarrow as pa

        schema = states_schema(self.book.rule_names)
        rules, overs = self.book.rule_names, tuple(r.over for r in self.book.rules)
        for index, path in zip(items[INDEX], items[PATH]):
            index = int(index)
            totals = LogTotals(rules, overs)
            pending: list = []  # per-state tables not yet sent
            size = seq = 0
            try:
                for batch, scores in scored_batches(self.book, str(path), self.batch_size, self.backend,
                                                    self.threads):
                    totals.add_batch(batch, scores)
                    if not self.per_state:
                        continue
                    pending.append(states_table(batch, scores, rules))
                    size += pending[-1].nbytes  # a running count: summing the list at every batch is quadratic
                    if size >= self.chunk_bytes:  # sent now, while the rest of the file is still being read
                        yield self._row(index, seq, states=_ipc_bytes(pending, schema))
                        pending, size, seq = [], 0, seq + 1
            except RulebookError as e:  # sent back as data: Ray's own wrapping would keep only its text
                yield self._row(index, -1, error=pickle.dumps(e))
                continue
            if pending:
                yield self._row(index, seq, states=_ipc_bytes(pending, schema))
                seq += 1
            table = pa.table(totals.to_columns())
            yield self._row(index, seq, totals=_ipc_bytes([table], table.schema))


def score_files_ray(book, files: Sequence[Path], indices: Sequence[int], batch_size: int, backend: str,
                    address: str | None, advance: Callable[[int], None], threads: int | None = None,
                    per_state: bool = False, chunk_bytes: int | None = None
                    ) -> Iterator[tuple[int, str, Any]]:
    """The files scored on Ray workers, as events in the order they arrive: `(index, "states", tables)`
    for each per-state chunk of a file (with `per_state`; a file's chunks in their order, so the caller
    can write them as they come), then `(index, "totals", exact per-log totals)` once the file is done.
    Per-state rows travel in chunks of about `chunk_bytes` (None: `STATES_CHUNK_BYTES`, read at the call)."""
    try:
        import ray
        import ray.data
    except ImportError:
        raise LogError(MISSING_RAY) from None
    if not files:
        return
    for f in files:  # schemas are checked on the driver first: a bad file fails before any work is sent
        LogFile(f, book.program)
    if not ray.is_initialized():
        try:
            # address None starts a local Ray; an address is a running cluster's ("HOST:PORT", "auto",
            # "ray://HOST:PORT"): Ray connects to it or fails, it never starts one of its own instead
            ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
        except (ConnectionError, RuntimeError, ValueError) as e:
            if address is None:
                raise
            raise LogError(f"--address {address}: no Ray cluster reached there ({type(e).__name__}: "
                           f"{str(e).strip().splitlines()[0] if str(e).strip() else ''})") from None
    logging.getLogger("ray.data").setLevel(logging.ERROR)  # its per-operator INFO lines would bury ours
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    items = [{INDEX: int(i), PATH: str(Path(f).resolve())} for f, i in zip(files, indices)]
    workers = max(1, min(len(items), int(ray.available_resources().get("CPU", 1))))
    ds = ray.data.from_items(items, override_num_blocks=len(items))  # one block per file: any worker takes any
    chunk_bytes = STATES_CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    scored = ds.map_batches(_FileScorer, batch_size=1, batch_format="numpy", concurrency=(1, workers),
                            fn_constructor_args=(book.program, book.params, backend, threads, batch_size, per_state,
                                                 chunk_bytes))
    rules, overs = book.rule_names, tuple(r.over for r in book.rules)
    sent: dict[int, int] = {}  # per file: how many of its chunks have been passed on (they go in order)
    early: dict[int, dict[int, bytes]] = {}  # chunks that arrived before one with a lower seq
    for part in scored.iter_batches(batch_format="numpy", batch_size=None):
        for index, seq, totals_bytes, states_bytes, error in zip(part[INDEX], part[SEQ], part[TOTALS], part[STATES],
                                                                 part[ERROR]):
            index, seq = int(index), int(seq)
            if error:
                raise pickle.loads(error)  # the worker's LogError / EvaluationError, naming file, log and row
            if not totals_bytes:
                waiting = early.setdefault(index, {})
                waiting[seq] = states_bytes
                next_seq = sent.get(index, 0)
                while next_seq in waiting:  # pass on every chunk whose predecessors are out
                    yield index, "states", _ipc_tables(waiting.pop(next_seq))
                    next_seq += 1
                sent[index] = next_seq
                continue
            (table,) = _ipc_tables(totals_bytes)
            totals = LogTotals.from_columns(rules, overs, table.to_pydict())
            advance(sum(e["states"] for e in totals.logs.values()))
            if sent.pop(index, 0) != seq or early.pop(index, {}):  # the totals row says how many chunks came first
                raise RulebookError(f"ray engine: file {index}'s totals came after its per-state chunks were "
                                    f"incomplete (expected chunks 0..{seq - 1})")
            yield index, "totals", totals
