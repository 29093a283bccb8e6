"""`rulebook pretrain` and `rulebook detect`: the detector's command-line entry points.

Data flow: argparse arguments -> `PretrainConfig` -> rendered frames (dataset.py) -> `pretrain`; or a
checkpoint (default: the shipped one) -> `evaluate_fogs` on held-out frames of a map -> a rich
table or one JSON object. Usage and input errors print one line and exit 2, never a traceback.
`python -m safeperc.detector.cli` offers the same subcommands without the rest of `rulebook`.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys

EVAL_SEED = 90_001  # held-out scenes: pretraining seeds are small integers on the train map
USAGE_ERROR = 2


def parse_fogs(text: str) -> list[float]:
    """"0,20,40" -> [0.0, 20.0, 40.0]; a ValueError names what is wrong."""
    try:
        fogs = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--fog takes comma-separated numbers such as 0,20,40,60, got {text!r}") from None
    if not fogs or any(not 0.0 <= f <= 100.0 for f in fogs):
        raise ValueError(f"--fog densities must lie within 0..100, got {text!r}")
    return fogs


def _usage_error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return USAGE_ERROR


def run_pretrain(args: argparse.Namespace) -> int:
    import torch

    from safeperc.detector.checkpoint import read_checkpoint
    from safeperc.detector.dataset import render_frames
    from safeperc.detector.pretrain import PretrainConfig, pretrain
    from safeperc.world.actors import CLASSES
    from safeperc.world.frames import RANDOM_MAPS
    from safeperc.world.maps import get_map

    if args.minutes <= 0 or args.frames < args.batch_size or args.max_steps < 0 or args.lr <= 0:
        return _usage_error("need --minutes > 0, --lr > 0, --frames >= --batch-size and --max-steps >= 0")
    if args.map != RANDOM_MAPS:
        try:
            get_map(args.map)
        except ValueError as err:
            return _usage_error(str(err))
    config = PretrainConfig(out=args.out, seed=args.seed, minutes=args.minutes, max_steps=args.max_steps,
                            map_name=args.map, frames=args.frames, batch_size=args.batch_size,
                            lr=args.lr, threads=args.threads)
    torch.set_num_threads(config.threads)
    frames = render_frames(config.map_name, config.frames, config.seed, fog=0.0, resolution=config.resolution,
                           progress=not args.quiet)
    words = getattr(args, "argv", None) or sys.argv[1:]  # recorded in the checkpoint's provenance
    command = " ".join(["rulebook", *(shlex.quote(w) for w in words)])
    try:
        path = pretrain(config, frames, CLASSES, progress=not args.quiet, command=command)
    except ValueError as err:  # e.g. resuming a folder trained with other settings
        return _usage_error(str(err))
    print(f"detector written to {path}")
    steps = read_checkpoint(path)["meta"]["steps"]
    if config.max_steps > 0 and steps < config.max_steps:
        # the cosine schedule has not reached its end: this is not the model the step budget describes
        print(f"note: the {config.minutes:g}-minute budget ran out after {steps} of {config.max_steps} steps; "
              f"rerun the same command with a larger --minutes to finish (it resumes)")
    return 0


def run_detect(args: argparse.Namespace) -> int:
    import torch

    from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, CheckpointError, load_policy
    from safeperc.detector.evaluate import evaluate_fogs
    from safeperc.world.maps import get_map

    torch.set_num_threads(args.threads)
    try:
        fogs = parse_fogs(args.fog)
        get_map(args.map)
        if args.images < 1:
            raise ValueError(f"--images must be >= 1, got {args.images}")
        policy = load_policy(args.checkpoint)
    except (ValueError, CheckpointError) as err:
        return _usage_error(str(err))
    metrics = evaluate_fogs(policy, args.map, fogs, args.images, args.seed, progress=not args.json)
    if args.json:
        def clean(x: float) -> float | None:
            return None if math.isnan(x) else round(x, 4)

        print(json.dumps({"fog": {f"{fog:g}": {k: clean(getattr(m, k)) for k in
                                               ("AP", "AP50", "recall", "nearest_in_path_recall",
                                                "AP50_all", "recall_all")}
                                  for fog, m in metrics.items()}}))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"detector {args.checkpoint or SHIPPED_CHECKPOINT} on map {args.map!r}, "
                        f"{args.images} images per fog level")
    for column in ("fog", "AP", "AP50", "recall", "nearest in-path recall", "AP50 (all sizes)",
                   "recall (all sizes)", "objects"):
        table.add_column(column, justify="right")
    for fog, m in metrics.items():
        table.add_row(f"{fog:g}", f"{m.AP:.3f}", f"{m.AP50:.3f}", f"{m.recall:.3f}",
                      f"{m.nearest_in_path_recall:.3f}", f"{m.AP50_all:.3f}", f"{m.recall_all:.3f}",
                      str(m.objects))
    Console().print(table)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `pretrain` and `detect` to a `rulebook` sub-parser set."""
    p = subparsers.add_parser("pretrain", help="pretrain the detector on rendered frames (fog 0)")
    p.add_argument("--out", default="runs/pretrain", help="run folder (resumes if it holds last.pt)")
    p.add_argument("--minutes", type=float, default=15.0, help="training time budget (default 15)")
    p.add_argument("--seed", type=int, default=0, help="seed of frames, weights and augmentation")
    p.add_argument("--frames", type=int, default=24_000, help="rendered training frames (default 24000)")
    p.add_argument("--map", default="random",
                   help="world map to render: random (a new procedural map every 50 frames; default), "
                        "train, eval or random-<seed>")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    p.add_argument("--max-steps", type=int, default=8000,
                   help="stop after this many steps (default 8000, the shipped checkpoint's; 0: no limit)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_pretrain)

    d = subparsers.add_parser("detect", help="evaluate a detector per fog level (AP, AP50, recalls)")
    d.add_argument("checkpoint", nargs="?", default=None,
                   help="detector file (default: the shipped safeperc/checkpoints/detector.pt)")
    d.add_argument("--map", default="eval", help="world map of the held-out frames (default eval)")
    d.add_argument("--fog", default="0,20,40,60", help="comma-separated fog densities 0-100")
    d.add_argument("--images", type=int, default=200, help="held-out images per fog level (default 200)")
    d.add_argument("--seed", type=int, default=EVAL_SEED, help="seed of the held-out scenes")
    d.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    d.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    d.set_defaults(func=run_detect)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m safeperc.detector.cli")
    register(parser.add_subparsers(dest="command", required=True))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    args.argv = argv
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
