"""One closed-loop episode, step by step: what the controller saw against the truth (a collision's why).

Data flow: make_scenario(family, map eval, seed) -> perception.drive (the detector's greedy boxes ->
radar + fusion + tracker, rules/repaired.rb's controller) -> per step: ego speed and command, the true
in-path gaps, the perceived in-path gaps, and every confirmed track within 4 m of the true in-path gap
(id, gap, lateral, misses, class index of world.actors.CLASSES).

    python benchmarks/trace_episode.py [CHECKPOINT] --family ped_crossing --seed 70001 --fog 40
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rulebook  # noqa: E402
from safeperc.detector.checkpoint import load_policy  # noqa: E402
from safeperc.perception.drive import drive  # noqa: E402
from safeperc.world.scenarios import make_scenario  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", nargs="?", default=None, help="detector file (default: the shipped one)")
    p.add_argument("--family", default="ped_crossing")
    p.add_argument("--seed", type=int, default=70_001)
    p.add_argument("--fog", type=float, default=40.0)
    p.add_argument("--rules", default="rules/repaired.rb")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    book = rulebook.load(args.rules)
    scenario = make_scenario(args.family, "eval", args.seed, book.params)
    policy = load_policy(args.checkpoint) if args.checkpoint else load_policy()
    r = drive(book, [scenario], policy, fog=args.fog, batch=1)[0]
    truth, seen, dt = r.realization, r.perceived_realization, float(book.params["dt"])
    print(f"{args.family} seed {args.seed} fog {args.fog:g}: collision {r.collision}")
    for t in range(len(truth["ego.v"])):
        ip = truth["obj.in_path"][t]
        gaps = [round(float(d), 1) for d, i in zip(truth["obj.d"][t], ip) if i]
        perceived = [round(float(d), 1) for d, i in zip(seen["obj.d"][t], seen["obj.in_path"][t]) if i]
        g = float(truth["obj.d"][t][np.argmax(ip)]) if ip.any() else None
        near = [(tv.track_id, round(tv.gap, 1), round(tv.lateral, 2), tv.misses, tv.cls)
                for tv in (r.tracks[t] if t < len(r.tracks) else ()) if g is not None and abs(tv.gap - g) < 4]
        print(f"t={t * dt:4.1f} v={float(truth['ego.v'][t]):5.2f} a={float(truth['ego.a'][t]):5.2f} "
              f"true in-path {gaps} perceived in-path {perceived} tracks near {near}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
