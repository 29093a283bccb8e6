"""One z3 query in a subprocess with a hard timeout: z3's own timeout is advisory (nlsat can ignore
it), so the solver process is killed when the wall-clock limit passes. UNKNOWN is never a pass.

The engine opens one Session (a forked process) per lemma and asks it query by query; the process
runs a portfolio of strategies and seeds on each query in slices of growing length (`_answer`)."""

from __future__ import annotations

import multiprocessing as mp
import time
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


# The strategies tried on one query. z3's default solver settles most queries in milliseconds; nonlinear
# ones that it circles around (ego and lead both moving, a square root) nlsat decides once the
# definitions are substituted away (solve-eqs), the `if`s lifted into clauses (elim-term-ite,
# tseitin-cnf) and nonlinear subterms named (purify-arith): nlsat is complete for real arithmetic.
# Measured on gap_overtaking's hardest case: default 10 s timeout, this nlsat 0.05 s.
STRATEGIES: tuple[str, ...] = ("smt", "nlsat")

# Each strategy's time on a hard query depends on its random seed and on the order in which the process
# created its terms (z3's term ids steer its variable orders), so one seed's luck is not the query's
# difficulty: gap_kept's hardest case (proofs/paper.rb, exact model) took nlsat 0.01-3.8 s under seeds
# 1, 2, 3, 5 and > 20 s under seeds 0 and 4, smt 0.05-0.1 s under two seeds and 18 s under two others;
# which seed was quick changed with what else the process had built before (a fresh `rulebook check`
# left it unknown, the same check after others proved it). So the query runs a portfolio: every
# (strategy, seed) pair gets a short slice, then every pair a slice twice as long, and so on until the
# query's time is spent; the first `sat` or `unsat` answers. A slice is a restart, not a resume: the
# work repeated is at most the sum of the shorter slices, i.e. less than the last one. Before the
# portfolio, each strategy's seed 0 gets one long slice (LEAD_SHARES of the query's time, at most
# LEAD_CAP_MS): most queries end there, and a short query limit on a loaded machine (an invariant's 2 s
# trace search, shared with many processes) must not be cut only into slices too short for any of
# them (the paper's corollary came out unknown in a test run at load 9 with 0.1 s slices only).
SEEDS: tuple[int, ...] = (0, 1, 2, 3)
FIRST_SLICE_MS = 100
LEAD_SHARES: tuple[tuple[str, float], ...] = (("smt", 0.3), ("nlsat", 0.2))
LEAD_CAP_MS = 1000  # a lead slice is at most this long: a long query limit goes to the portfolio


def _solver(name: str, seed: int) -> z3.Solver:
    # smt's nonlinear core and nlsat read the global seeds; this runs in the forked solver process only
    z3.set_param("smt.random_seed", seed)
    z3.set_param("sat.random_seed", seed)
    z3.set_param("nlsat.seed", seed)
    if name == "smt":
        return z3.Solver()
    return z3.Then("simplify", "propagate-values", "elim-term-ite", "solve-eqs", "purify-arith", "tseitin-cnf",
                   z3.With("nlsat", seed=seed)).solver()


def _schedule(timeout_ms: int):
    """(strategy, seed, slice in ms): the lead slices, then the portfolio's rounds of doubling slices."""
    for name, share in LEAD_SHARES:
        yield name, SEEDS[0], max(1, min(LEAD_CAP_MS, int(timeout_ms * share)))
    slice_ms = FIRST_SLICE_MS
    while True:
        for name in STRATEGIES:
            for seed in SEEDS:
                yield name, seed, slice_ms
        slice_ms *= 2


def _answer(assertions: list, timeout_ms: int) -> Answer:
    try:
        return _run_schedule(assertions, timeout_ms)
    finally:  # the seeds are global z3 settings: leave them at their defaults for whatever runs next here
        for param in ("smt.random_seed", "sat.random_seed", "nlsat.seed"):
            z3.set_param(param, 0)


def _run_schedule(assertions: list, timeout_ms: int) -> Answer:
    deadline = time.perf_counter() + timeout_ms / 1000
    last, longest = "", 0
    for name, seed, slice_ms in _schedule(timeout_ms):
        left_ms = int((deadline - time.perf_counter()) * 1000)
        if left_ms < 1:
            break
        s = _solver(name, seed)
        s.set("timeout", min(slice_ms, left_ms))
        s.add(*assertions)
        r = s.check()
        if r == z3.sat:
            m = s.model()
            return Answer("sat", {d.name(): _read(m[d]) for d in m.decls() if d.arity() == 0})
        if r == z3.unsat:
            return Answer("unsat")
        last, longest = f"{name} seed {seed}: {s.reason_unknown()}", max(longest, min(slice_ms, left_ms))
    return Answer("unknown", reason=(
        f"z3: no answer in {timeout_ms / 1000:g} s from {' and '.join(STRATEGIES)} under seeds {SEEDS[0]}-{SEEDS[-1]} "
        f"(slices up to {longest / 1000:g} s)" + (f"; last: {last}" if last else "")))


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
