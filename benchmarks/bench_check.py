"""Time of `rulebook check` on proofs/paper.rb (every model) and proofs/repaired.rb (exact), per lemma
and in total, with symbolic parameters (target: <= 30 s on 2 cores, no UNKNOWN, every verdict as
expected). Prints the verdicts the issue asks for: Lemma 1 proved under exact and refuted under both
Euler models, Lemmas 2 and 3 proved, the paper's corollary refuted by a trace, the repaired one proved.

    .venv/bin/python benchmarks/bench_check.py [--timeout 10]
"""

from __future__ import annotations

import argparse
import time

from rulebook.check.models import MODELS
from rulebook.check.run import check_file, verdict_ok

RUNS = (("proofs/paper.rb", MODELS), ("proofs/repaired.rb", ("exact",)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timeout", type=float, default=10.0)
    args = ap.parse_args()
    started = time.perf_counter()
    unknown = wrong = 0
    print(f"{'file':<20}{'lemma':<28}{'model':<15}{'status':<16}{'expected':<16}{'queries':>8}{'time (s)':>10}")
    per_file = {}
    for path, models in RUNS:
        t0 = time.perf_counter()
        for m in models:
            for r in check_file(path, m, args.timeout):
                unknown += r["status"] == "unknown"
                wrong += not verdict_ok(r)  # not the expected verdict, or a counterexample that does not replay
                print(f"{path:<20}{r['lemma']:<28}{m:<15}{r['status']:<16}{r['expected']:<16}{r['queries']:>8}"
                      f"{r['time_s']:>10.2f}")
        per_file[path] = time.perf_counter() - t0
    files = ", ".join(f"{p} {t:.1f} s" for p, t in per_file.items())
    print(f"total {time.perf_counter() - started:.1f} s ({files}), {unknown} unknown, {wrong} not as expected "
          f"(per-query timeout {args.timeout:g} s, parameters symbolic)")


if __name__ == "__main__":
    main()
