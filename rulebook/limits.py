"""The limits of the language, and the one place that runs deep work with a stack to match.

A rule file is parsed, type-checked, proved and scored by recursive walks over its tree (lark's
transformer, `typecheck`, the z3 encoder, the evaluators): clear code, one method per node kind. A
long sum (`a + b + ...` with 10,000 terms) is a tree 10,000 levels deep, far beyond Python's default
recursion limit of 1,000. So the nesting depth is bounded (MAX_NESTING, checked by an iterative walk
right after parsing, an error at the deepest place), and `run_deep` runs a deep job in a thread with
a stack and a recursion limit sized for that bound. docs/language.md, "Limits", lists every limit.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import TypeVar

MAX_NESTING = 16_384  # levels of the parse tree: a 16,000-term sum or 16,000 nested calls
SHALLOW = 200  # a tree at most this deep runs in the caller's thread (no thread is started)
_FRAMES_PER_LEVEL = 12  # the deepest walk (hashing, the z3 encoder) uses about this many frames a level
_STACK_BYTES = 1 << 29  # 512 MiB of virtual address space; only what is used is committed

T = TypeVar("T")
_lock = threading.Lock()


def run_deep(fn: Callable[[], T], depth: int = MAX_NESTING) -> T:
    """fn(), in a thread whose stack and recursion limit fit a tree `depth` levels deep.

    Exceptions (a RulebookError, KeyboardInterrupt aside) come back to the caller as raised."""
    if depth <= SHALLOW or threading.current_thread().name == "rulebook-deep":
        return fn()
    result: list = []
    error: list[BaseException] = []

    def target() -> None:
        try:
            result.append(fn())
        except BaseException as e:  # handed to the caller's thread
            error.append(e)

    with _lock:  # the recursion limit is per process: one deep job at a time, and put back after
        old_limit, old_stack = sys.getrecursionlimit(), threading.stack_size()
        sys.setrecursionlimit(max(old_limit, depth * _FRAMES_PER_LEVEL + 1000))
        threading.stack_size(_STACK_BYTES)
        try:
            worker = threading.Thread(target=target, name="rulebook-deep", daemon=True)  # Ctrl-C ends it
            worker.start()
        finally:
            threading.stack_size(old_stack)
        worker.join()
        sys.setrecursionlimit(old_limit)
    if error:
        raise error[0]
    return result[0]
