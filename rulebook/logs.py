"""Fleet logs on disk: the Parquet format, its validation, and streaming them into world arrays.

Data flow: simulator realizations or `.npz` worlds -> `write_logs` / `npz_to_parquet` -> Parquet files
(one row per state) -> `LogFile.batches` (row groups read in bounded batches, columns decoded
zero-copy into the world dict every backend consumes) -> `score_logs` here (`check_batch`, per-state
scores from any backend, exact per-log totals in `LogTotals`) -> scores.parquet, ranked. A rule file
with temporal operators is scored on batches re-cut at log boundaries (`_WholeLogs`), each log one
realization with its time axis (`time.t`, `time.episode`, `obj.id`). The Ray
engine (ray_engine.py) runs the same decoder and scorer on its workers. docs/logs.md is the format's
specification.

The format, one row per state:
  log_id    string (dictionary)                  the realization of the state (a log's rows are contiguous)
  t         float64                              time of the state (s), strictly increasing within a log
  ego.F     float64 | bool | int8 (enum code)     one column per ego field of the schema
  obj.F     fixed_size_binary(M * itemsize)      the M slots' values of field F, little-endian, per row
  obj.valid fixed_size_binary(M)                 the presence mask, one byte (0/1) per slot
  obj.id    fixed_size_binary(M * 8), optional   each slot's object identity (int64), read by temporal rules
A fixed_size_binary column decodes from Parquet as one plain buffer and is viewed as an (N, M) array
without a copy; fixed_size_list<T>[M] columns (other writers) are read too, ~10x slower to decode.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.backends import registry
from rulebook.errors import RulebookError
from rulebook.world import field_scales, required_fields

LOG_ID, TIME = "log_id", "t"
OBJ_ID = "obj.id"  # optional column: the objects' identities, which temporal operators on o.<field> follow
ID_DTYPE = np.dtype("<i8")
FORMAT = "rulebook-log/1"  # in the file's key-value metadata under b"rulebook"
MISSING_PYARROW = "Parquet logs need pyarrow, which is not installed: pip install 'rulebook-av[logs]'"


class LogError(RulebookError, ValueError):
    """A log file that does not fit the format or the rule file's schema; names the file, column, log, row."""


def pyarrow_modules():
    """(pyarrow, pyarrow.parquet), imported on demand: the extra `rulebook-av[logs]`; a LogError naming
    it when it is not installed (the CLI's `score` and `fleet` use this too)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise LogError(MISSING_PYARROW) from None
    return pa, pq


def _arrow_type(ty: ir.Type):
    pa, _ = pyarrow_modules()
    if isinstance(ty, ir.BoolT):
        return pa.bool_()
    if isinstance(ty, ir.EnumT):
        return pa.int8() if len(ty.members) < 128 else pa.int32()
    return pa.float64()


def _slot_dtype(ty: ir.Type) -> np.dtype:
    """The little-endian numpy type of one object slot's value in a fixed_size_binary column."""
    if isinstance(ty, ir.BoolT):
        return np.dtype(np.bool_)
    if isinstance(ty, ir.EnumT):
        return np.dtype("<i1") if len(ty.members) < 128 else np.dtype("<i4")
    return np.dtype("<f8")


def log_schema(program: ir.Program, m: int, object_ids: bool = False):
    """The Arrow schema of a log file for `program`'s world with `m` object slots (and, with
    `object_ids`, the optional `obj.id` column: M little-endian int64 per row).

    Object fields are fixed_size_binary(M * itemsize): each row holds the M slots' values as one
    little-endian array, so a column decodes from Parquet as one plain buffer and becomes an (N, M)
    numpy array without a copy (a fixed_size_list column, also accepted, decodes ~10x slower: Parquet
    stores it as a nested list with repetition levels). The field metadata names the slot type."""
    pa, _ = pyarrow_modules()
    cols = [pa.field(LOG_ID, pa.string(), nullable=False), pa.field(TIME, pa.float64(), nullable=False)]
    units = field_units(program)
    for key, ty in required_fields(program).items():
        unit = {UNIT_KEY: units[key].encode()} if key in units else {}
        if key.startswith("ego."):
            cols.append(pa.field(key, _arrow_type(ty), nullable=False, metadata=unit or None))
        else:
            dt = _slot_dtype(ty)
            cols.append(pa.field(key, pa.binary(m * dt.itemsize), nullable=False,
                                 metadata={b"rulebook.slot_type": dt.str.encode(), b"rulebook.slots": str(m).encode(),
                                           **unit}))
    if object_ids:
        cols.append(pa.field(OBJ_ID, pa.binary(m * ID_DTYPE.itemsize), nullable=False,
                             metadata={b"rulebook.slot_type": ID_DTYPE.str.encode(),
                                       b"rulebook.slots": str(m).encode()}))
    enums = {k: list(t.members) for k, t in required_fields(program).items() if isinstance(t, ir.EnumT)}
    meta = {"format": FORMAT, "objects": m, "enums": enums}
    return pa.schema(cols, metadata={b"rulebook": json.dumps(meta).encode()})


UNIT_KEY = b"rulebook.unit"  # a float column's unit, as the rule file that wrote it declares it


def field_units(program: ir.Program) -> dict[str, str]:
    """World key -> its declared unit as written in the rule file (`km/h`), for the float fields."""
    fields = [(f"ego.{f.name}", f) for f in program.ego] + [(f"obj.{f.name}", f) for f in program.objects]
    return {key: f.unit_text or "1" for key, f in fields if isinstance(f.ty, ir.FloatT)}


