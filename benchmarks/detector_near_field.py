"""In-path recall of detectors by gap bin: does a checkpoint find the near-field objects (0-3 m,
some filling the frame) that issue 13 added to the training frames?

Data flow: held-out frames of one map (detector.dataset.render_frames, cached; the frames place 20 %
of in-path objects at 0-3 m, world/frames.NEAR_FIELD_SHARE) -> each checkpoint's greedy boxes with
score >= 0.5 (the ones that reach fusion) -> matched_truth (IoU >= 0.5, one box per object, any class,
as `rulebook detect`'s recall) -> per gap bin: in-path objects found / in-path objects.

    python benchmarks/detector_near_field.py OLD.pt NEW.pt [--images 600] [--map eval] [--seed 90001] [--json]

Every checkpoint sees the same frames, so differences are the models'. No size floor here (the
objects that matter to the controller are counted whatever their height).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from safeperc.detector.checkpoint import load_policy  # noqa: E402
from safeperc.detector.dataset import FrameSet, render_frames  # noqa: E402
from safeperc.detector.evaluate import matched_truth  # noqa: E402

BINS = ((0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, 30.0), (30.0, 150.0))  # m, gap along the lane


def in_path_recall_by_gap(path: Path, frames: FrameSet, score_threshold: float = 0.5) -> dict:
    """{"0-1": {"found": n, "objects": n, "recall": x}, ...} for the in-path objects of `frames`."""
    policy = load_policy(path)
    found = {b: 0 for b in BINS}
    total = {b: 0 for b in BINS}
    with torch.no_grad():
        for start in range(0, len(frames), 32):
            dets = policy.detect(frames.images[start:start + 32])
            for j, det in enumerate(dets):
                i = start + j
                truth, _ = frames.frame_boxes(i)
                hit = matched_truth(truth, det.boxes[det.scores >= score_threshold])
                for k in np.flatnonzero(frames.in_path[i, :len(truth)]):
                    gap = float(frames.distance[i, k])
                    for lo, hi in BINS:
                        if lo <= gap < hi:
                            total[(lo, hi)] += 1
                            found[(lo, hi)] += int(hit[k])
    return {f"{lo:g}-{hi:g}": {"found": found[(lo, hi)], "objects": total[(lo, hi)],
                               "recall": found[(lo, hi)] / total[(lo, hi)] if total[(lo, hi)] else None}
            for lo, hi in BINS}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--images", type=int, default=600)
    p.add_argument("--map", default="eval")
    p.add_argument("--seed", type=int, default=90001)
    p.add_argument("--fog", type=float, default=0.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    frames = render_frames(args.map, args.images, args.seed, fog=args.fog, resolution=96, progress=False)
    out = {str(c): in_path_recall_by_gap(c, frames) for c in args.checkpoints}
    if args.json:
        print(json.dumps(out))
        return 0
    bins = [f"{lo:g}-{hi:g} m" for lo, hi in BINS]
    print(f"in-path recall by gap, map {args.map}, fog {args.fog:g}, {args.images} frames (seed {args.seed})\n")
    print("| checkpoint | " + " | ".join(bins) + " |")
    print("|---" * (len(bins) + 1) + "|")
    for c, per in out.items():
        cells = [f"{e['recall']:.3f} ({e['found']}/{e['objects']})" if e["recall"] is not None else "–"
                 for e in per.values()]
        print(f"| {c} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
