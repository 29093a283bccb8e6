"""`rulebook eval` end to end: baselines and run folders -> cells -> seed-level tables, figures, JSON.

Data flow: run folders (config.json + detector.pt, read through runs.py, never through the training
script) and the requested baselines -> `Model`s -> one `ClosedLoopBook` (`--rules`, else the runs'
rule file, else safeperc.world.rules.DEFAULT_RULES: rules/repaired.rb) -> the held-out scenarios
(evaluate.eval_scenarios) -> per model and fog level a cell (evaluate.cached_or_driven: reused when
its content key matches) -> stats.summarize_cells -> OUT/tables.json, OUT/tables.md, figures (losses.png: Fig. 3,
detections.png: Fig. 2, violations_per_fog.png) -> evaluate.baseline_json on stdout with --json.
`from_cells` recomputes the tables from committed cells alone (no model, no simulator).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeperc.detector.checkpoint import load_policy
from safeperc.rl import figures, stats
from safeperc.rl.books import closed_loop_book
from safeperc.rl.config import DEFAULT_CONTROLLER_RULES, TrainConfig
from safeperc.rl.evaluate import (
    BASELINES,
    GROUND_TRUTH,
    PRETRAINED,
    Model,
    cached_or_driven,
    eval_scenarios,
    read_cells,
)
from safeperc.rl.runs import CONFIG, DETECTOR, init_path, read_metrics, write_json_atomic, write_text_atomic
from safeperc.world.loop import Episode

DEFAULT_RULES = DEFAULT_CONTROLLER_RULES  # rules/repaired.rb


@dataclass(frozen=True)
class EvalRequest:
    runs: tuple[Path, ...] = ()
    fogs: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0)
    episodes: int = 50
    out: Path = Path("report")
    steps: int = 100
    baselines: tuple[str, ...] = (GROUND_TRUTH, PRETRAINED)
    rules: str | None = None
    """Rule file of the reward and (if it declares one) the controller; None: the runs' own."""
    figures: bool = True
    names: tuple[str, ...] = field(default=())
    """Optional names of the runs (default: each folder's name)."""


def read_runs(runs: Sequence[Path], names: Sequence[str] = ()) -> list[tuple[Model, TrainConfig]]:
    """Run folders -> (Model, config); refuses unfinished folders, two runs with one name, mixed rule files."""
    found = []
    for i, run in enumerate(runs):
        run = Path(run)
        if not (run / CONFIG).is_file() or not (run / DETECTOR).is_file():
            raise FileNotFoundError(f"{run} is not a finished run folder (needs {CONFIG} and {DETECTOR})")
        config = TrainConfig.load(run / CONFIG)
        name = names[i] if names else run.name
        found.append((Model(name, config.reward, config.seed, run / DETECTOR), config))
    taken = [m.name for m, _ in found]
    dup = sorted({n for n in taken if taken.count(n) > 1} | (set(taken) & set(BASELINES)))
    if dup:
        raise ValueError(f"two models would share the name(s) {', '.join(dup)}; rename a run folder")
    rules = {c.rules for _, c in found}
    if len(rules) > 1:
        raise ValueError(f"runs were trained on different rule files ({', '.join(sorted(rules))}); evaluate them apart")
    return found


def models_of(request: EvalRequest) -> tuple[list[Model], list[TrainConfig]]:
    unknown = [b for b in request.baselines if b not in BASELINES]
    if unknown:
        raise ValueError(f"unknown baseline(s) {', '.join(unknown)}; choose from {', '.join(BASELINES)}")
    runs = read_runs(request.runs, request.names)
    if not runs and not request.baselines:
        raise ValueError("nothing to evaluate: give run folders and/or --baselines")
    models = []
    for b in request.baselines:
        if b == PRETRAINED:
            inits = sorted({str(init_path(c.init)) for _, c in runs}) or [str(init_path(None))]
            if len(inits) > 1:
                raise ValueError(f"the runs started from different detectors ({', '.join(inits)}); evaluate them apart")
            models.append(Model(PRETRAINED, PRETRAINED, -1, Path(inits[0])))
        else:
            models.append(Model(b, b, -1, None))
    return models + [m for m, _ in runs], [c for _, c in runs]


