"""`rulebook sim`: run one closed-loop episode and write it as an animated GIF.

Data flow: flags -> rulebook.load(--rules) -> loop.run_episode(scenario, seed, fog, perception) ->
gif.write_episode_gif(--out), and a table of per-rule totals on stdout. Exit codes: 0 success,
2 usage or input errors (bad flags, unreadable rule file, unwritable output).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safeperc.world.maps import MAPS
from safeperc.world.scenarios import FAMILIES

PERCEPTIONS = ("ground_truth", "perfect_boxes", "blind")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `sim` subcommand."""
    p = subparsers.add_parser("sim", description=__doc__.splitlines()[0],
                              help="run one closed-loop episode in the PyBullet world and write a GIF")
    p.add_argument("--map", choices=tuple(MAPS), default="train", help="road map (default: train)")
    p.add_argument("--scenario", choices=FAMILIES, default="lead_brake", help="scenario family")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    p.add_argument("--fog", type=float, default=0.0, help="fog density 0-100 (default: 0)")
    p.add_argument("--out", type=Path, default=Path("ep.gif"), help="output GIF (default: ep.gif)")
    p.add_argument("--steps", type=int, default=100, help="steps of dt (default: 100)")
    p.add_argument("--rules", default="repaired",
                   help="rule file: a path, or `repaired` (rules/repaired.rb, the default) or `paper`")
    p.add_argument("--resolution", type=int, default=96, help="camera resolution in pixels (default: 96)")
    p.add_argument("--perception", choices=PERCEPTIONS, default="ground_truth",
                   help="what the controller sees (default: ground_truth; perfect_boxes: exact 2D boxes "
                        "through radar + tracker; blind sees nothing)")
    p.set_defaults(func=cmd_sim)


def _usage_error(message: str) -> int:
    print(f"rulebook sim: error: {message}", file=sys.stderr)
    return 2


def cmd_sim(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    import rulebook
    from safeperc.world.camera import CameraSpec
    from safeperc.world.gif import write_episode_gif
    from safeperc.world.loop import blind, run_episode

    # The world runs no torch code: rendering and the numpy scorer are single-threaded already.
    if not 0.0 <= args.fog <= 100.0:
        return _usage_error(f"--fog must be within 0..100, got {args.fog:g}")
    if args.steps < 1:
        return _usage_error(f"--steps must be >= 1, got {args.steps}")
    if not 16 <= args.resolution <= 1024:
        return _usage_error(f"--resolution must be within 16..1024, got {args.resolution}")
    from safeperc.world.rules import rule_file

    try:
        rules = rule_file(args.rules)
    except FileNotFoundError as e:
        return _usage_error(str(e))
    if not args.out.parent.exists():
        return _usage_error(f"output folder {str(args.out.parent)!r} does not exist")
    try:
        book = rulebook.load(rules)
    except rulebook.RulebookError as e:
        return _usage_error(str(e))
    if args.perception == "perfect_boxes":
        from safeperc.perception.stack import TrackedPerception, perfect_boxes

        perception = TrackedPerception(perfect_boxes)
    else:
        perception = "ground_truth" if args.perception == "ground_truth" else blind
    try:
        result = run_episode(book, args.scenario, perception, map_name=args.map, seed=args.seed,
                             fog=args.fog, steps=args.steps, camera=CameraSpec(resolution=args.resolution),
                             keep_frames=True)
    except (ValueError, rulebook.RulebookError) as e:
        return _usage_error(str(e))
    try:
        write_episode_gif(result, args.out)
    except OSError as e:
        return _usage_error(f"cannot write {str(args.out)!r}: {e.strerror or e}")
    title = f"{args.scenario} on {args.map}, seed {args.seed}, fog {args.fog:g}, {args.perception}"
    table = Table(title=title)
    table.add_column("rule")
    table.add_column("total violation", justify="right")
    for name, total in result.totals.items():
        table.add_row(name, f"{total:.4g}")
    console = Console()
    console.print(table)
    ended = f", ended by a collision at {result.collision.impact_speed:.2f} m/s" if result.collision else ""
    console.print(f"wrote {args.out} ({len(result.commands)} frames{ended})")
    return 0