def table_from_world(program: ir.Program, world: Mapping[str, Any], log_id: str | np.ndarray, t: Any = None):
    """Logs as an Arrow table: the world dict of a realization (N states, M slots), `t` its times
    (default 0, 1, ..., N-1). This is the function a simulator calls with a realization's world.
    `log_id` may also be one id per state (several logs, each contiguous, `t` increasing within each).
    A world with `obj.id` (N, M) ints gets the optional `obj.id` column (temporal rules follow objects by it)."""
    pa, _ = pyarrow_modules()
    from rulebook.world import validate_world

    checked = validate_world(program, world)  # the same checks as scoring: shapes, types, NaN in valid slots
    n, m = checked["obj.valid"].shape
    times = np.arange(n, dtype=np.float64) if t is None else np.asarray(t, dtype=np.float64)
    ids = np.full(n, str(log_id), dtype=object) if np.ndim(log_id) == 0 else np.asarray(log_id, dtype=object)
    if times.shape != (n,) or ids.shape != (n,):
        raise LogError(f"log `{ids[0] if n else log_id}`: `t` and the log ids must have shape ({n},), "
                       f"got {times.shape} and {ids.shape}")
    same = ids[1:] == ids[:-1]
    if n > 1 and not bool(np.all(np.diff(times)[same] > 0)):
        raise LogError(f"log `{ids[1:][same][np.diff(times)[same] <= 0][0]}`: `t` must increase strictly")
    schema = log_schema(program, m, object_ids=OBJ_ID in checked)
    arrays = [pa.array(ids.astype(str).tolist(), pa.string()), pa.array(times)]
    scales = field_scales(program)
    for f in list(schema)[2:]:
        # A log holds values in the declared unit, as a world does (the reader converts to SI as scoring
        # any world does); `checked` is already in SI, so a field with a non-SI unit is the caller's array.
        values = np.ascontiguousarray(np.asarray(world[f.name], dtype=np.float64) if f.name in scales
                                      else checked[f.name])
        if f.name.startswith("ego."):
            arrays.append(pa.array(values, f.type))
        else:
            raw = np.ascontiguousarray(values.astype(f.metadata[b"rulebook.slot_type"].decode(), copy=False))
            arrays.append(pa.FixedSizeBinaryArray.from_buffers(f.type, n, [None, pa.py_buffer(raw)]))
    return pa.Table.from_arrays(arrays, schema=schema)


def write_logs(path: str | Path, program: ir.Program, logs: Iterable[tuple[str, Mapping[str, Any], Any]],
               row_group_size: int = 1 << 16) -> int:
    """Write realizations `(log_id, world, t or None)` to one Parquet file (atomically); returns rows."""
    _, pq = pyarrow_modules()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    writer, rows, seen = None, 0, set()
    try:
        for log_id, world, t in logs:
            if log_id in seen:
                raise LogError(f"log `{log_id}` given twice: a log's rows must be contiguous")
            seen.add(log_id)
            table = table_from_world(program, world, log_id, t)
            if writer is None:
                writer = pq.ParquetWriter(tmp, table.schema, use_dictionary=[LOG_ID],
                                          write_statistics=[c for c in table.column_names if not c.startswith("obj.")])
            elif table.schema != writer.schema:
                earlier = json.loads(writer.schema.metadata[b"rulebook"])["objects"]
                has_ids = OBJ_ID in table.schema.names
                if has_ids != (OBJ_ID in writer.schema.names):
                    raise LogError(f"log `{log_id}` {'has' if has_ids else 'has no'} object ids (`obj.id`), the "
                                   f"file's earlier logs {'do not' if has_ids else 'do'}; one file holds one schema")
                raise LogError(f"log `{log_id}` has {np.shape(world['obj.valid'])[1]} object slots, the file's "
                               f"earlier logs {earlier}; one file holds one M")
            writer.write_table(table, row_group_size=row_group_size)
            rows += table.num_rows
        if writer is None:
            raise LogError("no logs to write")
        writer.close()
        writer = None
        tmp.replace(path)
    finally:
        if writer is not None:
            writer.close()
        tmp.unlink(missing_ok=True)
    return rows


def npz_to_parquet(program: ir.Program, npz_paths: Iterable[str | Path], out: str | Path) -> int:
    """Convert `.npz` worlds (array names are world keys; an optional `t`, or the time axis `time.t`) into
    one log file, one log per file named by its stem (a world of several `time.episode`s is refused)."""
    from rulebook.cli import load_world_npz

    def logs():
        for p in npz_paths:
            world = load_world_npz(str(p))
            t = world.pop(TIME, None)
            stamps, episodes = world.pop("time.t", None), world.pop("time.episode", None)
            if episodes is not None and len(np.unique(episodes)) > 1:
                raise LogError(f"{p}: holds {len(np.unique(episodes))} realizations (`time.episode`); a .npz "
                               "converts to one log")
            yield Path(p).stem, world, stamps if t is None else t

    return write_logs(out, program, logs())


# ---------------------------------------------------------------- reading


@dataclass(frozen=True)
class Batch:
    """Consecutive rows of one log file: world arrays and, per row, its log."""

    world: dict[str, np.ndarray]
    log_ids: np.ndarray  # (n,) object: the log of each row
    t: np.ndarray  # (n,) float64
    first_row: int  # index in the file of the batch's first row
    log_codes: np.ndarray | None = None  # (n,) int: index into log_names (Parquet's dictionary), if known
    log_names: np.ndarray | None = None


