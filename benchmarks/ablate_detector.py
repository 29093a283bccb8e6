"""Short pretraining runs that change one thing at a time around the shipped recipe, scored on map eval.

Usage: .venv/bin/python benchmarks/ablate_detector.py [--variants a,b,...] [--steps 2500] [--threads 1]
                                                      [--out runs/ablate]
Each variant pretrains `--steps` steps (the cosine schedule ends there) on the cached 24,000 random-map
frames of seed 0, then is evaluated greedily on 200 frames of map eval (seed 90001) and 100 held-out
frames of map train (seed 777). A variant whose result is already in OUT/results.jsonl is skipped and
a killed run resumes from its last.pt, so rerunning the same command finishes the table. About
7 minutes a variant with 1 thread; two at once fit the 2 cores (`--variants` splits the work).

The variants swap the model class or the loss inside `safeperc.detector.pretrain` (and the class
`load_policy` builds) for the run: they are experiments, not options of the shipped code.
"""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from rich.console import Console
from rich.table import Table

import safeperc.detector.checkpoint as checkpoint
import safeperc.detector.pretrain as pretraining
from safeperc.detector.dataset import render_frames
from safeperc.detector.evaluate import evaluate
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector, conv_block, grid_sinusoids
from safeperc.detector.pretrain import PretrainConfig
from safeperc.world.actors import CLASSES


