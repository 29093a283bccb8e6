"""Atomic file writes: the one home of "write a temporary sibling, then rename it over the target".

Data flow: every writer whose file another process may read while it is written, or that a kill may
interrupt (score tables, counterexamples, compiled-module caches, and safeperc's frame caches,
checkpoints and run folders), writes through `atomic_path`, so a reader sees the old file or the
whole new one, never a torn one.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary sibling of `path` to write (parent folders made). Leaving the block renames it onto
    `path` (os.replace: atomic on POSIX); an exception removes it and leaves `path` as it was.

    The name is `<name>.<pid>.tmp`, so two processes writing one target never share a temporary file;
    a writer that appends its own suffix to a path (numpy's savez adds `.npz`) must write to an open
    file handle instead."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """`path.write_text(text)` through `atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