class LogFile:
    """One Parquet log file, checked against a program's schema on open (columns and their types)."""

    def __init__(self, path: str | Path, program: ir.Program, needed: set[str] | None = None):
        pa, pq = pyarrow_modules()
        self.path = str(path)
        self.program = program
        if not Path(path).is_file():
            raise LogError(f"{path}: log file not found")
        try:
            self.file = pq.ParquetFile(path, read_dictionary=[LOG_ID])  # log ids: codes + a small dictionary
        except Exception as e:  # pyarrow raises ArrowInvalid/OSError for a file that is not Parquet
            raise LogError(f"{path}: not a Parquet log file ({type(e).__name__}: {e})") from None
        self.num_rows = self.file.metadata.num_rows
        self._open_schema(self.file.schema_arrow, needed, full_message=True)

    @classmethod
    def for_schema(cls, path: str, program: ir.Program, schema, needed: set[str] | None = None) -> LogFile:
        """A decoder for record batches of `schema` without opening the file (Ray workers get batches)."""
        self = cls.__new__(cls)
        self.path, self.program, self.file, self.num_rows = path, program, None, None
        self._open_schema(schema, needed, full_message=False)
        return self

    def _open_schema(self, schema, needed: set[str] | None, full_message: bool) -> None:
        """The columns to read and their types. A temporal rule file also reads the optional `obj.id`; a
        file without it is refused, naming the column, when a rule follows objects through time."""
        fields = required_fields(self.program)
        self.columns = [LOG_ID, TIME, *(k for k in fields if needed is None or k in needed or k == "obj.valid")]
        missing = [c for c in self.columns if c not in schema.names]
        if missing:
            also = f" (the rule file's world needs {', '.join(fields)})" if full_message else ""
            raise LogError(f"{self.path}: missing column(s) {', '.join(f'`{c}`' for c in missing)}{also}")
        if ir.temporal_rules(self.program):
            if OBJ_ID in schema.names:
                self.columns.append(OBJ_ID)
            else:
                follows = object_following_rules(self.program)
                if follows:
                    raise LogError(f"{self.path}: missing column `{OBJ_ID}`: rule(s) "
                                   f"{', '.join(f'`{n}`' for n in follows)} apply a temporal operator to an "
                                   f"object's fields, which follows each object by its id (`{OBJ_ID}`: "
                                   f"fixed_size_binary(M * 8), M little-endian int64 per row; docs/logs.md)")
        self.m: int | None = None
        self.units = field_units(self.program)  # once per file, not per column
        for key in self.columns:
            self._check_type(key, schema.field(key).type, fields.get(key))
            self._check_unit(key, schema.field(key))

    def decode(self, record, first: int = 0) -> Batch:
        """A record batch (or table) of this file's columns as world arrays."""
        if hasattr(record, "combine_chunks"):  # a Table: one contiguous record batch
            batches = record.combine_chunks().to_batches()
            pa, _ = pyarrow_modules()
            record = batches[0] if batches else pa.RecordBatch.from_pylist([], schema=record.schema)
        return self._decode(record, first)

    def _check_unit(self, key: str, field) -> None:
        """A column written by rulebook records its unit; a log in another unit than the rule file's is
        refused (its numbers would be read in the wrong unit). Columns without the record (other
        writers) are read in the rule file's declared unit, as a world dict is."""
        declared = self.units.get(key)
        written = (field.metadata or {}).get(UNIT_KEY)
        if declared is not None and written is not None and written.decode() != declared:
            raise LogError(f"{self.path}: column `{key}` was written in {written.decode()}, but the rule file "
                           f"declares `{key}` in {declared}: convert the log or declare the field in "
                           f"{written.decode()}")

    def _check_type(self, key: str, ty, field_ty: ir.Type | None) -> None:
        pa, _ = pyarrow_modules()
        where = f"{self.path}: column `{key}`"
        if key == LOG_ID:
            if not (pa.types.is_string(ty) or pa.types.is_large_string(ty) or pa.types.is_integer(ty)
                    or pa.types.is_dictionary(ty)):
                raise LogError(f"{where} must be string (or integer) log ids, got {ty}")
            return
        if key == TIME:
            if not (pa.types.is_floating(ty) or pa.types.is_integer(ty)):
                raise LogError(f"{where} must be float64 times, got {ty}")
            return
        if key == OBJ_ID:
            if pa.types.is_fixed_size_binary(ty) and ty.byte_width % ID_DTYPE.itemsize == 0:
                slots = ty.byte_width // ID_DTYPE.itemsize
            elif pa.types.is_fixed_size_list(ty) and pa.types.is_integer(ty.value_type):
                slots = ty.list_size
            else:
                raise LogError(f"{where} must be fixed_size_binary(M * 8) (M little-endian int64 ids per row) "
                               f"or fixed_size_list<int64>[M], got {ty}")
            if self.m is None:
                self.m = slots
            elif slots != self.m:
                raise LogError(f"{where} has {slots} object slots, other columns {self.m}")
            return
        assert field_ty is not None  # every column but the log id and the time is a world field
        if key.startswith("obj."):
            if pa.types.is_fixed_size_binary(ty):
                itemsize = _slot_dtype(field_ty).itemsize
                if ty.byte_width % itemsize:
                    raise LogError(f"{where}: {ty.byte_width} bytes per row is not a whole number of "
                                   f"{itemsize}-byte slots ({_slot_dtype(field_ty)})")
                slots = ty.byte_width // itemsize
            elif pa.types.is_fixed_size_list(ty):
                slots = ty.list_size
            else:
                raise LogError(f"{where} must be fixed_size_binary(M * {_slot_dtype(field_ty).itemsize}) "
                               f"(M little-endian {_slot_dtype(field_ty)} per row, the format written by "
                               f"rulebook) or fixed_size_list<{_arrow_type(field_ty)}>[M], got {ty}")
            if self.m is None:
                self.m = slots
            elif slots != self.m:
                raise LogError(f"{where} has {slots} object slots, other columns {self.m}")
            if pa.types.is_fixed_size_binary(ty):
                return
            ty = ty.value_type
        ok = {ir.BoolT: pa.types.is_boolean(ty), ir.EnumT: pa.types.is_integer(ty) or pa.types.is_string(ty)
              or pa.types.is_dictionary(ty), ir.FloatT: pa.types.is_floating(ty) or pa.types.is_integer(ty)}
        if not ok[type(field_ty)]:
            kind = {ir.BoolT: "bool", ir.EnumT: "enum codes or names", ir.FloatT: "float64"}[type(field_ty)]
            raise LogError(f"{where} must hold {kind}, got {ty}")

    def batches(self, batch_size: int) -> Iterator[Batch]:
        """The file's rows in batches of at most `batch_size` (memory is bounded by it, not by the file)."""
        first = 0
        for record in self.file.iter_batches(batch_size=batch_size, columns=self.columns, use_threads=False):
            yield self._decode(record, first)
            first += record.num_rows

    def _decode(self, record, first: int) -> Batch:
        pa, _ = pyarrow_modules()
        fields = required_fields(self.program)
        n = record.num_rows
        log_col = record.column(LOG_ID)
        if log_col.null_count:
            self._null(LOG_ID, log_col, None, first)
        if pa.types.is_dictionary(log_col.type):  # each row refers to one of a few Python strings: no copies
            names = np.array([str(x) for x in log_col.dictionary.to_pylist()], dtype=object)
            codes = log_col.indices.to_numpy(zero_copy_only=False).astype(np.int64)
            log_ids = names[codes]
        else:
            log_ids = np.asarray(log_col.to_numpy(zero_copy_only=False), dtype=object).astype(str).astype(object)
            names, codes = np.unique(log_ids, return_inverse=True)
        t_col = record.column(TIME)
        if t_col.null_count:
            self._null(TIME, t_col, log_ids, first)
        t = t_col.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
        world: dict[str, np.ndarray] = {}
        for key in self.columns[2:]:
            col = record.column(key)
            if col.null_count:
                self._null(key, col, log_ids, first)
            if key == OBJ_ID and pa.types.is_fixed_size_binary(col.type):
                arr = self._binary_slots(key, col, None, log_ids, first)
            elif key == OBJ_ID:
                values = col.flatten()
                if values.null_count:
                    self._null_value(key, values, log_ids, first, col.type.list_size)
                arr = values.to_numpy(zero_copy_only=False).astype(np.int64, copy=False).reshape(n, col.type.list_size)
            elif key.startswith("obj.") and pa.types.is_fixed_size_binary(col.type):
                arr = self._binary_slots(key, col, fields[key], log_ids, first)
            elif key.startswith("obj."):
                values = col.flatten()
                if values.null_count:
                    self._null_value(key, values, log_ids, first, col.type.list_size)
                arr = self._values(key, values, fields[key], log_ids, first).reshape(n, col.type.list_size)
            else:
                arr = self._values(key, col, fields[key], log_ids, first)
            world[key] = arr
        return Batch(world, log_ids, t, first, codes, names)

    def _binary_slots(self, key: str, col, ty: ir.Type | None, log_ids, first: int) -> np.ndarray:
        """(n, M) view of a fixed_size_binary column's data buffer (zero-copy); ty None: `obj.id` (int64)."""
        dt = ID_DTYPE if ty is None else _slot_dtype(ty)
        n, width = len(col), col.type.byte_width
        buf = col.buffers()[1]
        arr = np.frombuffer(buf, dtype=np.uint8 if dt == np.bool_ else dt, count=n * (width // dt.itemsize),
                            offset=col.offset * width).reshape(n, width // dt.itemsize)
        if dt == np.bool_:
            if n and int(arr.max()) > 1:
                row, slot = (int(i) for i in np.argwhere(arr > 1)[0])
                raise LogError(f"{self.where(key, log_ids, first, row)}, slot {slot}: byte {arr[row, slot]} is not a "
                               "bool (0 or 1)")
            arr = arr.view(np.bool_)
        return arr

    def _values(self, key: str, arr, ty: ir.Type, log_ids, first: int) -> np.ndarray:
        pa, _ = pyarrow_modules()
        if isinstance(ty, ir.EnumT) and (pa.types.is_string(arr.type) or pa.types.is_dictionary(arr.type)):
            names = np.asarray(arr.cast(pa.string()).to_numpy(zero_copy_only=False), dtype=object)
            codes = np.full(len(names), -1, dtype=np.int64)
            for i, member in enumerate(ty.members):
                codes[names == member] = i
            bad = np.flatnonzero(codes < 0)
            if len(bad):
                row = int(bad[0]) // max(1, self.m or 1) if key.startswith("obj.") else int(bad[0])
                raise LogError(f"{self.where(key, log_ids, first, row)}: `{names[bad[0]]}` is not one of "
                               f"{', '.join(ty.members)}")
            return codes
        return arr.to_numpy(zero_copy_only=pa.types.is_floating(arr.type) and arr.type == pa.float64())

    def where(self, key: str, log_ids, first: int, row: int) -> str:
        log = f", log `{log_ids[row]}`" if log_ids is not None else ""
        return f"{self.path}: column `{key}`, row {first + row}{log}"

    def _null(self, key: str, col, log_ids, first: int):
        row = int(np.flatnonzero(np.asarray(col.is_null()))[0])
        raise LogError(f"{self.where(key, log_ids, first, row)}: null value (the format has no nulls; "
                       "an absent object is a slot with obj.valid false)")

    def _null_value(self, key: str, values, log_ids, first: int, m: int):
        slot = int(np.flatnonzero(np.asarray(values.is_null()))[0])
        raise LogError(f"{self.where(key, log_ids, first, slot // m)}, slot {slot % m}: null value (the "
                       "format has no nulls; an absent object is a slot with obj.valid false)")


def check_batch(log: LogFile, batch: Batch, last: dict[str, float], finished: set[str]) -> None:
    """Order and values: a log's rows are contiguous with strictly increasing `t`; floats are finite
    where read (ego fields, valid object slots); enum codes in range. `last` maps the current log to its
    last time, `finished` holds logs already closed (both carried across batches)."""
    ids, t, n = batch.log_ids, batch.t, len(batch.t)
    if n == 0:
        return
    bad_t = np.flatnonzero(~np.isfinite(t))
    if len(bad_t):
        raise LogError(f"{log.where(TIME, ids, batch.first_row, int(bad_t[0]))}: time is {t[bad_t[0]]}")
    keys = ids if batch.log_codes is None else batch.log_codes  # integer codes compare faster than strings
    starts = np.concatenate([[0], np.flatnonzero(keys[1:] != keys[:-1]) + 1]).astype(int)
    for k, s in enumerate(starts):
        end = int(starts[k + 1]) if k + 1 < len(starts) else n
        name = ids[s]
        current = next(iter(last), None)  # the log still open from the previous rows
        if name != current:
            if name in finished:
                raise LogError(f"{log.where(LOG_ID, ids, batch.first_row, int(s))}: log `{name}` appears again "
                               "after other logs (a log's rows must be contiguous, in one file)")
            if current is not None:
                finished.add(current)
                last.clear()
            last[name] = -np.inf
        seg = t[s:end]
        prev_t = np.concatenate([[last[name]], seg[:-1]])
        stuck = np.flatnonzero(~(seg > prev_t))  # positions in seg where the time does not increase
        if len(stuck):
            row = int(s + stuck[0])
            raise LogError(f"{log.where(TIME, ids, batch.first_row, row)}: t = {t[row]:g} does not increase "
                           f"(previous {prev_t[stuck[0]]:g}); sort each log by time")
        last[name] = float(seg[-1])
    fields = required_fields(log.program)
    valid = batch.world["obj.valid"]
    for key, arr in batch.world.items():
        if key == OBJ_ID:  # any int64 is an id; padded slots' are not read
            continue
        ty = fields[key]
        if isinstance(ty, ir.FloatT):
            if np.isfinite(arr.sum()):
                continue
            bad = ~np.isfinite(arr)
            if key.startswith("obj."):
                bad &= valid
            if bad.any():
                row, *slot = (int(i) for i in np.argwhere(bad)[0])
                s = f", slot {slot[0]}" if slot else ""
                raise LogError(f"{log.where(key, ids, batch.first_row, row)}{s}: value {arr[(row, *slot)]} "
                               "(NaN or inf in a log is an error; mark an absent object with obj.valid false)")
        elif isinstance(ty, ir.EnumT):
            bad = (arr < 0) | (arr >= len(ty.members))
            if key.startswith("obj."):
                bad &= valid
            if bad.any():
                row, *slot = (int(i) for i in np.argwhere(bad)[0])
                raise LogError(f"{log.where(key, ids, batch.first_row, row)}: enum code {arr[(row, *slot)]} outside "
                               f"0..{len(ty.members) - 1} ({', '.join(ty.members)})")


def log_files(inputs: Iterable[str | Path]) -> list[Path]:
    """Input paths: files as given, directories expanded to their `*.parquet` files (sorted)."""
    out: list[Path] = []
    for p in map(Path, inputs):
        if p.is_dir():
            found = sorted(p.glob("*.parquet"))
            if not found:
                raise LogError(f"{p}: no *.parquet log files in this directory")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise LogError(f"{p}: no such file or directory")
    if len(set(map(str, out))) != len(out):
        raise LogError("a log file is given twice")
    return out


# ---------------------------------------------------------------- exact per-log totals

_BUCKET = 2100  # exponent buckets: a finite double is M * 2^(k - 1126), |M| < 2^53, 0 <= k < 2100
MAX_BATCH = 1 << 26  # bincount sums of 27-bit halves stay exact below 2^53 for this many values per bucket


def exact_sums(groups: np.ndarray, count: int, values: np.ndarray) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Exact sums of `values` by group: Python ints in units of 2^-1126, and flags of +inf / -inf seen.

    Every finite double is an integer mantissa times a power of two, so the mantissas (split in two
    exact halves) are summed per (group, exponent) with bincount (exact below 2^53) and shifted into
    Python ints. The total is the exact sum; rounded once at the end it is the correctly rounded sum
    (math.fsum's), whatever the order or the batching of the rows: the local and the Ray engine agree
    bit for bit however the logs are cut into batches.
    """
    if len(values) > MAX_BATCH:
        raise ValueError(f"at most {MAX_BATCH} values per call")
    sums = [0] * count
    posinf = np.bincount(groups[values == np.inf], minlength=count) > 0
    neginf = np.bincount(groups[values == -np.inf], minlength=count) > 0
    finite = np.isfinite(values)
    if finite.any():
        # no gather of the finite values: a zero (or a non-finite value, zeroed) adds 0 to its bin
        mant, exp = np.frexp(np.where(finite, values, 0.0))
        m = (mant * 2.0**53).astype(np.int64)  # exact: |mant| < 1 has at most 53 significant bits
        key = groups.astype(np.int64) * _BUCKET + (exp.astype(np.int64) + 1073)
        high = (m >> 26).astype(np.float64)
        low = (m & ((1 << 26) - 1)).astype(np.float64)
        if count * _BUCKET <= 1 << 22:  # few logs: one bin per (log, exponent), no sort
            hi = np.bincount(key, weights=high, minlength=count * _BUCKET)
            lo = np.bincount(key, weights=low, minlength=count * _BUCKET)
            uniq = np.flatnonzero((hi != 0) | (lo != 0))
            hi, lo = hi[uniq], lo[uniq]
        else:
            uniq, inverse = np.unique(key, return_inverse=True)
            hi = np.bincount(inverse, weights=high)
            lo = np.bincount(inverse, weights=low)
        for k, a, b in zip(uniq.tolist(), hi.tolist(), lo.tolist()):
            g, shift = divmod(k, _BUCKET)
            sums[g] += ((int(a) << 26) + int(b)) << shift
    return sums, posinf, neginf


def exact_to_float(total: int, posinf: bool, neginf: bool) -> float:
    """The correctly rounded value of an exact sum (units 2^-1126); inf - inf is NaN, as IEEE."""
    if posinf and neginf:
        return float("nan")
    if posinf or neginf:
        return float("inf") if posinf else float("-inf")
    try:
        return total / (1 << 1126)  # int / int is correctly rounded in Python
    except OverflowError:
        return float("inf") if total > 0 else float("-inf")


class LogTotals:
    """Per-log totals of every rule (`over sum`: exact sums; `over max`: maxima), mergeable in any order."""

    def __init__(self, rule_names: tuple[str, ...], overs: tuple[str, ...]):
        self.rule_names, self.overs = tuple(rule_names), tuple(overs)
        self.logs: dict[str, dict] = {}  # log_id -> {"states", "sum": [int], "inf": [[pos, neg]], "max": [float]}

    def _entry(self, log_id: str) -> dict:
        entry = self.logs.get(log_id)
        if entry is None:
            k = len(self.rule_names)
            entry = self.logs[log_id] = {"states": 0, "sum": [0] * k, "inf": [[False, False] for _ in range(k)],
                                         "max": [-np.inf] * k}
        return entry

    def add_batch(self, batch: Batch, scores: np.ndarray) -> None:
        """Fold in a read batch's (n, K) per-state scores."""
        self.add(batch.log_ids, scores, batch.log_codes, batch.log_names)

    def add(self, log_ids: np.ndarray, scores: np.ndarray, codes: np.ndarray | None = None,
            names: np.ndarray | None = None) -> None:
        """Fold in the (n, K) per-state scores of rows belonging to `log_ids` (n,); `codes` into `names`
        (a batch's dictionary) save sorting the ids."""
        if len(log_ids) == 0:
            return
        if codes is None:
            names, inverse = np.unique(log_ids, return_inverse=True)
        else:
            assert names is not None  # `codes` index into `names`: the two come together
            inverse = codes
        counts = np.bincount(inverse, minlength=len(names))
        present = np.flatnonzero(counts)
        entries = {g: self._entry(str(names[g])) for g in present}  # the groups with rows, in order
        for g in present:
            entries[g]["states"] += int(counts[g])
        for k, over in enumerate(self.overs):
            col = np.ascontiguousarray(scores[:, k])
            if over == "max":
                mx = np.full(len(names), -np.inf)
                np.maximum.at(mx, inverse, col)
                for g in present:
                    entries[g]["max"][k] = max(entries[g]["max"][k], float(mx[g]))
                continue
            sums, pos, neg = exact_sums(inverse, len(names), col)
            for g in present:
                e = entries[g]
                e["sum"][k] += sums[g]
                e["inf"][k] = [e["inf"][k][0] or bool(pos[g]), e["inf"][k][1] or bool(neg[g])]

    def merge(self, other: LogTotals) -> None:
        for log_id, o in other.logs.items():
            e = self._entry(log_id)
            e["states"] += o["states"]
            for k in range(len(self.rule_names)):
                e["sum"][k] += o["sum"][k]
                e["inf"][k] = [e["inf"][k][0] or o["inf"][k][0], e["inf"][k][1] or o["inf"][k][1]]
                e["max"][k] = max(e["max"][k], o["max"][k])

    def totals(self, log_id: str) -> list[float]:
        e = self.logs[log_id]
        return [e["max"][k] if over == "max" else exact_to_float(e["sum"][k], *e["inf"][k])
                for k, over in enumerate(self.overs)]

    # exact partials as plain columns (Ray returns them from workers; the resume files hold them)
    def to_columns(self) -> dict[str, np.ndarray]:
        ids = list(self.logs)
        cols: dict[str, np.ndarray] = {LOG_ID: np.array(ids, dtype=object),
                                       "states": np.array([self.logs[i]["states"] for i in ids], dtype=np.int64)}
        for k in range(len(self.rule_names)):
            cols[f"sum{k}"] = np.array([format(self.logs[i]["sum"][k], "x") for i in ids], dtype=object)
            cols[f"inf{k}"] = np.array([self.logs[i]["inf"][k][0] + 2 * self.logs[i]["inf"][k][1] for i in ids],
                                       dtype=np.int64)
            cols[f"max{k}"] = np.array([self.logs[i]["max"][k] for i in ids], dtype=np.float64)
        return cols

    @classmethod
    def from_columns(cls, rule_names, overs, cols: Mapping[str, Any]) -> LogTotals:
        out = cls(rule_names, overs)
        for r, log_id in enumerate(cols[LOG_ID]):
            e = out._entry(str(log_id))
            e["states"] += int(cols["states"][r])
            for k in range(len(rule_names)):
                e["sum"][k] += int(str(cols[f"sum{k}"][r]), 16)
                flags = int(cols[f"inf{k}"][r])
                e["inf"][k] = [e["inf"][k][0] or bool(flags & 1), e["inf"][k][1] or bool(flags & 2)]
                e["max"][k] = max(e["max"][k], float(cols[f"max{k}"][r]))
        return out


def ranking_order(rule_names: tuple[str, ...], priority: ir.Priority, totals: list[list[float]],
                  log_ids: list[str]) -> list[int]:
    """Indices of the logs, best first: lexicographic on the totals with the rules in a topological order
    of the priority (a rule after every rule above it), ties broken by log_id.

    This linear extension is consistent with the rulebook's pre-order: if `compare(a, b, tol=0)` says
    a is better, a comes first (the first rule on which they differ has no differing rule above it, so
    a must be better there)."""
    above = priority.above
    ranks = sorted(range(len(rule_names)), key=lambda k: (len(above.get(rule_names[k], ())), k))
    return sorted(range(len(log_ids)), key=lambda i: (*(totals[i][k] for k in ranks), log_ids[i]))


# ---------------------------------------------------------------- scoring log files (the local engine)


@dataclass(frozen=True)
class ScoreSummary:
    files: int
    skipped: int  # inputs already finished by an earlier (interrupted) run
    logs: int
    states: int
    seconds: float
    out: str
    ranking: tuple[str, ...]  # log ids, best first


def score_batch(book, batch: Batch, backend: str, threads: int | None, path: str) -> np.ndarray:
    """(n, K) per-state scores of a decoded batch; a NaN rule names the file, the log and the row."""
    from rulebook.errors import EvaluationError

    kwargs = {"threads": threads} if backend in registry.names_with_threads() else {}
    try:
        return np.asarray(book.score(batch.world, backend=backend, **kwargs), dtype=np.float64)
    except EvaluationError as e:
        import re

        found = re.search(r"at state (\d+)", e.message)
        if not found:
            raise
        row = int(found.group(1))
        raise EvaluationError(f"{path}: row {batch.first_row + row}, log `{batch.log_ids[row]}`, t = "
                              f"{batch.t[row]:g}: {e.message}", e.span) from None


def object_following_rules(program: ir.Program) -> list[str]:
    """The rules with a temporal operator over an object's fields (in the rule or a def it uses): they
    follow each object by `obj.id` (docs/language.md, "Objects through time")."""
    return [r.name for r in program.rules
            if any(isinstance(n, ir.TEMPORAL_KINDS) and ir.free_object_vars(n)
                   for n in ir.walk_with_defs(r.body, program))]


def _concat(pieces: Sequence[Batch]) -> Batch:
    """Consecutive batches of one file as one (a log's pieces joined: a copy)."""
    if len(pieces) == 1:
        return pieces[0]
    world = {k: np.concatenate([p.world[k] for p in pieces]) for k in pieces[0].world}
    return Batch(world, np.concatenate([p.log_ids for p in pieces]), np.concatenate([p.t for p in pieces]),
                 pieces[0].first_row)


def _rows(batch: Batch, start: int, stop: int | None = None) -> Batch:
    """Rows start:stop of a batch (views)."""
    cut = slice(start, stop)
    return Batch({k: v[cut] for k, v in batch.world.items()}, batch.log_ids[cut], batch.t[cut],
                 batch.first_row + start, None if batch.log_codes is None else batch.log_codes[cut], batch.log_names)


def _log_starts(batch: Batch) -> np.ndarray:
    """Row index of each log's first row in the batch (the batch's rows are whole runs of logs)."""
    keys = batch.log_ids if batch.log_codes is None else batch.log_codes
    return np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]])) if len(keys) else np.zeros(0, np.int64)


