"""Where the perfect-boxes table's "max jump" comes from: the steps at which the critical object's gap
error changes by more than a threshold, with the true and the perceived objects around them.

Data flow: make_scenario(family, map eval, 70 001 + i) -> drive with perfect boxes (fog 0, the stack of
closed_loop_table.py) -> perception.metrics.jump_steps (the table's jumps, with their steps) -> per
step with |Δ error| > --over: the true objects (gap, in the lane) and the perceived ones (gap, in the
lane, speed) within 15 m.

    python benchmarks/find_gap_jumps.py [--family lead_brake] [--episodes 50] [--over 1.0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from closed_loop_table import PERFECT_BOXES, SEED, drive, make_scenario  # noqa: E402

import rulebook  # noqa: E402
from safeperc.perception.metrics import jump_steps, series  # noqa: E402


def near(real: dict, t: int, speed: bool) -> list[tuple]:
    out = []
    for j in range(real["obj.d"].shape[1]):
        if real["obj.valid"][t, j] and abs(real["obj.d"][t, j]) < 15:
            row = (round(float(real["obj.d"][t, j]), 2), bool(real["obj.in_path"][t, j]))
            out.append(row + ((round(float(real["obj.v"][t, j]), 2),) if speed else ()))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--family", default="lead_brake")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--over", type=float, default=1.0, help="report jumps of the error above this (m)")
    p.add_argument("--rules", default="rules/repaired.rb")
    args = p.parse_args(argv)
    book = rulebook.load(args.rules)
    scenarios = [make_scenario(args.family, "eval", SEED + i, book.params) for i in range(args.episodes)]
    for i, r in enumerate(drive(book, scenarios, PERFECT_BOXES, fog=0.0)):
        g, e = series(r.realization, r.perceived_realization)
        steps, jumps = jump_steps(r.realization, r.perceived_realization)
        steps = steps[jumps > args.over]
        if not len(steps):
            continue
        print(f"{args.family} seed {SEED + i}: jumps at t = {', '.join(f'{s * 0.1:.1f}' for s in steps)} s")
        for t in range(max(0, steps[0] - 3), min(len(g), steps[-1] + 3)):
            truth, seen = near(r.realization, t, False), near(r.perceived_realization, t, True)
            print(f"  t={t * 0.1:4.1f} true gap {g[t]:6.2f} err {e[t]:+6.2f}  true (d, in lane) {truth}  "
                  f"perceived (d, in lane, v) {seen}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
