"""Time of `rulebook check proofs/paper.rb` per lemma and model, and in total (target: < 10 s, no UNKNOWN).

    .venv/bin/python benchmarks/bench_check.py [--timeout 5]
"""

from __future__ import annotations

import argparse
import time

from rulebook.check.models import MODELS
from rulebook.check.run import check_file, verdict_ok


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--file", default="proofs/paper.rb")
    ap.add_argument("--timeout", type=float, default=5.0)
    args = ap.parse_args()
    started = time.perf_counter()
    unknown = wrong = 0
    print(f"{'lemma':<28}{'model':<15}{'status':<16}{'expected':<16}{'queries':>8}{'time (s)':>10}")
    for m in MODELS:
        for r in check_file(args.file, m, args.timeout):
            unknown += r["status"] == "unknown"
            wrong += not verdict_ok(r)  # not the expected verdict, or a counterexample that does not replay
            print(f"{r['lemma']:<28}{m:<15}{r['status']:<16}{r['expected']:<16}{r['queries']:>8}{r['time_s']:>10.2f}")
    print(f"total {time.perf_counter() - started:.1f} s, {unknown} unknown, {wrong} not as expected "
          f"(per-query timeout {args.timeout:g} s)")


if __name__ == "__main__":
    main()