class _WholeLogs:
    """Re-cuts a file's read batches at log boundaries, for temporal rules: each yielded batch holds whole
    logs (a log is whole in one file), so its world gets the time axis `time.t` = t and `time.episode` =
    the log's index in the batch. Memory: the largest log plus a read batch (the rows of a log still open
    are held until its last row is read; joining its pieces copies them once).

    Windows count samples: every log of a file must be sampled with one step dt (the file's first step),
    a log with a gap or another step is refused naming `t`, the row and the log. A batch whose logs are
    all one state long has no step of its own; such logs are held back until a longer log joins them, and
    at the file's end scored beside the last longer log (`_donor`, its rows dropped from the result), so
    that every log is scored with the file's step whatever the batch size."""

    def __init__(self, log: LogFile):
        self.log = log
        self.pending: list[Batch] = []
        self.dt: float | None = None
        self._donor: Batch | None = None

    def add(self, batch: Batch) -> Iterator[tuple[Batch, int]]:
        """Whole logs complete after this read batch, as (batch, rows to drop at its start)."""
        if len(batch.t) == 0:
            return
        last = int(_log_starts(batch)[-1])  # the batch's last log may go on in the next batch
        open_log_goes_on = bool(self.pending) and self.pending[-1].log_ids[-1] == batch.log_ids[0]
        if last == 0 and (open_log_goes_on or not self.pending):
            self.pending.append(batch)
            return
        # every log before row `last` is whole (a log that ended with the previous batch included)
        whole = _concat([*self.pending, _rows(batch, 0, last)] if last else self.pending)
        rest = _rows(batch, last) if last else batch
        if not self._has_step(whole):  # only one-state logs so far: wait for a longer one
            self.pending = [whole, rest]
            return
        self.pending = [rest]
        yield from self._emit(whole)

    def finish(self) -> Iterator[tuple[Batch, int]]:
        if not self.pending:
            return
        whole = _concat(self.pending)
        self.pending = []
        if not self._has_step(whole) and self._donor is not None:
            donor = self._donor
            joined = _concat([donor, whole])
            yield from self._emit(Batch(joined.world, joined.log_ids, joined.t, whole.first_row - len(donor.t)),
                                  drop=len(donor.t))
            return
        yield from self._emit(whole)

    @staticmethod
    def _has_step(batch: Batch) -> bool:
        return bool(np.any(np.diff(_log_starts(batch), append=len(batch.t)) > 1))

    def _emit(self, whole: Batch, drop: int = 0) -> Iterator[tuple[Batch, int]]:
        starts = _log_starts(whole)
        lengths = np.diff(starts, append=len(whole.t))
        self._check_step(whole, starts)
        longer = np.flatnonzero(lengths > 1)
        if len(longer):
            k = int(longer[-1])
            self._donor = _rows(whole, int(starts[k]), int(starts[k] + lengths[k]))
        episode = np.repeat(np.arange(len(starts), dtype=np.int64), lengths)
        world = {**whole.world, "time.t": whole.t, "time.episode": episode}
        yield Batch(world, whole.log_ids, whole.t, whole.first_row, whole.log_codes, whole.log_names), drop

    def _check_step(self, whole: Batch, starts: np.ndarray) -> None:
        from rulebook.temporal.timeline import STEP_RTOL

        t = whole.t
        same = np.ones(max(len(t) - 1, 0), dtype=bool)
        same[starts[1:] - 1] = False  # row r -> r+1 crosses a log boundary
        step = np.diff(t)
        if self.dt is None and same.any():
            self.dt = float(step[same][0])
        if self.dt is None:
            return
        off = np.flatnonzero(same & (np.abs(step - self.dt) > STEP_RTOL * self.dt))
        if len(off):
            r = int(off[0]) + 1
            where = self.log.where(TIME, whole.log_ids, whole.first_row, r)
            raise LogError(f"{where}: t = {t[r]:g} is {step[r - 1]:g} s "
                           f"after the previous state, the file's step is dt = {self.dt:g} s (temporal rules count "
                           "samples: every log of a file is sampled every dt, with no state missing)")


