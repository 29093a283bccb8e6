"""`rulebook eval` end to end: run folders -> driven episodes -> summary, tables and figures in report/.

Data flow: each run folder's config.json (rule file, reward setting, seed, starting checkpoint) and
detector.pt -> one `ClosedLoopBook` shared by all runs (they must use the same rule file) -> the
held-out scenarios (evaluate.eval_scenarios) -> ground truth once, then the starting checkpoint
("pretrained") and every run at every fog level (evaluate.drive) -> evaluate.outcomes / summarize ->
results.json + tables.md, and figures: losses.png (Fig. 3), detections.png (Fig. 2),
violations_per_fog.png.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from safeperc.detector.checkpoint import load_policy
from safeperc.rl import figures
from safeperc.rl.books import closed_loop_book
from safeperc.rl.config import TrainConfig
from safeperc.rl.evaluate import (
    EVAL_SEED,
    GROUND_TRUTH,
    PRETRAINED,
    drive,
    eval_scenarios,
    outcomes,
    summarize,
    write_report,
)
from safeperc.rl.train import COLLISION_GAP, CONFIG, DETECTOR, init_path, read_metrics
from safeperc.world.loop import Episode


@dataclass(frozen=True)
class EvalRequest:
    runs: tuple[Path, ...]
    fogs: tuple[float, ...]
    episodes: int
    out: Path
    steps: int = 100


def _read_runs(runs: tuple[Path, ...]) -> list[tuple[Path, TrainConfig]]:
    found = []
    for run in runs:
        if not (run / CONFIG).is_file() or not (run / DETECTOR).is_file():
            raise FileNotFoundError(f"{run} is not a finished run folder (needs {CONFIG} and {DETECTOR})")
        found.append((run, TrainConfig.load(run / CONFIG)))
    rules = {c.rules for _, c in found}
    if len(rules) > 1:
        raise ValueError(f"runs were trained on different rule files ({', '.join(sorted(rules))}); evaluate them apart")
    return found


def evaluate_runs(request: EvalRequest, progress: bool = True) -> dict:
    """Evaluate every run (and ground truth and the starting checkpoints); write the report; return the summary."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    runs = _read_runs(request.runs)
    first = runs[0][1]
    book = closed_loop_book(first.rules, first.controller_rules)
    scenarios = eval_scenarios(book, request.episodes)
    inits = sorted({str(init_path(c)) for _, c in runs})
    models = [(PRETRAINED, path, -1, load_policy(Path(path))) for path in inits]
    models += [(c.reward, str(run), c.seed, load_policy(run / DETECTOR)) for run, c in runs]
    rows = []
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=not progress) as bar:
        gt = drive(None, book, scenarios, 0.0, request.steps)
        for fog in request.fogs:
            rows += outcomes(GROUND_TRUTH, GROUND_TRUTH, -1, fog, scenarios, gt, gt, book)
        task = bar.add_task("eval", total=len(models) * len(request.fogs) * request.steps)
        for setting, name, seed, policy in models:
            for fog in request.fogs:
                bar.update(task, description=f"eval {setting} {Path(name).name} fog {fog:g}")
                cell = request.out / "cells" / f"{_cell_key(name, first.rules, fog, request)}.json"
                if cell.is_file():  # this model was already driven on these episodes: reuse (eval resumes)
                    results = json.loads(cell.read_text())
                    bar.advance(task, request.steps)
                else:
                    results = drive(policy, book, scenarios, fog, request.steps, on_step=lambda: bar.advance(task))
                    results = [{k: v for k, v in r.items() if k != "realization"} for r in results]
                    _write_json_atomic(cell, results)
                rows += outcomes(setting, name, seed, fog, scenarios, results, gt, book)
    summary = summarize(rows, book.rule_names)
    summary["episodes_per_fog"] = request.episodes
    summary["runs"] = [str(r) for r, _ in runs]
    write_report(rows, summary, request.out)
    _figures(request, runs, models, scenarios, summary, book)
    return summary


def _cell_key(model: str, rules: str, fog: float, request: EvalRequest) -> str:
    """Content hash of what a (model, fog) cell depends on: the detector's bytes, the rule file's text,
    fog, episodes, steps and the evaluation seed."""
    path = Path(model) / DETECTOR if Path(model).is_dir() else Path(model)
    h = hashlib.sha256(path.read_bytes())
    h.update(Path(rules).read_bytes())
    h.update(f"{fog:g}/{request.episodes}/{request.steps}/{EVAL_SEED}/collision<{COLLISION_GAP}".encode())
    return h.hexdigest()[:20]


def _write_json_atomic(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def _figures(request: EvalRequest, runs, models, scenarios, summary: dict, book) -> None:
    out = request.out
    figures.training_losses([(f"{c.reward} s{c.seed}", c.reward, read_metrics(run)) for run, c in runs],
                            out / "losses.png")
    figures.violations_per_fog(summary, out / "violations_per_fog.png")
    # Fig. 2: one held-out scene with something in the ego's lane, before and after fine-tuning
    scene = next((s for s in scenarios if s.family in ("lead_brake", "stopped_vehicle")), scenarios[0])
    tuned = next((m for m in models if m[0] == "rb"), models[-1])
    with Episode(book, scene, fog=0.0) as ep:
        frame = ep.observe()
    before = models[0][3].detect(frame.rgb[None])[0]
    after = tuned[3].detect(frame.rgb[None])[0]
    figures.detections_before_after(
        frame.rgb, frame.boxes, before.boxes[before.scores >= 0.5], after.boxes[after.scores >= 0.5],
        out / "detections.png", (f"{PRETRAINED} ({Path(models[0][1]).name})", f"{tuned[0]} ({Path(tuned[1]).name})"))