def evaluate(request: EvalRequest, progress: bool = True) -> tuple[list[dict], dict]:
    """Drive (or reuse) every cell, write tables and figures into request.out; returns (cells, summary)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    models, configs = models_of(request)
    rules = request.rules or (configs[0].rules if configs else DEFAULT_RULES)
    controller = configs[0].controller_rules if configs else DEFAULT_CONTROLLER_RULES
    book = closed_loop_book(rules, controller)
    rule_files = [rules] if book.controller is book.reward else [rules, controller]
    scenarios = eval_scenarios(book, request.episodes)
    cells = []
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task("eval", total=len(models) * len(request.fogs) * request.steps)
        for model in models:
            for fog in request.fogs:
                bar.update(task, description=f"eval {model.name} fog {fog:g}")
                cell, driven = cached_or_driven(
                    request.out, model, lambda m=model: load_policy(m.detector) if m.detector else None, book,
                    rule_files, scenarios, fog, request.steps, on_step=lambda: bar.advance(task))
                if not driven:
                    bar.advance(task, request.steps)
                cells.append(cell)
    summary = write_tables(cells, request.out)
    if request.figures:
        _figures(request, models, configs, scenarios, summary, book)
    return cells, summary


def write_tables(cells: Sequence[dict], out: Path, n_boot: int = stats.N_BOOT, partial: str | None = None) -> dict:
    """Summarize the cells into out/tables.json + out/tables.md; `partial` ("partial: k of n seeds")
    labels the tables of an unfinished study (a "partial" key of the summary, a line atop tables.md)."""
    summary = stats.summarize_cells(cells, n_boot=n_boot)
    if partial is not None:
        summary = {"partial": partial, **summary}
    write_json_atomic(Path(out) / "tables.json", summary)
    write_text_atomic(Path(out) / "tables.md", markdown_tables(summary))
    return summary


def from_cells(root: Path, n_boot: int = stats.N_BOOT, write: bool = False) -> dict:
    """The study's tables recomputed from the cells under root/cells alone (`--from-cells`).

    A study's folder (root/study.json present) may be unfinished: then only its balanced prefix is
    summarized (every arm x the first k seeds that all arms have at every fog level; cells of a later
    seed are left out), and the summary carries "partial": "partial: k of n seeds", also said on
    stderr (stdout keeps the contract's JSON)."""
    import sys

    from safeperc.rl.study import balanced_prefix, partial_label

    cells, partial = read_cells(root), None
    spec_file = Path(root) / "study.json"
    if spec_file.is_file():
        spec = json.loads(spec_file.read_text())["spec"]
        cells, k, left_out = balanced_prefix(cells, spec["seeds"], spec["arms"], spec["fogs"])
        partial = partial_label(k, len(spec["seeds"]))
        if partial is not None:
            print(f"{root}: {partial} (the balanced prefix; {left_out} cell(s) of later seeds left out)",
                  file=sys.stderr)
        if not cells:
            raise ValueError(f"{root} holds no cells of its study yet")
    if write:
        return write_tables(cells, root, n_boot, partial)
    summary = stats.summarize_cells(cells, n_boot=n_boot)
    return summary if partial is None else {"partial": partial, **summary}


# =====================================================================================================
# Markdown
# =====================================================================================================
def _num(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _ci(entry: dict, key: str = "ci", digits: int = 2) -> str:
    lo, hi = entry[key]
    return f"[{_num(lo, digits)}, {_num(hi, digits)}]"


TABLE_METRICS = ("total", "collision_rate", "impact_speed", "distance", "mean_speed")
RECALL_METRICS = ("prioritized_recall", "prioritized_precision", "non_prioritized_recall",
                  "non_prioritized_precision")


def markdown_tables(summary: dict) -> str:
    """Per fog level: Tables I/II (per-rule violations), outcomes, Table III (recall, precision) per arm,
    and every pair's difference and ratio of the total with both seed-level intervals."""
    rules, lines = summary["rules"], []
    if summary.get("partial"):
        lines += [f"**{summary['partial']}** — an unfinished study: every arm over the seeds done so far.", ""]
    boot = "two-level bootstrap (seeds, then episodes paired)"
    for fog, per in summary["fog"].items():
        arms = per["arms"]
        lines += [f"## Fog {fog} ({per['episodes']} held-out episodes per model)", "",
                  f"Estimate, 95% {boot} interval, and t-interval over seed means (– with one model).", "",
                  "| arm | seeds | " + " | ".join(rules) + " |", "|---" * (len(rules) + 2) + "|"]
        for a, e in arms.items():
            lines.append(f"| {a} | {e['seeds']} | " + " | ".join(f"{_num(e[r]['est'])} {_ci(e[r])}" for r in rules)
                         + " |")
        lines += ["", "| arm | " + " | ".join(TABLE_METRICS) + " | t-interval of total |",
                  "|---" * (len(TABLE_METRICS) + 2) + "|"]
        for a, e in arms.items():
            lines.append(f"| {a} | " + " | ".join(f"{_num(e[m]['est'])} {_ci(e[m])}" for m in TABLE_METRICS)
                         + f" | {_ci(e['total'], 't_ci')} |")
        lines += ["", "| arm | " + " | ".join(m.replace("_", " ") for m in RECALL_METRICS) + " |",
                  "|---" * (len(RECALL_METRICS) + 1) + "|"]
        for a, e in arms.items():
            if a == GROUND_TRUTH:
                continue
            lines.append(f"| {a} | " + " | ".join(f"{_num(e[m]['est'], 3)} {_ci(e[m], digits=3)}"
                                                 for m in RECALL_METRICS) + " |")
        lines += ["", "Total violation, arm a against arm b (diff = a - b, ratio = a / b):", "",
                  "| a-b | diff | bootstrap | t-interval | ratio | bootstrap | both diff intervals exclude 0 |",
                  "|---|---|---|---|---|---|---|"]
        for pair, p in per["pairs"].items():
            t = p["total"]
            lines.append(f"| {pair} | {_num(t['diff'])} | {_ci(t, 'diff_ci')} | {_ci(t, 'diff_t_ci')} | "
                         f"{_num(t['ratio'], 3)} | {_ci(t, 'ratio_ci', 3)} | {_excludes_zero(t)} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _excludes_zero(t: dict) -> str:
    """"yes" only when both intervals exist and exclude 0; "no" otherwise (an absent interval is not a yes)."""
    def out(ci):
        return ci[0] is not None and ci[1] is not None and (ci[0] > 0 or ci[1] < 0)
    return "yes" if out(t["diff_ci"]) and out(t["diff_t_ci"]) else "no"


def _figures(request: EvalRequest, models: list[Model], configs: list[TrainConfig], scenarios, summary: dict,
             book) -> None:
    out = request.out
    runs = [(m, c) for m, c in zip(models[len(models) - len(configs):], configs)]
    if runs:  # baselines alone have no training curves (Fig. 3 needs at least one run)
        figures.training_losses([(f"{c.reward} s{c.seed}", c.reward, read_metrics(m.detector.parent))
                                 for m, c in runs], out / "losses.png")
    figures.violations_per_fog(summary, out / "violations_per_fog.png")
    detectors = [m for m in models if m.detector is not None]
    if not detectors:
        return
    # Fig. 2: one held-out scene with something in the ego's lane, before and after fine-tuning
    scene = next((s for s in scenarios if s.family in ("lead_brake", "stopped_vehicle")), scenarios[0])
    first = detectors[0]
    tuned = next((m for m in detectors if m.arm == "rb"), detectors[-1])
    if tuned is first:  # the pretrained detector alone: there is no "after"
        return
    with Episode(book, scene, fog=0.0) as ep:
        frame = ep.observe()
    before = load_policy(first.detector).detect(frame.rgb[None])[0]
    after = load_policy(tuned.detector).detect(frame.rgb[None])[0]
    figures.detections_before_after(
        frame.rgb, frame.boxes, before.boxes[before.scores >= 0.5], after.boxes[after.scores >= 0.5],
        out / "detections.png", (first.name, tuned.name))


def _finite(value):
    """JSON has no NaN or infinity: a number that is not finite (an undefined ratio) becomes null."""
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def print_json(obj: dict) -> None:
    print(json.dumps(_finite(obj), allow_nan=False))
