"""The RL study driver (`rulebook study`, scripts/study.py): every arm x seed trained, every cell evaluated.

Data flow: a `StudySpec` -> the baselines drive the held-out episodes (evaluate.cached_or_driven)
into RESULTS/NAME/cells/MODEL/fogF.json -> then seed by seed (`study_order`): for each arm a run
folder under WORK/NAME/ARM_sSEED (train.py; checkpoints stay there, out of git), its small files
(config.json, metrics.jsonl, provenance.json) copied to RESULTS/NAME/runs/ARM_sSEED, then that
seed's cells -> report.write_tables of the balanced prefix (all arms x the seeds done so far,
labelled "partial: k of n seeds" until the last) -> RESULTS/NAME/tables.json + tables.md;
RESULTS/NAME/study.json holds the spec and the provenance (code commit, source hash, the starting
checkpoint's sha256); RESULTS/NAME/log.jsonl the wall time of every run trained and cell driven.

Resumable after a kill at any point: a finished run (last.pt at the last epoch and a detector.pt of
the same epoch) is skipped, an unfinished one resumes from its last finished epoch (bit-identical to
an uninterrupted run), a cell whose file holds the same content key is reused; every file is written
atomically (temporary file + rename). `rulebook eval --from-cells RESULTS/NAME` recomputes the tables
from the committed cells alone, of an unfinished study too (its balanced prefix, `balanced_prefix`).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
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
PLACES = ("results", "work")  # where a study lives, not what it is: a moved study still resumes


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


def study_order(spec: StudySpec) -> list[tuple[str, int]]:
    """The (arm, seed) runs in the order the driver trains them: seed by seed, every arm of a seed
    before the next seed, so that any prefix of the study is a balanced one (all arms x the first k
    seeds) rather than five seeds of one arm."""
    return [(arm, seed) for seed in spec.seeds for arm in spec.arms]


def balanced_prefix(cells: Sequence[dict], seeds: Sequence[int], arms: Sequence[str],
                    fogs: Sequence[float]) -> tuple[list[dict], int, int]:
    """The cells of the longest balanced prefix of a study: every one-model arm's cells, and the cells
    of every trained arm for the first k of `seeds`, k the largest number such that every arm has a
    cell at every fog level for each of those seeds. Returns (cells kept, k, cells left out): the
    cells of a seed that only some arms (or fog levels) have are left out, so the tables never compare
    arms over different seeds."""
    have = {(c["arm"], c["seed"], float(c["fog"])) for c in cells}
    k = 0
    for seed in seeds:
        if not all((a, seed, float(f)) in have for a in arms for f in fogs):
            break
        k += 1
    kept_seeds = set(seeds[:k])
    kept = [c for c in cells if c["arm"] not in arms or c["seed"] in kept_seeds]
    return kept, k, len(cells) - len(kept)


def partial_label(k: int, n: int) -> str | None:
    """"partial: k of n seeds" while a study is unfinished (None when every seed is in)."""
    return None if k >= n else f"partial: {k} of {n} seeds"


def _log(root: Path, **event) -> None:
    """One line of RESULTS/NAME/log.jsonl per run trained or cell driven (its wall time: the ETA)."""
    event = {"utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **event}
    root.mkdir(parents=True, exist_ok=True)
    with open(root / "log.jsonl", "a") as f:
        f.write(json.dumps(event) + "\n")


def run_study(spec: StudySpec, progress: bool = True, n_boot: int | None = None, jobs: int = 1) -> dict:
    """Evaluate the baselines, then seed by seed train every arm and evaluate its cells, writing the
    tables of the balanced prefix after each seed (labelled partial until the last); returns the
    summary (stats.py).

    `jobs` > 1 runs the trainings of a seed, then its cells (and the baselines' cells), in that many
    worker processes at once (spawned; one torch thread each). Every run and cell is the one a single
    process gives (each is deterministic under its seed and its cell key), and the tables are written
    from the cells in the same order, so they are the same files; only the progress shown is coarser
    (runs and cells, not epochs and steps)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from safeperc.rl.report import write_tables
    from safeperc.rl.stats import N_BOOT

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"--jobs must be a whole number >= 1, got {jobs!r}")
    root, work = spec.root, Path(spec.work) / spec.name
    stored = root / "study.json"
    if stored.is_file():
        before = json.loads(stored.read_text())["spec"]
        changed = [k for k, v in _jsonable(asdict(spec)).items()
                   if k not in PLACES and before.get(k) != v and not (k == "rules" and _same_rule_file(before[k], v))]
        if changed:
            raise ValueError(f"{root} holds a study with other settings ({', '.join(changed)}); "
                             "choose another --name or the same settings")
    write_json_atomic(stored, {"spec": _jsonable(asdict(spec)), "provenance": provenance(spec.init)}, indent=2)
    runs = study_order(spec)
    baselines = [Model(b, b, -1, init_path(spec.init) if b == PRETRAINED else None) for b in spec.baselines]
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    cells: list[dict] = []
    summary: dict = {}
    pool = None
    if jobs > 1:
        import multiprocessing

        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_one_torch_thread)
    try:
        with Progress(*columns, disable=not progress) as bar:
            t_runs = bar.add_task("study: runs trained", total=len(runs))
            t_epochs = bar.add_task("  epochs of this run", total=spec.epochs, visible=pool is None)
            t_cells = bar.add_task("study: cells evaluated", total=(len(baselines) + len(runs)) * len(spec.fogs))
            t_steps = bar.add_task("  steps of this cell", total=spec.eval_steps, visible=pool is None)

            def evaluate(models: list[Model]) -> None:
                """The cells of `models` x fogs, appended to `cells` in that order (however they finish)."""
                todo = [(model, fog) for model in models for fog in spec.fogs]
                def record(model: Model, fog: float, seconds: float | None) -> None:
                    if seconds is not None:
                        _log(root, event="cell", name=model.name, fog=fog, seconds=seconds)
                    bar.advance(t_cells)

                if pool is None:
                    results = []
                    for model, fog in todo:
                        bar.update(t_cells, description=f"study: cell {model.name} fog {fog:g}")
                        bar.reset(t_steps, total=spec.eval_steps * -(-spec.episodes // 50))  # lockstep batches of 50
                        results.append(_cell_task(spec, model, fog, on_step=lambda: bar.advance(t_steps)))
                        record(model, fog, results[-1][1])
                else:
                    bar.update(t_cells, description=f"study: cells of {', '.join(m.name for m in models)}")
                    futures = {pool.submit(_cell_task, spec, model, fog): (model, fog) for model, fog in todo}
                    for future in as_completed(futures):
                        record(*futures[future], future.result()[1])
                    results = [f.result() for f in futures]  # (in submission order: dicts keep it)
                cells.extend(cell for cell, _ in results)

            def trained(names: list[tuple[str, int]]) -> None:
                """Every (arm, seed) run trained (or found finished), its small files copied to RESULTS."""
                def record(arm: str, seed: int, seconds: float | None) -> None:
                    name = spec.run_name(arm, seed)
                    if seconds is not None:
                        _log(root, event="train", name=name, seconds=seconds)
                    for small in SMALL_FILES:
                        if (work / name / small).is_file():
                            write_text_atomic(root / "runs" / name / small, (work / name / small).read_text())
                    bar.advance(t_runs)

                if pool is None:
                    for arm, seed in names:
                        bar.update(t_runs, description=f"study: training {spec.run_name(arm, seed)}")
                        bar.reset(t_epochs, total=spec.epochs)
                        seconds = _train_task(spec, arm, seed,
                                              on_epoch=lambda epoch: bar.update(t_epochs, completed=epoch + 1))
                        bar.update(t_epochs, completed=spec.epochs)
                        record(arm, seed, seconds)
                else:
                    bar.update(t_runs, description=f"study: training {', '.join(spec.run_name(*n) for n in names)}")
                    futures = {pool.submit(_train_task, spec, arm, seed): (arm, seed) for arm, seed in names}
                    for future in as_completed(futures):
                        record(*futures[future], future.result())

            evaluate(baselines)  # one model each: every prefix of the study needs them
            for k, seed in enumerate(spec.seeds):
                trained([(arm, seed) for arm in spec.arms])
                evaluate([Model(spec.run_name(arm, seed), arm, seed, work / spec.run_name(arm, seed) / DETECTOR)
                          for arm in spec.arms])
                summary = write_tables(cells, root, n_boot or N_BOOT, partial=partial_label(k + 1, len(spec.seeds)))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return summary


def _one_torch_thread() -> None:
    torch.set_num_threads(1)  # as TrainConfig.threads: a worker per core, one torch thread each


_CONTEXT: dict = {}  # per process: the closed-loop book, rule files and held-out scenarios of a spec


def _context(spec: StudySpec):
    from safeperc.rl.books import closed_loop_book

    if spec not in _CONTEXT:
        config = spec.train_config(spec.arms[0], spec.seeds[0])
        book = closed_loop_book(config.rules, config.controller_rules)
        rule_files = [config.rules] if book.controller is book.reward else [config.rules, config.controller_rules]
        _CONTEXT.clear()
        _CONTEXT[spec] = (book, rule_files, eval_scenarios(book, spec.episodes))
    return _CONTEXT[spec]


def _train_task(spec: StudySpec, arm: str, seed: int, on_epoch=None) -> float | None:
    """Train (or resume) one run of the study; the seconds it took, None when it was already finished."""
    from safeperc.rl.train import train

    folder = Path(spec.work) / spec.name / spec.run_name(arm, seed)
    if run_finished(folder, spec.epochs):
        return None
    _rebase_rule_paths(folder, spec.train_config(arm, seed))
    t0 = time.perf_counter()
    train(spec.train_config(arm, seed), folder, resume=(folder / LAST).is_file(), progress=False, on_epoch=on_epoch)
    return round(time.perf_counter() - t0, 1)


def _cell_task(spec: StudySpec, model: Model, fog: float, on_step=None) -> tuple[dict, float | None]:
    """One cell (model x fog), read back or driven; with the seconds driving took (None: read back)."""
    from safeperc.detector.checkpoint import load_policy

    book, rule_files, scenarios = _context(spec)
    t0 = time.perf_counter()
    cell, driven = cached_or_driven(spec.root, model, lambda: load_policy(model.detector) if model.detector else None,
                                    book, rule_files, scenarios, fog, spec.eval_steps, on_step=on_step)
    return cell, round(time.perf_counter() - t0, 1) if driven else None


def _same_rule_file(stored: str | None, now: str | None) -> bool:
    """The default rule file is an absolute path inside the checkout that runs the study: the same file
    of another checkout (same folder and name, e.g. .../rules/repaired.rb) is the same setting. Its
    text is not compared here: a changed text changes every cell's key (the cells are driven again),
    while finished training runs are kept (docs/results.md)."""
    if stored is None or now is None:
        return stored == now
    return Path(stored).parts[-2:] == Path(now).parts[-2:]


def _rebase_rule_paths(folder: Path, config: TrainConfig) -> None:
    """An unfinished run started from another checkout recorded that checkout's rule files: point its
    config.json at this checkout's same files (same folder and name), so that train.py's resume check
    (which refuses other settings) sees the same run. Any other difference is left for it to refuse."""
    path = folder / CONFIG
    if not path.is_file():
        return
    stored = json.loads(path.read_text())
    changed = False
    for key in ("rules", "controller_rules"):
        now = getattr(config, key)
        if stored.get(key) != now and _same_rule_file(stored.get(key), now):
            stored[key], changed = now, True
    if changed:
        write_json_atomic(path, stored, indent=2)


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
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes: a seed's trainings, then its cells, run this many at once (one torch "
                        "thread each; the same runs, cells and tables as one process; default 1)")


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
        summary = run_study(spec, progress=not args.quiet, jobs=args.jobs)
    except (ValueError, CheckpointError, rulebook.RulebookError, FileNotFoundError) as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    print(f"study written to {spec.root} ({len(summary['fog'])} fog levels); "
          f"recompute with: rulebook eval --from-cells {spec.root} --json")
    return 0
