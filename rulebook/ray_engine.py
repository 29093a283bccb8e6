"""The distributed engine of `rulebook score --engine ray`: Ray Data over the same scorer as the local one.

Data flow: `ray.data.read_parquet(files)` -> `map_batches(_BatchScorer)` (a callable class: each worker
builds the Rulebook and compiles its backend once, then decodes each Arrow batch with the local
engine's decoder and scores it) -> per (log, batch) exact partial totals -> merged on the driver ->
the local engine's writer. Because a log's total is an exact sum rounded once (`logs.exact_sums`),
how Ray cuts files into blocks and batches changes nothing: the output file equals the local
engine's bit for bit. Batches are Arrow ("pyarrow" format) rather than numpy: Ray's numpy format turns
a fixed-size-list column into an object array of per-row arrays (a copy per row); Arrow keeps it one
buffer, decoded zero-copy as in the local engine.

Checks within a batch are the local engine's (types, nulls, NaN, time order inside each log's rows of
the batch); order across batch boundaries is checked by the local engine only.
Ray is an optional extra: pip install 'rulebook-av[ray]'.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rulebook.logs import LOG_ID, TIME, LogError, LogFile, LogTotals, check_batch, score_batch
from rulebook.world import required_fields

MISSING_RAY = "--engine ray needs Ray Data, which is not installed: pip install 'rulebook-av[ray]'"
PATH = "path"  # the column read_parquet(include_paths=True) adds


class _BatchScorer:
    """One per Ray worker: the rulebook is built (and its backend compiled) once, batches scored many times."""

    def __init__(self, program, params, backend: str, threads: int | None):
        from rulebook.api import Rulebook

        self.book = Rulebook(program, params)
        self.backend, self.threads = backend, threads
        self.decoders: dict[str, LogFile] = {}

    def __call__(self, batch) -> dict[str, np.ndarray]:
        import pyarrow as pa

        totals_by_file: dict[str, LogTotals] = {}
        paths = np.asarray(batch.column(PATH).to_numpy(zero_copy_only=False), dtype=object)
        starts = np.concatenate([[0], np.flatnonzero(paths[1:] != paths[:-1]) + 1, [len(paths)]]).astype(int)
        columns = [c for c in batch.schema.names if c != PATH]
        for a, b in zip(starts[:-1], starts[1:]):
            path = str(paths[a])
            part = batch.slice(a, b - a).select(columns)
            if path not in self.decoders:
                self.decoders[path] = LogFile.for_schema(path, self.book.program, part.schema)
            decoder = self.decoders[path]
            decoded = decoder.decode(part)
            check_batch(decoder, decoded, {}, set())
            scores = score_batch(self.book, decoded, self.backend, self.threads, path)
            totals = totals_by_file.setdefault(path, LogTotals(self.book.rule_names,
                                                               tuple(r.over for r in self.book.rules)))
            totals.add(decoded.log_ids, scores, decoded.log_codes, decoded.log_names)
        out: dict[str, list] = {}
        for path, totals in totals_by_file.items():
            cols = totals.to_columns()
            cols[PATH] = np.full(len(cols[LOG_ID]), path, dtype=object)
            for k, v in cols.items():
                out.setdefault(k, []).append(v)
        return pa.table({k: pa.array(np.concatenate(v).tolist()) for k, v in out.items()})


def score_files_ray(book, files: Sequence[Path], indices: Sequence[int], batch_size: int, backend: str,
                    address: str | None, advance: Callable[[int], None], threads: int | None = None
                    ) -> Iterator[tuple[int, LogTotals]]:
    """(index, exact per-log totals) of each file, computed by Ray Data."""
    try:
        import pyarrow.fs
        import ray
        import ray.data
    except ImportError:
        raise LogError(MISSING_RAY) from None
    if not files:
        return
    for f in files:  # schemas are checked on the driver first: a bad file fails before any work is sent
        LogFile(f, book.program)
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    logging.getLogger("ray.data").setLevel(logging.ERROR)  # its per-operator INFO lines would bury ours
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    columns = [LOG_ID, TIME, *required_fields(book.program)]
    ds = ray.data.read_parquet([str(Path(f).resolve()) for f in files], include_paths=True,
                               filesystem=pyarrow.fs.LocalFileSystem()).select_columns([*columns, PATH])
    scored = ds.map_batches(_BatchScorer, batch_format="pyarrow", batch_size=batch_size,
                            fn_constructor_args=(book.program, book.params, backend, threads),
                            concurrency=(1, max(1, int(ray.available_resources().get("CPU", 1)))))
    rules, overs = book.rule_names, tuple(r.over for r in book.rules)
    by_path = {str(Path(f).resolve()): i for f, i in zip(files, indices)}
    merged = {i: LogTotals(rules, overs) for i in indices}
    part: Any  # batch_format="pyarrow": a pyarrow Table (ray types the batch as any of its formats)
    for part in scored.iter_batches(batch_format="pyarrow", batch_size=None):
        cols = part.to_pydict()
        for path in set(cols[PATH]):
            rows = [r for r, p in enumerate(cols[PATH]) if p == path]
            sub = {k: [v[r] for r in rows] for k, v in cols.items() if k != PATH}
            piece = LogTotals.from_columns(rules, overs, sub)
            merged[by_path[path]].merge(piece)
            advance(sum(e["states"] for e in piece.logs.values()))
    yield from merged.items()
