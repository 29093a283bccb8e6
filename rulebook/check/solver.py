"""One z3 query in a subprocess with a hard timeout: z3's own timeout is advisory (nlsat can ignore
it), so the child process is killed when the wall-clock limit passes. UNKNOWN is never a pass."""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

import z3


@dataclass(frozen=True)
class Answer:
    status: str  # "unsat" | "sat" | "unknown"
    model: dict[str, tuple[str, float | bool]] | None = None  # name -> (exact text, value)
    reason: str = ""


def _read(value: z3.ExprRef) -> tuple[str, float | bool]:
    if z3.is_true(value) or z3.is_false(value):
        return str(z3.is_true(value)).lower(), bool(z3.is_true(value))
    if z3.is_int_value(value):
        return str(value.as_long()), float(value.as_long())
    if z3.is_rational_value(value):
        frac = value.as_fraction()
        return str(frac), float(frac)
    if z3.is_algebraic_value(value):
        return value.approx(30).as_decimal(30).rstrip("?"), float(value.approx(30).as_fraction())
    return str(value), float("nan")


def _child(smt2: str, timeout_ms: int, conn) -> None:
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    s.from_string(smt2)
    r = s.check()
    if r == z3.sat:
        m = s.model()
        conn.send(Answer("sat", {d.name(): _read(m[d]) for d in m.decls() if d.arity() == 0}))
    elif r == z3.unsat:
        conn.send(Answer("unsat"))
    else:
        conn.send(Answer("unknown", reason=f"z3: {s.reason_unknown()}"))
    conn.close()


def solve(solver: z3.Solver, timeout_s: float) -> Answer:
    """Check `solver`'s assertions in a forked process; kill it after `timeout_s` seconds."""
    smt2 = solver.sexpr()
    ctx = mp.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(smt2, max(1, int(timeout_s * 1000)), send), daemon=True)
    proc.start()
    send.close()
    try:
        if receive.poll(timeout_s + 0.5):
            try:
                return receive.recv()
            except EOFError:
                return Answer("unknown", reason="the solver process died")
        return Answer("unknown", reason=f"timeout after {timeout_s:g} s")
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        receive.close()
