"""Wall time of a paper-size RL fine-tuning run (20 epochs x 5 rollouts x 100 steps) on this machine.

Usage: .venv/bin/python benchmarks/bench_train.py [--reward rb] [--epochs 20] [--threads 2] [--check]
       .venv/bin/python benchmarks/bench_train.py --from runs/rl/pc_s0   (report a finished run's timings)
Runs `safeperc.rl.train.train` from the shipped checkpoint into a temporary folder and prints the
total and per-epoch seconds split into rollouts (render + sample + fuse + control + step) and the
rest (attribution, rewards, the gradient pass, the KL estimate, checkpoints). `--check` exits 1
above 300 s (the issue's budget for a paper-size run on 2 cores; 2 torch threads by default, the second
core's share being the image encoder's convolutions and the gradient pass). Other jobs on the machine inflate
the numbers: the table prints the load average before and after, and a run that started with the
1-minute load above QUIET_LOAD says that its time is not the machine's alone (the verdict is still
printed: a slow run on a busy machine fails --check, it is not excused).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from safeperc.rl.config import REWARDS, TrainConfig
from safeperc.rl.runs import read_metrics
from safeperc.rl.train import train

BUDGET_S = 300.0
QUIET_LOAD = 1.0  # 1-minute load average on 2 cores below which the benchmark has a core to itself


def report(rows: list[dict], total: float | None, title: str) -> None:
    table = Table(title=title)
    for col in ("epochs", "total s", "median epoch s", "median rollout s", "max epoch s", "load avg (1 min)"):
        table.add_column(col, justify="right")
    epoch_s = [r["seconds"] for r in rows]
    table.add_row(str(len(rows)), f"{total if total is not None else sum(epoch_s):.1f}",
                  f"{statistics.median(epoch_s):.1f}", f"{statistics.median(r['rollout_seconds'] for r in rows):.1f}",
                  f"{max(epoch_s):.1f}", f"{os.getloadavg()[0]:.2f}")
    Console().print(table)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reward", default="rb", choices=REWARDS)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--rollouts", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--threads", type=int, default=2,
                        help="torch threads (default 2: the budget is for a run with 2 cores to itself; "
                             "`rulebook train` defaults to 1, see TrainConfig.threads)")
    parser.add_argument("--init", default=None)
    parser.add_argument("--from", dest="run", default=None, help="report the timings of a finished run folder")
    parser.add_argument("--check", action="store_true", help=f"exit 1 above {BUDGET_S:.0f} s")
    args = parser.parse_args()
    if args.run:
        rows = read_metrics(Path(args.run))
        report(rows, None, f"{args.run} (sum of epoch times)")
        return int(args.check and sum(r["seconds"] for r in rows) > BUDGET_S)
    config = TrainConfig(reward=args.reward, epochs=args.epochs, rollouts=args.rollouts, steps=args.steps,
                         init=args.init, threads=args.threads)
    load_before = os.getloadavg()[0]
    print(f"load average before: {load_before:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(config, Path(tmp) / "run", progress=True)
        total = time.perf_counter() - t0
        rows = read_metrics(Path(tmp) / "run")
    report(rows, total, f"{args.reward}: {args.epochs} x {args.rollouts} x {args.steps}, {args.threads} thread(s)")
    if load_before > QUIET_LOAD:
        print(f"note: the machine was busy at the start (load {load_before:.2f} > {QUIET_LOAD}): the time "
              "includes other jobs' share of the cores")
    verdict = "within" if total <= BUDGET_S else "OVER"
    print(f"{total:.1f} s: {verdict} the {BUDGET_S:.0f} s budget")
    return int(args.check and total > BUDGET_S)


if __name__ == "__main__":
    sys.exit(main())
