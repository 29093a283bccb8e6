"""What each part of the perception stack's occlusion and radar handling does in the closed loop: the same
episodes driven with the shipped detector through four variants of the stack.

Data flow: make_scenario(family, map eval, 70 001 + i) -> perception/drive.py's `drive` with the shipped
detector's greedy boxes (one call per step for all episodes) and each variant's FusionSpec and
TrackerSpec, rules/repaired.rb's controller -> r2 / r3 / r4 summed over the episodes, and the collisions. Variants:
  shipped            FusionSpec(), TrackerSpec()
  no radar updates   TrackerSpec(radar_updates=False): unpaired returns do not update tracks
  no overlap rules   FusionSpec(exclusive_fraction=inf, hidden_margin=inf): every box measured from all its
                     pixels, no inner edge hidden
  neither            both off: the stack as it was before them

    python benchmarks/ablate_perception.py [--family distractors] [--fog 40] [--episodes 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rulebook  # noqa: E402
from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, load_policy  # noqa: E402
from safeperc.perception.drive import drive  # noqa: E402
from safeperc.perception.fusion import FusionSpec  # noqa: E402
from safeperc.perception.tracker import TrackerSpec  # noqa: E402
from safeperc.world.rules import DEFAULT_RULES  # noqa: E402
from safeperc.world.scenarios import make_scenario  # noqa: E402

NO_OVERLAP = FusionSpec(exclusive_fraction=float("inf"), hidden_margin=float("inf"))


def variants(dt: float) -> dict[str, tuple[FusionSpec, TrackerSpec]]:
    return {"shipped": (FusionSpec(), TrackerSpec(dt=dt)),
            "no radar updates": (FusionSpec(), TrackerSpec(dt=dt, radar_updates=False)),
            "no overlap rules": (NO_OVERLAP, TrackerSpec(dt=dt)),
            "neither": (NO_OVERLAP, TrackerSpec(dt=dt, radar_updates=False))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--family", default="distractors")
    p.add_argument("--fog", type=float, default=40.0)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--checkpoint", default=str(SHIPPED_CHECKPOINT))
    args = p.parse_args(argv)
    book = rulebook.load(DEFAULT_RULES)
    policy = load_policy(args.checkpoint)
    scenarios = [make_scenario(args.family, "eval", 70_001 + i, book.params) for i in range(args.episodes)]
    print(f"{args.family}, fog {args.fog:g}, {args.episodes} episodes (sums over them)")
    print("| variant | r2 | r3 | r4 | collisions |\n|---|---|---|---|---|")
    for name, (fusion, tracker) in variants(float(book.params["dt"])).items():
        driven = drive(book, scenarios, policy, fog=args.fog, batch=len(scenarios), tracker=tracker, fusion=fusion)
        totals = np.array([r.violations.sum(axis=0) for r in driven])
        collisions = sum(r.collided for r in driven)
        print(f"| {name} | {totals[:, 1].sum():,.0f} | {totals[:, 2].sum():,.0f} | {totals[:, 3].sum():,.0f} | "
              f"{collisions} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
