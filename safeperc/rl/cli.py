"""`rulebook train`, `rulebook eval` and `rulebook study`: the command-line entry points of RL fine-tuning.

Data flow: argparse -> `TrainConfig` (one flag per field, its docstring as help, its default the
field's: generated, so every setting is reachable and has one default) -> train.train (a run
folder); or run folders and baselines -> report.evaluate (cells, seed-level tables, figures in
--out) -> the tables, or with --json evaluate.baseline_json; or --from-cells DIR ->
report.from_cells -> stats.contract_json; or `rulebook study` -> study.run_study.
Usage and input errors print one line on stderr and exit 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import MISSING, fields
from pathlib import Path

USAGE_ERROR = 2
TRAIN_ONLY = ("out", "resume", "quiet")  # flags of `rulebook train` that are not TrainConfig fields


def _usage_error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return USAGE_ERROR


def _errors():
    import rulebook
    from safeperc.detector.checkpoint import CheckpointError

    return (ValueError, CheckpointError, rulebook.RulebookError, FileNotFoundError)


def run_train(args: argparse.Namespace) -> int:
    import torch

    from safeperc.rl.config import TrainConfig
    from safeperc.rl.train import train

    try:
        if args.out is None:
            raise ValueError("--out runs/NAME is required")
        config = TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})
        torch.set_num_threads(config.threads)  # deliberate: see TrainConfig.threads
        path = train(config, Path(args.out), resume=args.resume, progress=not args.quiet)
    except _errors() as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    print(f"fine-tuned detector written to {path}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    import torch

    from safeperc.detector.cli import parse_fogs
    from safeperc.rl import stats
    from safeperc.rl.evaluate import baseline_json
    from safeperc.rl.report import EvalRequest, evaluate, from_cells, print_json

    torch.set_num_threads(args.threads)
    try:
        if args.from_cells is not None:
            if args.runs or args.baselines is not None:
                raise ValueError("--from-cells recomputes the tables of recorded cells: give no runs or --baselines")
            summary = from_cells(Path(args.from_cells), write=not args.json)
            if args.json:
                print_json(stats.contract_json(summary))
            else:
                _print_tables(Path(args.from_cells) / "tables.md")
            return 0
        fogs = parse_fogs(args.fog)
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        baselines = tuple(b.strip() for b in (args.baselines or "ground-truth,pretrained").split(",") if b.strip())
        request = EvalRequest(runs=tuple(Path(r) for r in args.runs), fogs=tuple(fogs), episodes=args.episodes,
                              out=Path(args.out), steps=args.steps, baselines=baselines, rules=args.rules,
                              figures=not args.no_figures)
        cells, _ = evaluate(request, progress=not args.json)
    except _errors() as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    if args.json:
        print_json(baseline_json(cells))
        return 0
    _print_tables(Path(args.out) / "tables.md")
    print(f"report written to {args.out}")
    return 0


def _print_tables(path: Path) -> None:
    from rich.console import Console
    from rich.markdown import Markdown

    Console().print(Markdown(path.read_text()))


def flag_type(annotation: str):
    """argparse `type` of a dataclass field from its annotation (a string: postponed annotations):
    tuples are comma-separated, `X | None` takes "none"; the function's name is what argparse's error
    message shows."""
    if annotation.startswith("tuple"):
        item = float if "float" in annotation else int if "int" in annotation else str

        def comma_separated(text: str) -> tuple:
            return tuple(item(x) for x in text.split(",") if x.strip())

        comma_separated.__name__ = f"comma-separated {item.__name__}"
        return comma_separated
    base = annotation.replace("| None", "").strip()
    inner = {"int": int, "float": float, "str": str}[base]
    if "None" not in annotation:
        return inner

    def or_none(text: str):
        return None if text.lower() == "none" else inner(text)

    or_none.__name__ = f"{base} or none"
    return or_none


def add_train_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field (module docstring); `--x-y` for field x_y."""
    from safeperc.rl.config import ESTIMATORS, REWARDS, TrainConfig

    docs = TrainConfig.field_docs()
    choices = {"reward": REWARDS, "estimator": ESTIMATORS}
    for f in fields(TrainConfig):
        default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        help_text = docs[f.name].replace("%", "%%") + f" (default: {shown if shown != '' else 'none'})"
        flag = "--" + f.name.replace("_", "-")
        if f.type == "bool":
            p.add_argument(flag, dest=f.name, default=default, action=argparse.BooleanOptionalAction, help=help_text)
        else:
            p.add_argument(flag, dest=f.name, default=default, type=flag_type(f.type),
                           choices=choices.get(f.name), help=help_text)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `train`, `eval` and `study` to a `rulebook` sub-parser set."""
    from safeperc.rl.study import add_arguments, run_study_cli

    p = subparsers.add_parser("train", help="fine-tune the detector with rulebook rewards (Algorithms 1-2)")
    add_train_config_flags(p)
    p.add_argument("--out", default=None, metavar="runs/NAME", help="run folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out after its last finished epoch")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_train)

    e = subparsers.add_parser("eval", help="seed-level Tables I-III for baselines and fine-tuned runs")
    e.add_argument("runs", nargs="*", metavar="runs/NAME", help="run folders written by `rulebook train`")
    e.add_argument("--baselines", default=None,
                   help="comma-separated one-model arms: ground-truth, perfect-boxes, pretrained "
                        "(default ground-truth,pretrained)")
    e.add_argument("--rules", default=None,
                   help="rule file of the reward and controller (default: the runs' own, else rules/repaired.rb)")
    e.add_argument("--fog", default="0,20,40,60", help="comma-separated fog densities 0-100")
    e.add_argument("--episodes", type=int, default=50, help="held-out episodes per fog level (default 50)")
    e.add_argument("--steps", type=int, default=100, help="steps per episode (default 100)")
    e.add_argument("--out", default="report", help="report folder (default report/)")
    e.add_argument("--from-cells", default=None, metavar="DIR",
                   help="recompute the tables from the cells recorded under DIR/cells (a study's results folder)")
    e.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    e.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    e.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    e.set_defaults(func=run_eval)

    s = subparsers.add_parser("study", help="train every arm x seed and evaluate every cell (resumable)")
    add_arguments(s)
    s.set_defaults(func=run_study_cli)
