"""Detector timings on this machine: training step, sampling per image (single and batched), evaluation.

Usage: .venv/bin/python benchmarks/bench_detector.py [CHECKPOINT] [--threads 2]
Uses the shipped checkpoint by default; images are random (timings do not depend on content, only
on the number of decoded tokens, which is fixed at the full sequence length by the rules' EOS slot).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from safeperc.detector.augment import training_sequence
from safeperc.detector.checkpoint import load_policy
from safeperc.detector.dataset import synthetic_frames
from safeperc.detector.evaluate import evaluate
from safeperc.detector.policy import to_model_input
from safeperc.detector.pretrain import sequence_loss


def timed(fn, repeats: int) -> float:
    """Median seconds of `fn()` over `repeats` runs after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="?", default=None)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.checkpoint)
    tok, size = policy.tokenizer, policy.tokenizer.image_size
    frames = synthetic_frames(64, seed=0, n_classes=tok.n_classes, resolution=size, max_boxes=4)
    rng = np.random.default_rng(0)
    model = policy.model
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

    def train_step(batch: int = 16) -> None:
        n_objects = policy.rules.max_objects
        seqs = [training_sequence(tok, *frames.frame_boxes(i), n_objects, rng) for i in range(batch)]
        inputs, targets, weights = (torch.as_tensor(np.stack(x)) for x in zip(*seqs))
        loss = sequence_loss(model(to_model_input(frames.images[:batch]), inputs), targets, weights)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()

    state = {k: v.clone() for k, v in model.state_dict().items()}
    rows = [("training step, batch 16", 1000 * timed(train_step, 10), "ms/step")]
    model.load_state_dict(state)  # the benchmark must not change the policy it samples with
    generator = torch.Generator().manual_seed(0)
    for batch in (1, 5, 32):
        sec = timed(lambda b=batch: policy.sample(frames.images[:b], 1.0, generator), 10)
        rows.append((f"sample, batch {batch} ({policy.rules.length} tokens)", 1000 * sec / batch, "ms/image"))
    tokens = policy.sample(frames.images[:5], 1.0, generator).tokens
    backward = lambda: policy.log_prob(frames.images[:5], tokens).sum().backward()  # noqa: E731
    rows.append(("log_prob + backward, batch 5", 1000 * timed(backward, 10), "ms/batch"))
    t0 = time.perf_counter()
    evaluate(policy, frames)
    rows.append(("evaluation (greedy + pycocotools)", len(frames) / (time.perf_counter() - t0), "images/s"))

    table = Table(title=f"detector benchmark, {args.threads} torch threads, "
                        f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f}M parameters, {size}px")
    for col in ("what", "value", "unit"):
        table.add_column(col)
    for what, value, unit in rows:
        table.add_row(what, f"{value:.1f}", unit)
    Console().print(table)


if __name__ == "__main__":
    main()
