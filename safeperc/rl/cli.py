"""`rulebook train` and `rulebook eval`: the command-line entry points of RL fine-tuning.

Data flow: argparse -> `TrainConfig` -> train.train (a run folder); or run folders -> evaluate.drive
on held-out scenarios per fog level (+ ground truth, + the starting checkpoint) -> evaluate.summarize
-> report/results.json, tables.md and figures.py's PNGs, and a table (or one JSON object) on stdout.
Usage and input errors print one line on stderr and exit 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

USAGE_ERROR = 2


def _usage_error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return USAGE_ERROR


def run_train(args: argparse.Namespace) -> int:
    import torch

    import rulebook
    from safeperc.detector.checkpoint import CheckpointError
    from safeperc.rl.config import TrainConfig
    from safeperc.rl.train import train

    try:
        if args.out is None:
            raise ValueError("--out runs/NAME is required")
        config = TrainConfig(rules=args.rules, reward=args.reward, beta=args.beta, estimator=args.estimator,
                             epochs=args.epochs, rollouts=args.rollouts, steps=args.steps, seed=args.seed,
                             init=args.init, threads=args.threads)
        torch.set_num_threads(config.threads)  # deliberate: see TrainConfig.threads
        path = train(config, Path(args.out), resume=args.resume, progress=not args.quiet)
    except (ValueError, CheckpointError, rulebook.RulebookError, FileNotFoundError) as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    print(f"fine-tuned detector written to {path}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    import torch

    import rulebook
    from safeperc.detector.checkpoint import CheckpointError
    from safeperc.detector.cli import parse_fogs
    from safeperc.rl.report import EvalRequest, evaluate_runs

    torch.set_num_threads(args.threads)
    try:
        fogs = parse_fogs(args.fog)
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        request = EvalRequest(runs=tuple(Path(r) for r in args.runs), fogs=tuple(fogs), episodes=args.episodes,
                              out=Path(args.out), steps=args.steps)
        summary = evaluate_runs(request, progress=not args.json)
    except (ValueError, CheckpointError, rulebook.RulebookError, FileNotFoundError) as err:
        return _usage_error(str(err).splitlines()[0] if str(err) else type(err).__name__)
    if args.json:
        print(json.dumps(summary))
        return 0
    from rich.console import Console
    from rich.markdown import Markdown

    Console().print(Markdown((Path(args.out) / "tables.md").read_text()))
    print(f"report written to {args.out}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `train` and `eval` to a `rulebook` sub-parser set."""
    from safeperc.rl.config import ESTIMATORS, REWARDS

    p = subparsers.add_parser("train", help="fine-tune the detector with rulebook rewards (Algorithms 1-2)")
    p.add_argument("--rules", default="rules/paper.rb", help="rule file of the reward (default rules/paper.rb)")
    p.add_argument("--reward", choices=REWARDS, default="rb", help="pc (beta=1), rb (beta=0) or mix (--beta)")
    p.add_argument("--beta", type=float, default=0.5, help="perception weight of mix (default 0.5)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="paper",
                   help="paper: V-D rewards; loo: REINFORCE with a leave-one-out baseline")
    p.add_argument("--epochs", type=int, default=20, help="max_epoch (default 20)")
    p.add_argument("--rollouts", type=int, default=5, help="max_traj, rollouts per epoch (default 5)")
    p.add_argument("--steps", type=int, default=100, help="T, steps per rollout (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init", default=None, help="detector to start from (default: the shipped checkpoint)")
    p.add_argument("--out", default=None, metavar="runs/NAME", help="run folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out after its last finished epoch")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1; see docs/results.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_train)

    e = subparsers.add_parser("eval", help="Tables I-III, regret and figures for fine-tuned runs")
    e.add_argument("runs", nargs="+", metavar="runs/NAME", help="run folders written by `rulebook train`")
    e.add_argument("--fog", default="0,20,40,60", help="comma-separated fog densities 0-100")
    e.add_argument("--episodes", type=int, default=50, help="held-out episodes per fog level (default 50)")
    e.add_argument("--steps", type=int, default=100, help="steps per episode (default 100)")
    e.add_argument("--out", default="report", help="report folder (default report/)")
    e.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    e.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    e.set_defaults(func=run_eval)
