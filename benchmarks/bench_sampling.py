"""Cost of sampling the detector (the RL rollouts' main cost) against the batch size: why splitting an
epoch's 5 rollouts over two processes does not halve it.

Data flow: 10 frames of map train (world.frames.sample_frames, seed 0) -> `DetectorPolicy.sample` at T = 1
(the rollouts' sampling: token by token with a KV cache) on the first B frames, one torch thread ->
CPU time per batch and per frame, best of 5 after a warm-up call, and the longest sampled sequence (decoder steps).

    python benchmarks/bench_sampling.py [--batches 1,2,3,5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safeperc.detector.checkpoint import load_policy  # noqa: E402
from safeperc.world.frames import sample_frames  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", default="1,2,3,5")
    args = p.parse_args(argv)
    sizes = [int(b) for b in args.batches.split(",")]
    torch.set_num_threads(1)
    policy = load_policy()
    frames = np.stack([f.rgb for f in sample_frames("train", max(sizes), seed=0)])
    policy.sample(frames[:1])  # warm-up: the first call allocates
    print("| frames per batch | ms per batch | ms per frame | decoder steps |\n|---|---|---|---|")
    for b in sizes:
        best, steps = float("inf"), 0
        for _ in range(5):
            t0 = time.process_time()
            s = policy.sample(frames[:b], generator=torch.Generator().manual_seed(0))
            best = min(best, time.process_time() - t0)
            steps = int(s.mask.sum(1).max())
        print(f"| {b} | {1000 * best:.0f} | {1000 * best / b:.0f} | {steps} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
