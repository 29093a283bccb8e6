"""What each arm's updates did during training, over every seed of a study: read from the committed small
files (`results/STUDY/runs/<arm>_s<seed>/metrics.jsonl`), in seconds, nothing re-run.

Data flow: each run's metrics.jsonl (one line per epoch, written by safeperc.rl.train: gradient norm
before the clip, update norm, KL between the policy before and after the step, boxes the reward
charged, the reward's weight, sampled recall/precision on the rollouts) -> one row per run and one per
arm (medians and ranges over its seeds) -> a rich table, or --json.

    python benchmarks/study_diagnostics.py [results/STUDY] [--json | --markdown]

These are training-time numbers (sampled at T = 1 on map train, fog 0), not an evaluation: they say
how big the updates were and what the reward charged, which is the evidence docs/results.md needs
when one arm is or is not better than another.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

RUN = re.compile(r"^(?P<arm>[a-z]+)_s(?P<seed>\d+)$")


def run_row(path: Path) -> dict:
    """One run's diagnostics over its epochs (epoch 0 is the starting point: no update before it)."""
    epochs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    updates = [e for e in epochs if e["epoch"] > 0]
    return {
        "epochs": len(epochs),
        "grad_norm_median": statistics.median(e["grad_norm"] for e in updates) if updates else 0.0,
        "update_norm_mean": statistics.fmean(e["update_norm"] for e in updates) if updates else 0.0,
        "kl_mean": statistics.fmean(e["kl"] for e in updates) if updates else 0.0,
        "epochs_without_update": sum(1 for e in updates if e["update_norm"] == 0.0),
        "charged_boxes": sum(e["charged_boxes"] for e in epochs),
        "weight_rb": sum(e["weight_rb"] for e in epochs),
        "below_threshold": sum(e["matched_below_threshold"] for e in epochs),
        "rollout_collisions": sum(e["collisions"] for e in epochs),
        "recall_first": epochs[0]["recall"], "recall_last": epochs[-1]["recall"],
        "precision_first": epochs[0]["precision"], "precision_last": epochs[-1]["precision"],
    }


def collect(study: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for folder in sorted((study / "runs").iterdir()):
        m = RUN.match(folder.name)
        if m and (folder / "metrics.jsonl").is_file():
            runs.setdefault(m["arm"], {})[int(m["seed"])] = run_row(folder / "metrics.jsonl")
    return runs


def summary(rows: list[dict], key: str) -> str:
    values = [r[key] for r in rows]
    med = statistics.median(values)
    fmt = (lambda x: f"{x:,.0f}") if abs(med) >= 100 else (lambda x: f"{x:.3g}")
    return fmt(med) if len(values) == 1 else f"{fmt(med)} ({fmt(min(values))}-{fmt(max(values))})"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", nargs="?", default="results/STUDY", type=Path)
    p.add_argument("--json", action="store_true", help="print {arm: {seed: row}} as JSON")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown (for docs/results.md)")
    args = p.parse_args(argv)
    if not (args.study / "runs").is_dir():
        print(f"{args.study}: no runs/ folder (a study's results hold runs/<arm>_s<seed>/)", file=sys.stderr)
        return 2
    runs = collect(args.study)
    if args.json:
        print(json.dumps(runs, indent=1, sort_keys=True))
        return 0
    table = Table(title=f"training diagnostics per arm, median (range) over seeds: {args.study}")
    cols = [("arm", None), ("seeds", None), ("grad norm (median)", "grad_norm_median"),
            ("update norm", "update_norm_mean"),
            ("KL / image", "kl_mean"), ("epochs w/o update", "epochs_without_update"),
            ("boxes charged", "charged_boxes"), ("rulebook weight", "weight_rb"),
            ("found only below threshold", "below_threshold"), ("rollout collisions", "rollout_collisions"),
            ("recall 0 -> last", None), ("precision 0 -> last", None)]
    for name, _ in cols:
        table.add_column(name, justify="right")
    lines = ["| " + " | ".join(name for name, _ in cols) + " |", "|" + "---|" * len(cols)]
    for arm in ("pc", "rb", "mix", "control", *sorted(set(runs) - {"pc", "rb", "mix", "control"})):
        if arm not in runs:
            continue
        rows = [runs[arm][s] for s in sorted(runs[arm])]
        cells = [arm, ",".join(str(s) for s in sorted(runs[arm]))]
        cells += [summary(rows, key) for _, key in cols[2:-2] if key is not None]
        cells.append(f"{summary(rows, 'recall_first')} -> {summary(rows, 'recall_last')}")
        cells.append(f"{summary(rows, 'precision_first')} -> {summary(rows, 'precision_last')}")
        table.add_row(*cells)
        lines.append("| " + " | ".join(cells) + " |")
    if args.markdown:
        print("\n".join(lines))
    else:
        Console(width=220).print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
