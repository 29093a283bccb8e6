"""One z3 query in a subprocess with a hard timeout: z3's own timeout is advisory (nlsat can ignore
it), so the solver process is killed when the wall-clock limit passes. UNKNOWN is never a pass.

The engine opens one Session (a forked process) per lemma and asks it query by query; the process
tries the strategies of STRATEGIES in turn, each with its share of the query's time."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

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


# The strategies tried in turn on one query, each with a share of its time. z3's default solver settles
# most queries in milliseconds; nonlinear ones that it circles around (ego and lead both moving, a
# square root) nlsat decides once the definitions are substituted away (solve-eqs), the `if`s lifted
# into clauses (elim-term-ite, tseitin-cnf) and nonlinear subterms named (purify-arith): nlsat is
# complete for real arithmetic. Measured on gap_overtaking's hardest case: default 10 s timeout,
# this nlsat 0.05 s.
STRATEGIES: tuple[tuple[str, float], ...] = (("smt", 0.5), ("nlsat", 0.5))


def _solver(name: str) -> z3.Solver:
    if name == "smt":
        return z3.Solver()
    return z3.Then("simplify", "propagate-values", "elim-term-ite", "solve-eqs", "purify-arith", "tseitin-cnf",
                   "nlsat").solver()


def _answer(assertions: list, timeout_ms: int) -> Answer:
    reasons = []
    for name, share in STRATEGIES:
        s = _solver(name)
        s.set("timeout", max(1, int(timeout_ms * share)))
        s.add(*assertions)
        r = s.check()
        if r == z3.sat:
            m = s.model()
            return Answer("sat", {d.name(): _read(m[d]) for d in m.decls() if d.arity() == 0})
        if r == z3.unsat:
            return Answer("unsat")
        reasons.append(f"{name}: {s.reason_unknown()}")
    return Answer("unknown", reason="z3: " + "; ".join(reasons))


def _serve(conn, make: Callable[[Hashable], list]) -> None:
    """The forked solver: answer queries (by key) until the pipe closes or the parent kills it."""
    while True:
        try:
            key, timeout_ms = conn.recv()
        except EOFError:
            return
        conn.send(_answer(make(key), timeout_ms))


class Session:
    """A forked solver process for the queries of one lemma: `make(key)` gives a query's assertions.

    The child inherits the parent's z3 terms at the fork, so a query costs its check alone: no SMT-LIB
    text to print and parse (~8 ms a query, more than most checks take), and one fork per lemma instead
    of one per query. A query past its limit kills the child; the next query forks a fresh one.
    """

    def __init__(self, make: Callable[[Hashable], list]):
        self.make = make
        self.proc: Any = None  # the forked solver process (multiprocessing's fork context), or None
        self.conn: Any = None  # its end of the pipe, or None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def ask(self, key: Hashable, timeout_s: float) -> Answer:
        if self.proc is None or not self.proc.is_alive():
            self._start()
        self.conn.send((key, max(1, int(timeout_s * 1000))))
        if self.conn.poll(timeout_s + 0.5):
            try:
                return self.conn.recv()
            except EOFError:
                self.close()
                return Answer("unknown", reason="the solver process died")
        self.close()
        return Answer("unknown", reason=f"timeout after {timeout_s:g} s")

    def _start(self) -> None:
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_serve, args=(child, self.make), daemon=True)
        self.proc.start()
        child.close()

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join()
            self.conn.close()
        self.proc = self.conn = None


def solve(solver: z3.Solver, timeout_s: float) -> Answer:
    """Check `solver`'s assertions in a forked process; kill it after `timeout_s` seconds."""
    assertions = list(solver.assertions())
    with Session(lambda _: assertions) as session:
        return session.ask(0, timeout_s)
