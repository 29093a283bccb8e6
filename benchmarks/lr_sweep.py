"""The regime check of the RL study: the same arms and seed at other learning rates, read from the committed
small files of each study folder (one study per learning rate), nothing re-run.

Data flow: each study folder's runs/<arm>_s<seed>/{config.json, metrics.jsonl} (the lr, and what each
update did: gradient and update norms, KL, boxes charged; study_diagnostics.run_row) and its cells at one
fog level (cells/<arm>_s<seed>/fogF.json, plus the pretrained baseline's) -> each cell relabelled
"<arm> @ <lr>" -> safeperc.rl.stats.summarize_cells (one seed per arm: the intervals are over the 100
paired episodes only) -> one row per (arm, lr), and the ratios rb / control and rb / pc at each lr.

    python benchmarks/lr_sweep.py results/STUDY results/LR3e-4 results/LR3e-5 [--seed 0] [--fog 60] [--markdown]

A study folder that lacks a run or a cell leaves that row out (its training may still be under way).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from study_diagnostics import run_row  # noqa: E402

from safeperc.rl.evaluate import read_cell  # noqa: E402
from safeperc.rl.stats import summarize_cells  # noqa: E402

ARMS = ("pc", "rb", "mix", "control")


def label(arm: str, lr: float) -> str:
    return f"{arm} @ {lr:g}"


def gather(studies: list[Path], seed: int, fog: float) -> tuple[list[dict], dict[str, dict], list[float]]:
    """Relabelled cells, training diagnostics per label, and the learning rates found (sorted)."""
    cells, diagnostics, rates = [], {}, set()
    baseline = None
    for study in studies:
        for arm in ARMS:
            run = study / "runs" / f"{arm}_s{seed}"
            cell = study / "cells" / f"{arm}_s{seed}" / f"fog{fog:g}.json"
            if not (run / "config.json").is_file() or not cell.is_file():
                continue
            lr = float(json.loads((run / "config.json").read_text())["lr"])
            rates.add(lr)
            c = dict(read_cell(cell))
            c["arm"] = label(arm, lr)
            cells.append(c)
            diagnostics[c["arm"]] = run_row(run / "metrics.jsonl")
        pretrained = study / "cells" / "pretrained" / f"fog{fog:g}.json"
        if baseline is None and pretrained.is_file():
            baseline = dict(read_cell(pretrained))
    if baseline is not None:
        cells.append(baseline)
    return cells, diagnostics, sorted(rates)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("studies", nargs="+", type=Path)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fog", type=float, default=60.0)
    p.add_argument("--markdown", action="store_true", help="print Markdown tables (for docs/results.md)")
    args = p.parse_args(argv)
    cells, diagnostics, rates = gather(args.studies, args.seed, args.fog)
    if not diagnostics:
        print(f"no finished run with a fog-{args.fog:g} cell for seed {args.seed} in {args.studies}", file=sys.stderr)
        return 2
    summary = summarize_cells(cells)["fog"][f"{args.fog:g}"]
    arms, pairs = summary["arms"], summary["pairs"]

    def ci(m: dict, digits: int = 1) -> str:
        lo, hi = m["ci"]
        return f"{m['est']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"

    head = ["arm", "lr", "update norm (mean)", "KL / image (mean)", "grad norm (median)", "boxes charged",
            f"total at fog {args.fog:g} [95% CI over episodes]", "collision rate", "prioritized recall",
            "prioritized precision", "mean speed (m/s)"]
    rows = []
    for arm in ARMS:
        for lr in rates:
            name = label(arm, lr)
            if name not in diagnostics:
                continue
            d, a = diagnostics[name], arms[name]
            rows.append([arm, f"{lr:g}", f"{d['update_norm_mean']:.4f}", f"{d['kl_mean']:.4f}",
                         f"{d['grad_norm_median']:.2f}", f"{d['charged_boxes']:,}", ci(a["total"]),
                         f"{a['collision_rate']['est']:.2f}", f"{a['prioritized_recall']['est']:.3f}",
                         f"{a['prioritized_precision']['est']:.3f}", f"{a['mean_speed']['est']:.1f}"])
    if "pretrained" in arms:
        a = arms["pretrained"]
        rows.append(["pretrained", "-", "-", "-", "-", "-", ci(a["total"]), f"{a['collision_rate']['est']:.2f}",
                     f"{a['prioritized_recall']['est']:.3f}", f"{a['prioritized_precision']['est']:.3f}",
                     f"{a['mean_speed']['est']:.1f}"])
    ratio_rows = []
    for lr in rates:
        for a, b in (("rb", "control"), ("rb", "pc"), ("mix", "pc"), ("control", "pretrained"), ("rb", "pretrained")):
            key = f"{label(a, lr)}-{b if b == 'pretrained' else label(b, lr)}"
            if key in pairs:
                r = pairs[key]["total"]
                ratio_rows.append([f"{a} / {b}", f"{lr:g}", f"{r['ratio']:.2f} [{r['ratio_ci'][0]:.2f}, "
                                   f"{r['ratio_ci'][1]:.2f}]"])
    if args.markdown:
        pair_head = ["pair", "lr", "ratio of totals [95% CI, paired episodes]"]
        for table_head, table in ((head, rows), (pair_head, ratio_rows)):
            print("| " + " | ".join(table_head) + " |")
            print("|" + "---|" * len(table_head))
            for r in table:
                print("| " + " | ".join(r) + " |")
            print()
        return 0
    from rich.console import Console
    from rich.table import Table

    for title, table_head, table in ((f"seed {args.seed}, fog {args.fog:g}", head, rows),
                                     ("ratios of totals", ["pair", "lr", "ratio [95% CI]"], ratio_rows)):
        t = Table(title=title)
        for h in table_head:
            t.add_column(h)
        for r in table:
            t.add_row(*r)
        Console().print(t)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
