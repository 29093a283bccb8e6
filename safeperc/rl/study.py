"""The RL study driver (`rulebook study`, scripts/study.py): every arm x seed trained, every cell evaluated.

Data flow: a `StudySpec` -> for each arm and seed a run folder under WORK/NAME/ARM_sSEED (train.py;
checkpoints stay there, out of git) -> its small files (config.json, metrics.jsonl, provenance.json)
copied to RESULTS/NAME/runs/ARM_sSEED -> the baselines and every run drive the held-out episodes
(evaluate.cached_or_driven) into RESULTS/NAME/cells/MODEL/fogF.json -> report.write_tables ->
RESULTS/NAME/tables.json + tables.md; RESULTS/NAME/study.json holds the spec and the provenance
(code commit, source hash, the starting checkpoint's sha256).

Resumable after a kill at any point: a finished run (last.pt at the last epoch and a detector.pt of
the same epoch) is skipped, an unfinished one resumes from its last finished epoch (bit-identical to
an uninterrupted run), a cell whose file holds the same content key is reused; every file is written
atomically (temporary file + rename). `rulebook eval --from-cells RESULTS/NAME` recomputes the tables
from the committed cells alone.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch

from safeperc.rl.config import DEFAULT_CONTROLLER_RULES, REWARDS, TrainConfig
from safeperc.rl.evaluate import BASELINES, PRETRAINED, Model, cached_or_driven, eval_scenarios
from safeperc.rl.runs import (
    CONFIG,
    DETECTOR,
    LAST,
    METRICS,
    PROVENANCE,
    init_path,
    provenance,
    write_json_atomic,
    write_text_atomic,
)

STUDY_ARMS = ("pc", "rb", "mix", "control")
SMALL_FILES = (CONFIG, METRICS, PROVENANCE)


@dataclass(frozen=True)
class StudySpec:
    name: str = "STUDY"
    """Study name: results go to RESULTS/NAME, checkpoints to WORK/NAME."""
    arms: tuple[str, ...] = STUDY_ARMS
    """Trained arms (TrainConfig.reward values); the baselines are evaluated besides them."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Training seeds of every trained arm."""
    epochs: int = 20
    """Training budget: epochs x rollouts x steps (the paper's 20 x 5 x 100)."""
    rollouts: int = 5
    """Rollouts per epoch."""
    steps: int = 100
    """Steps per rollout."""
    lr: float = 1e-4
    """Adam learning rate of every run (a sweep is one study per value, on one seed)."""
    rules: str = DEFAULT_CONTROLLER_RULES
    """Rule file of the reward, the controller and the evaluation (default rules/repaired.rb)."""
    init: str | None = None
    """Starting detector of every run (None: the shipped checkpoint)."""
    fogs: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0)
    """Evaluation fog levels."""
    episodes: int = 100
    """Held-out episodes per fog level, the same for every model."""
    eval_steps: int = 100
    """Steps per evaluation episode."""
    baselines: tuple[str, ...] = BASELINES
    """One-model arms evaluated beside the runs."""
    families: tuple[str, ...] = ()
    """Training scenario families (empty: TrainConfig's default, every family)."""
    results: str = "results"
    """Folder of the committed small files."""
    work: str = "runs/study"
    """Folder of the checkpoints (git-ignored)."""

    def __post_init__(self) -> None:
        bad = [a for a in self.arms if a not in REWARDS]
        if bad:
            raise ValueError(f"unknown arm(s) {', '.join(bad)}; choose from {', '.join(REWARDS)}")
        bad = [b for b in self.baselines if b not in BASELINES]
        if bad:
            raise ValueError(f"unknown baseline(s) {', '.join(bad)}; choose from {', '.join(BASELINES)}")
        if not self.seeds or self.episodes < 1 or min(self.epochs, self.rollouts, self.steps, self.eval_steps) < 1:
            raise ValueError("a study needs >= 1 seed, episode, epoch, rollout and step")

    @property
    def root(self) -> Path:
        return Path(self.results) / self.name

    def run_name(self, arm: str, seed: int) -> str:
        return f"{arm}_s{seed}"

    def train_config(self, arm: str, seed: int) -> TrainConfig:
        extra = {"families": self.families} if self.families else {}
        return TrainConfig(rules=self.rules, reward=arm, seed=seed, epochs=self.epochs, rollouts=self.rollouts,
                           steps=self.steps, lr=self.lr, init=self.init, **extra)


def run_finished(folder: Path, epochs: int) -> bool:
    """last.pt at `epochs` and a detector.pt exported at the same epoch."""
    try:
        last = torch.load(folder / LAST, map_location="cpu", weights_only=True)["epochs_done"]
        det = torch.load(folder / DETECTOR, map_location="cpu", weights_only=True)["meta"]["epochs_done"]
    except Exception:  # missing or torn: not finished
        return False
    return int(last) == epochs and int(det) == epochs