class RandomStartDetector(Pix2SeqDetector):
    """The previous initialisation: feature positions N(0, 0.02), every token embedding N(0, 1)."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__(config)
        nn.init.normal_(self.patch_pos, std=0.02)
        nn.init.normal_(self.token_emb.weight)


class TiedEmbeddingDetector(Pix2SeqDetector):
    """Output head shares the token embedding (as Pix2Seq's decoder does)."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__(config)
        self.head.weight = self.token_emb.weight


class Stride4MemoryDetector(Pix2SeqDetector):
    """Cross-attention reads a stride-4 memory: the stride-8 encoder output upsampled plus stride-4 stem
    features (a feature pyramid's top-down step), 576 memory tokens instead of 144."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__(config)
        c1, c2 = config.stem_channels
        side = config.image_size // 4
        self.stem = nn.Identity()
        self.stem4 = nn.Sequential(conv_block(3, c1, 2), conv_block(c1, c2, 2), conv_block(c2, c2, 1))
        self.stem8 = nn.Sequential(conv_block(c2, config.d_model, 2), conv_block(config.d_model, config.d_model, 1))
        self.lateral = nn.Conv2d(c2, config.d_model, 1)
        self.fine_pos = nn.Parameter(0.5 * grid_sinusoids(side, config.d_model)[None])
        self.ln_fine = nn.LayerNorm(config.d_model)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        fine = self.stem4(images)
        x = self.stem8(fine)
        B, C, H, W = x.shape
        x = x.flatten(2).transpose(1, 2) + self.patch_pos
        for block in self.encoder:
            x = block(x)
        x = self.ln_memory(x).transpose(1, 2).reshape(B, C, H, W)
        x = F.interpolate(x, scale_factor=2, mode="nearest") + self.lateral(fine)
        return self.ln_fine(x.flatten(2).transpose(1, 2) + self.fine_pos)


def soft_coordinate_loss(logits: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor,
                         n_bins: int = 96, sigma: float = 1.0) -> torch.Tensor:
    """Cross-entropy against a Gaussian (sigma in bins) around each coordinate target; hard elsewhere."""
    vocab = torch.arange(logits.shape[-1])
    soft = torch.exp(-0.5 * ((vocab - targets.unsqueeze(-1)).float() / sigma) ** 2) * (vocab < n_bins)
    soft = soft / soft.sum(-1, keepdim=True)
    target = torch.where((targets < n_bins).unsqueeze(-1), soft, F.one_hot(targets, logits.shape[-1]).float())
    ce = -(target * torch.log_softmax(logits, dim=-1)).sum(-1)
    return (ce * weights).sum() / weights.sum()


@dataclass(frozen=True)
class Variant:
    name: str
    what: str
    model: type[Pix2SeqDetector] = Pix2SeqDetector
    loss: object = None
    changes: dict = field(default_factory=dict)


VARIANTS = {v.name: v for v in [
    Variant("shipped", "the shipped recipe: sinusoidal starts, lr 1e-3"),
    Variant("random-start-lr3e-4", "the previous recipe: random starts, lr 3e-4", RandomStartDetector,
            changes={"lr": 3e-4}),
    Variant("random-start", "random starts (N(0, 0.02) positions, N(0, 1) embeddings)", RandomStartDetector),
    Variant("lr3e-4", "lr 3e-4", changes={"lr": 3e-4}),
    Variant("lr2e-3", "lr 2e-3", changes={"lr": 2e-3}),
    Variant("tied", "output head tied to the token embedding", TiedEmbeddingDetector),
    Variant("soft-coordinates", "Gaussian coordinate targets (sigma 1 bin)", loss=soft_coordinate_loss),
    Variant("stride4-memory", "stride-4 memory for cross-attention", Stride4MemoryDetector),
]}


@contextlib.contextmanager
def swapped(variant: Variant) -> Iterator[None]:
    """Swap the model class that `pretrain` builds and `load_policy` loads, and the loss, for one run."""
    saved = pretraining.Pix2SeqDetector, checkpoint.Pix2SeqDetector, pretraining.sequence_loss
    pretraining.Pix2SeqDetector = checkpoint.Pix2SeqDetector = variant.model
    if variant.loss is not None:
        pretraining.sequence_loss = variant.loss
    try:
        yield
    finally:
        pretraining.Pix2SeqDetector, checkpoint.Pix2SeqDetector, pretraining.sequence_loss = saved


def run_variant(variant: Variant, steps: int, threads: int, out: Path) -> dict:
    config = PretrainConfig(out=str(out / variant.name), max_steps=steps, minutes=600, threads=threads,
                            **variant.changes)
    frames = render_frames(config.map_name, config.frames, config.seed, fog=0.0, resolution=config.resolution,
                           progress=False)
    with swapped(variant):
        path = pretraining.pretrain(config, frames, CLASSES, progress=True)
        policy = checkpoint.load_policy(path)
    meta = checkpoint.read_checkpoint(path)["meta"]
    result = {"variant": variant.name, "steps": steps, "threads": threads,
              "train_seconds": meta["train_seconds"], "final_loss": meta["final_loss"]}
    for map_name, n, seed in (("eval", 200, 90_001), ("train", 100, 777)):
        metrics = evaluate(policy, render_frames(map_name, n, seed, fog=0.0, resolution=config.resolution,
                                                 progress=False))
        result[map_name] = {"AP50": metrics.AP50, "AP50_all": metrics.AP50_all, "recall": metrics.recall,
                            "nearest_in_path_recall": metrics.nearest_in_path_recall}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names (default all)")
    parser.add_argument("--steps", type=int, default=2500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/ablate"))
    args = parser.parse_args()
    names = [n for n in args.variants.split(",") if n]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        parser.error(f"unknown variants {unknown}; choose from {', '.join(VARIANTS)}")
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "results.jsonl"
    done = {}
    if results_path.is_file():
        for line in results_path.read_text().splitlines():
            row = json.loads(line)
            if row["steps"] == args.steps:
                done[row["variant"]] = row
    for name in names:
        if name not in done:
            done[name] = run_variant(VARIANTS[name], args.steps, args.threads, args.out)
            with results_path.open("a") as f:  # one whole line per finished variant
                f.write(json.dumps(done[name]) + "\n")
    table = Table(title=f"{args.steps} pretraining steps per variant; greedy AP50 at fog 0")
    for column in ("variant", "what changes", "map eval AP50", "AP50 (all sizes)", "recall", "nearest in-path",
                   "map train AP50", "loss"):
        table.add_column(column)
    for name in names:
        row = done[name]
        table.add_row(name, VARIANTS[name].what, f"{row['eval']['AP50']:.3f}", f"{row['eval']['AP50_all']:.3f}",
                      f"{row['eval']['recall']:.3f}", f"{row['eval']['nearest_in_path_recall']:.3f}",
                      f"{row['train']['AP50']:.3f}", f"{row['final_loss']:.3f}")
    Console().print(table)


if __name__ == "__main__":
    main()