def _score_timed(book, batch: Batch, backend: str, threads: int | None, path: str, drop: int) -> np.ndarray:
    """score_batch on whole logs with their time axis; a world error (duplicate ids, a window that holds
    no sample) names the file and, where it names a row, the file's row and log."""
    import re

    from rulebook.errors import WorldError

    try:
        scores = score_batch(book, batch, backend, threads, path)
    except WorldError as e:
        found = re.search(r"at row (\d+)", e.message)
        if found:
            row = int(found.group(1))
            raise LogError(f"{path}: row {batch.first_row + row}, log `{batch.log_ids[row]}`: {e.message}") from None
        raise LogError(f"{path}: rows {batch.first_row + drop}..{batch.first_row + len(batch.t) - 1}: "
                       f"{e.message}") from None
    return scores[drop:]


def scored_batches(book, path: str | Path, batch_size: int, backend: str = "numpy", threads: int | None = None
                   ) -> Iterator[tuple[Batch, np.ndarray]]:
    """Each batch of one log file with its per-state scores (float64, states x rules), in file order, as it
    is scored: read in batches of `batch_size` rows, so memory is bounded by a batch (temporal rules: by
    the largest log plus a batch), and a consumer can pass each on before the next is read.

    A rule file without temporal operators scores each read batch as it comes (each state alone). One
    with them scores whole logs (`_WholeLogs`: batches cut at log boundaries), each log a realization
    with its time axis (`time.t` = t, `time.episode`; `obj.id` where the file has it): the values equal
    `book.score` / `book.episode_totals` of the whole file as one world."""
    if not 1 <= batch_size <= MAX_BATCH:
        raise LogError(f"--batch-size must be from 1 to {MAX_BATCH}, got {batch_size}")
    log = LogFile(path, book.program)
    last: dict[str, float] = {}
    finished: set[str] = set()
    whole_logs = _WholeLogs(log) if ir.temporal_rules(book.program) else None

    def timed(pieces: Iterator[tuple[Batch, int]]) -> Iterator[tuple[Batch, np.ndarray]]:
        for whole, drop in pieces:
            scores = _score_timed(book, whole, backend, threads, str(path), drop)
            yield (_rows(whole, drop) if drop else whole), scores

    for batch in log.batches(batch_size):
        check_batch(log, batch, last, finished)
        if whole_logs is None:
            yield batch, score_batch(book, batch, backend, threads, str(path))
        else:
            yield from timed(whole_logs.add(batch))
    if whole_logs is not None:
        yield from timed(whole_logs.finish())