def run_study(spec: StudySpec, progress: bool = True, n_boot: int | None = None) -> dict:
    """Train every arm x seed, evaluate every cell, write the tables; returns the summary (stats.py)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from safeperc.detector.checkpoint import load_policy
    from safeperc.rl.books import closed_loop_book
    from safeperc.rl.report import write_tables
    from safeperc.rl.stats import N_BOOT
    from safeperc.rl.train import train

    root, work = spec.root, Path(spec.work) / spec.name
    stored = root / "study.json"
    if stored.is_file():
        before = json.loads(stored.read_text())["spec"]
        changed = [k for k, v in _jsonable(asdict(spec)).items() if before.get(k) != v]
        if changed:
            raise ValueError(f"{root} holds a study with other settings ({', '.join(changed)}); "
                             "choose another --name or the same settings")
    write_json_atomic(stored, {"spec": _jsonable(asdict(spec)), "provenance": provenance(spec.init)}, indent=2)
    runs = [(arm, seed) for arm in spec.arms for seed in spec.seeds]
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=not progress) as bar:
        t_runs = bar.add_task("study: runs trained", total=len(runs))
        t_epochs = bar.add_task("  epochs of this run", total=spec.epochs)
        for arm, seed in runs:
            folder = work / spec.run_name(arm, seed)
            bar.update(t_runs, description=f"study: training {spec.run_name(arm, seed)}")
            bar.reset(t_epochs, total=spec.epochs)
            if not run_finished(folder, spec.epochs):
                train(spec.train_config(arm, seed), folder, resume=(folder / LAST).is_file(), progress=False,
                      on_epoch=lambda epoch: bar.update(t_epochs, completed=epoch + 1))
            bar.update(t_epochs, completed=spec.epochs)
            for name in SMALL_FILES:
                if (folder / name).is_file():
                    write_text_atomic(root / "runs" / spec.run_name(arm, seed) / name, (folder / name).read_text())
            bar.advance(t_runs)
        bar.update(t_runs, description="study: runs trained")
        config = spec.train_config(spec.arms[0], spec.seeds[0])
        book = closed_loop_book(config.rules, config.controller_rules)
        rule_files = [config.rules] if book.controller is book.reward else [config.rules, config.controller_rules]
        scenarios = eval_scenarios(book, spec.episodes)
        models = [Model(b, b, -1, init_path(spec.init) if b == PRETRAINED else None) for b in spec.baselines]
        models += [Model(spec.run_name(a, s), a, s, work / spec.run_name(a, s) / DETECTOR) for a, s in runs]
        t_cells = bar.add_task("study: cells evaluated", total=len(models) * len(spec.fogs))
        t_steps = bar.add_task("  steps of this cell", total=spec.eval_steps)
        cells = []
        for model in models:
            for fog in spec.fogs:
                bar.update(t_cells, description=f"study: cell {model.name} fog {fog:g}")
                bar.reset(t_steps, total=spec.eval_steps * -(-spec.episodes // 50))  # lockstep batches of 50
                cell, _ = cached_or_driven(root, model, lambda m=model: load_policy(m.detector) if m.detector else None,
                                           book, rule_files, scenarios, fog, spec.eval_steps,
                                           on_step=lambda: bar.advance(t_steps))
                cells.append(cell)
                bar.advance(t_cells)
    return write_tables(cells, root, n_boot or N_BOOT)


def _jsonable(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# =====================================================================================================
# Command line (rulebook study, scripts/study.py): one flag per StudySpec field
# =====================================================================================================
def add_arguments(p: argparse.ArgumentParser) -> None:
    from safeperc.rl.cli import flag_type
    from safeperc.rl.config import _field_docs

    docs = _field_docs(StudySpec)
    for f in fields(StudySpec):
        default = getattr(StudySpec, f.name)
        flag = "--" + f.name.replace("_", "-")
        help_text = docs.get(f.name, "").replace("%", "%%") + f" (default {_show(default)})"
        p.add_argument(flag, dest=f.name, default=default, type=flag_type(f.type), help=help_text)
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _show(v) -> str:
    if isinstance(v, tuple):
        return ",".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) or "empty"
    return str(v)


def spec_from_args(args: argparse.Namespace) -> StudySpec:
    return StudySpec(**{f.name: getattr(args, f.name) for f in fields(StudySpec)})


def run_study_cli(args: argparse.Namespace) -> int:
    import rulebook
    from safeperc.detector.checkpoint import CheckpointError
    from safeperc.rl.cli import _usage_error

    torch.set_num_threads(1)  # as TrainConfig.threads: one torch thread on 2 shared cores
    try:
        spec = spec_from_args(args)
        summary = run_study(spec, progress=not args.quiet)
    except (ValueError, CheckpointError, rulebook.RulebookError, FileNotFoundError) as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    print(f"study written to {spec.root} ({len(summary['fog'])} fog levels); "
          f"recompute with: rulebook eval --from-cells {spec.root} --json")
    return 0
