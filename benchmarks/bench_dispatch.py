"""The cost of dispatching on node kinds (docs/architecture.md, "What the refactor cost"): the reference
interpreter scoring rules/paper.rb, compiling it for numpy, and the non-negativity proof of the file.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_dispatch.py [--states 200] [--objects 8]

Prints milliseconds (best of several runs). Run it at two commits to compare them: the numbers of
docs/architecture.md came from 57e5af9 (isinstance chains) and this branch, one after the other on the
same machine, with its load average printed (on a shared machine, compare only runs at a low load).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import rulebook
from rulebook import ir, nonneg
from rulebook.backends import numpy_backend


def _column(ty: ir.Type, shape: tuple[int, ...], rng: np.random.Generator, high: float) -> np.ndarray:
    if isinstance(ty, ir.BoolT):
        return rng.integers(2, size=shape).astype(bool)
    if isinstance(ty, ir.EnumT):
        return rng.integers(len(ty.members), size=shape)
    return rng.uniform(0, high, shape)


def best(f, repeat: int) -> float:
    t = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        f()
        t = min(t, time.perf_counter() - start)
    return t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=200)
    parser.add_argument("--objects", type=int, default=8)
    args = parser.parse_args()
    book = rulebook.load("rules/paper.rb", verify=False)
    program, rng, n, m = book.program, np.random.default_rng(0), args.states, args.objects
    world = {f"ego.{f.name}": _column(f.ty, (n,), rng, 20.0) for f in program.ego}
    world.update({f"obj.{f.name}": _column(f.ty, (n, m), rng, 50.0) for f in program.objects})
    world["obj.valid"] = rng.integers(2, size=(n, m)).astype(bool)

    def prove() -> None:
        nonneg.PROOFS.clear()
        nonneg.prove_nonnegative(program)

    reference = best(lambda: rulebook.api.Rulebook(program).score(world, backend="reference"), 5)
    compile_numpy = best(lambda: numpy_backend.compile_program(program, book.params), 10)
    proof = best(prove, 2)
    print(f"load average {os.getloadavg()[0]:.1f}; reference score {n}x{m}: {reference * 1e3:.1f} ms; "
          f"numpy compile: {compile_numpy * 1e3:.2f} ms; nonneg proof of paper.rb: {proof * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