def score_file(book, path: str | Path, batch_size: int, backend: str = "numpy", threads: int | None = None,
               on_batch=None, per_state=None) -> LogTotals:
    """Per-log totals of one log file (`scored_batches`); `on_batch(n)` reports progress,
    `per_state(batch, scores)` receives each batch's per-state scores."""
    totals = LogTotals(book.rule_names, tuple(r.over for r in book.rules))
    for batch, scores in scored_batches(book, path, batch_size, backend, threads):
        totals.add_batch(batch, scores)
        if per_state is not None:
            per_state(batch, scores)
        if on_batch is not None:
            on_batch(len(batch.t))
    return totals


def _file_key(path: Path) -> str:
    st = path.stat()
    return f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"


def _config_key(book, backend: str, per_state: bool) -> str:
    import hashlib

    text = json.dumps({"program": repr(book.program.rules) + repr(book.program.defs), "params": book.params,
                       "backend": backend, "per_state": per_state}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def write_table_atomic(table, path: str | Path, row_group_size: int = 1 << 16) -> None:
    """Write a table to Parquet through a temporary file and a rename: readers never see half a file."""
    import os

    _, pq = pyarrow_modules()
    path = Path(path)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    # Only log ids are dictionary-encoded (a few distinct strings); the value columns decode fastest PLAIN.
    dictionary = [LOG_ID] if LOG_ID in table.column_names else False
    try:
        pq.write_table(table, tmp, row_group_size=row_group_size, use_dictionary=dictionary,
                       write_statistics=[c for c in table.column_names if not c.startswith("obj.")])
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def totals_table(book, totals: LogTotals, order: list[int] | None = None):
    """One row per log: `log_id`, then one float64 column per rule (its total over the log)."""
    pa, _ = pyarrow_modules()
    ids = list(totals.logs)
    values = [totals.totals(i) for i in ids]
    if order is None:
        order = ranking_order(book.rule_names, book.program.priority, values, ids)
    cols = {LOG_ID: pa.array([ids[i] for i in order], pa.string())}
    for k, name in enumerate(book.rule_names):
        cols[name] = pa.array([values[i][k] for i in order], pa.float64())
    return pa.table(cols)


def score_logs(book, inputs: Iterable[str | Path], out: str | Path, *, backend: str = "numpy",
               batch_size: int = 1 << 16, threads: int | None = None, per_state: str | Path | None = None,
               engine: str = "local", address: str | None = None, progress: bool = False) -> ScoreSummary:
    """Score log files into `out` (Parquet, one row per log, ranked best first), resumably.

    Each finished input's exact totals are kept in `OUT.partial/` (written atomically); a rerun after
    a kill skips them, and the final file is written atomically from the exact totals, so it is the
    same, bit for bit, as an uninterrupted run's. `per_state` (.parquet) gets one row per state:
    `log_id`, `t`, one column per rule.
    """
    import shutil
    import time

    pa, pq = pyarrow_modules()
    start = time.perf_counter()
    files = log_files(inputs)
    out = Path(out)
    if out.suffix != ".parquet":
        raise LogError(f"--out must be a .parquet file, got {out}")
    if per_state is not None and Path(per_state).suffix != ".parquet":
        raise LogError(f"--per-state for log files must be a .parquet file, got {per_state}")
    logs_meta = [LogFile(f, book.program) for f in files]  # every schema is checked before any work
    work = out.with_name(out.name + ".partial")
    config = _config_key(book, backend, per_state is not None)
    manifest_path = work / "manifest.json"
    manifest: dict[str, Any] = {"config": config, "done": {}}  # {"config": ..., "done": {file key: part name}}
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        if old.get("config") == config:
            manifest = old
    if manifest["config"] != config or not work.is_dir():
        shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    keys = [_file_key(f) for f in files]
    todo = [i for i, k in enumerate(keys) if k not in manifest["done"] or not (work / manifest["done"][k]).is_file()
            or (per_state is not None and not (work / manifest["done"][k].replace("totals", "states")).is_file())]
    skipped = len(files) - len(todo)
    rules, overs = book.rule_names, tuple(r.over for r in book.rules)

    import hashlib

    def part_name(i: int) -> str:  # named by the input, not its position: the input list may change between runs
        return hashlib.sha256(keys[i].encode()).hexdigest()[:20]

    def states_part(i: int, tmp: bool = False) -> Path:  # a file's per-state rows (written as .tmp, then renamed)
        return work / f"{part_name(i)}.states.parquet{'.tmp' if tmp else ''}"

    def finish(i: int, totals: LogTotals) -> None:
        name = f"{part_name(i)}.totals.parquet"
        write_table_atomic(pa.table(totals.to_columns()), work / name)
        manifest["done"][keys[i]] = name
        tmp = manifest_path.with_name("manifest.json.tmp")
        tmp.write_text(json.dumps(manifest))
        tmp.replace(manifest_path)

    bar = _Progress(sum(logs_meta[i].num_rows for i in todo), enabled=progress)
    with bar:
        if engine == "ray":
            from rulebook.ray_engine import score_files_ray

            writers: dict[int, Any] = {}  # files whose per-state chunks are arriving: their open part

            def writer_of(i: int):
                if i not in writers:
                    writers[i] = pq.ParquetWriter(states_part(i, tmp=True), states_schema(rules))
                return writers[i]

            try:
                for i, kind, payload in score_files_ray(book, [files[i] for i in todo], todo, batch_size, backend,
                                                        address, bar.advance, threads, per_state is not None):
                    if kind == "states":  # the worker's batches, written as they come, as the local engine does
                        for table in payload:
                            writer_of(i).write_table(table)
                        continue
                    if per_state is not None:
                        writer_of(i).close()  # (a file without rows gets an empty part)
                        del writers[i]
                        states_part(i, tmp=True).replace(states_part(i))
                    finish(i, payload)
            finally:
                for w in writers.values():  # an error stopped the run: the unfinished parts stay .tmp
                    w.close()
        elif engine == "local":
            for i in todo:
                writer = None
                if per_state is not None:  # streamed: memory stays bounded by the batch size
                    states_tmp = states_part(i, tmp=True)
                    writer = pq.ParquetWriter(states_tmp, states_schema(rules))

                def keep(batch, scores, writer=writer):
                    writer.write_table(states_table(batch, scores, rules))

                totals = score_file(book, files[i], batch_size, backend, threads, bar.advance,
                                    keep if writer is not None else None)
                if writer is not None:
                    writer.close()
                    states_tmp.replace(states_part(i))
                finish(i, totals)
        else:
            raise LogError(f"unknown engine `{engine}` (local, ray)")

    combined = LogTotals(rules, overs)
    owner: dict[str, str] = {}
    for i, key in enumerate(keys):
        part = LogTotals.from_columns(rules, overs, pq.read_table(work / manifest["done"][key]).to_pydict())
        for log_id in part.logs:
            if log_id in owner:
                raise LogError(f"log `{log_id}` is in two files ({owner[log_id]} and {files[i]}); a log lives in "
                               "one file")
            owner[log_id] = str(files[i])
        combined.merge(part)
    table = totals_table(book, combined)
    if per_state is not None:
        per_state = Path(per_state)
        tmp = per_state.with_name(per_state.name + ".tmp")
        writer = pq.ParquetWriter(tmp, states_schema(rules))
        for i in range(len(files)):
            for rg in pq.ParquetFile(states_part(i)).iter_batches():
                writer.write_batch(rg)
        writer.close()
        tmp.replace(per_state)
    write_table_atomic(table, out)
    shutil.rmtree(work, ignore_errors=True)
    ranking = tuple(table.column(LOG_ID).to_pylist())
    return ScoreSummary(len(files), skipped, len(combined.logs), sum(e["states"] for e in combined.logs.values()),
                        time.perf_counter() - start, str(out), ranking)


def states_schema(rules: Sequence[str]):
    """The --per-state file's columns: `log_id`, `t`, one float64 per rule."""
    pa, _ = pyarrow_modules()
    return pa.schema([(LOG_ID, pa.string()), (TIME, pa.float64()), *((name, pa.float64()) for name in rules)])


def states_table(batch: Batch, scores: np.ndarray, rules: Sequence[str]):
    """One decoded batch's per-state rows (both engines write these, batch by batch)."""
    pa, _ = pyarrow_modules()
    cols = [pa.array(batch.log_ids.tolist(), pa.string()), pa.array(batch.t, pa.float64()),
            *(pa.array(scores[:, k], pa.float64()) for k in range(len(rules)))]
    return pa.Table.from_arrays(cols, schema=states_schema(rules))


class _Progress:
    """A rich progress bar over states (with states/s) on stderr, or nothing."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.progress = total, enabled, None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                ProgressColumn,
                TextColumn,
                TimeRemainingColumn,
            )
            from rich.text import Text

            class StatesPerSecond(ProgressColumn):
                def render(self, task):
                    speed = task.finished_speed or task.speed
                    return Text("" if speed is None else f"{speed:,.0f} states/s")

            self.progress = Progress(TextColumn("scoring"), BarColumn(), MofNCompleteColumn(),
                                     StatesPerSecond(), TimeRemainingColumn(), console=Console(stderr=True))
            self.progress.__enter__()
            self.task = self.progress.add_task("states", total=self.total)
        return self

    def advance(self, n: int) -> None:
        if self.progress is not None:
            self.progress.advance(self.task, n)

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
