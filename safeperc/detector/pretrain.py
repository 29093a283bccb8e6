"""Pretraining the detector on rendered frames: the paper's COCO step, done on simulator data.

Data flow: `FrameSet` (dataset.py) -> batches of (image, Pix2Seq training sequence) -> cross-entropy
on the decoder's logits -> Adam (lr 1e-3, not the paper's 1e-4: see `PretrainConfig.lr`; gradient
clipping 1.0) -> `last.pt` (the resumable training state, written atomically each epoch and when the
budget runs out) and `detector.pt` (the exported detector that `load_policy` reads). Reads top to
bottom, CleanRL-style.

Determinism: the model's initial weights come from `seed`; epoch e's frame order from (seed, e) and
batch b's augmentation from (seed, e, b). A run killed and resumed therefore trains on exactly the
batches an uninterrupted run would (the time budget decides only where it stops).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from safeperc.detector.augment import color_jitter, hflip, sequence_length, training_sequence
from safeperc.detector.checkpoint import export_detector, save_atomic
from safeperc.detector.dataset import FrameSet
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.policy import to_model_input
from safeperc.detector.tokenizer import Tokenizer


@dataclass(frozen=True)
class PretrainConfig:
    out: str = "runs/pretrain"
    """Folder for last.pt (resumable state) and detector.pt (the exported detector)."""
    seed: int = 0
    """Seeds the rendered frames, the initial weights, the frame order and the augmentation."""
    minutes: float = 15.0
    """Training time budget in minutes (wall clock, summed over resumes; rendering not included)."""
    max_steps: int = 8_000
    """Stop after this many optimizer steps in total (0: no limit; the time budget still applies). The
    default is the shipped checkpoint's budget (12.8 minutes on 2 idle cores); the cosine schedule
    is set by steps, not time, so the result does not depend on the machine's speed."""
    map_name: str = "random"
    """World map of the training frames; "random" draws them from many procedural maps (the stand-in for
    the paper's COCO pretraining: never the evaluation map)."""
    frames: int = 24_000
    """Number of rendered training frames (fog 0 only, as in the paper)."""
    resolution: int = 96
    """Camera image side in pixels (the model's input size and, by default, the number of bins)."""
    max_objects: int = 10
    """Objects per sequence; real objects beyond this many (the farthest) are dropped."""
    batch_size: int = 16
    """Frames per optimizer step."""
    lr: float = 1e-3
    """Adam learning rate. The paper's 1e-4 fine-tunes a pretrained ViT; from scratch within 15 minutes
    on 2 cores 1e-3 learned faster (docs/detector.md)."""
    grad_clip: float = 1.0
    """Gradient-norm clipping (the paper's)."""
    eos_weight: float = 0.1
    """Loss weight of the EOS token (Pix2Seq)."""
    hflip: bool = True
    """Mirror half of the training images left-right."""
    color_jitter: float = 0.25
    """Brightness, contrast and per-channel gain jitter of each training image (0: none)."""
    warmup_steps: int = 200
    """Linear learning-rate warm-up; with `max_steps` set, a cosine decay to 0 follows."""
    threads: int = 2
    """torch CPU threads (the machine has 2 cores; oversubscription made training 17x slower)."""


def load_resumable(path: Path) -> dict | None:
    if not path.is_file():
        return None
    return torch.load(path, map_location="cpu", weights_only=False)


def make_batch(frames: FrameSet, index: np.ndarray, tokenizer: Tokenizer, config: PretrainConfig,
               rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Frames at `index` -> (images (B, 3, S, S), inputs (B, L), targets (B, L), weights (B, L))."""
    images, inputs, targets, weights = [], [], [], []
    for i in index:
        image = frames.images[i]
        boxes, classes = frames.frame_boxes(i)
        if config.hflip and rng.random() < 0.5:
            image, boxes = hflip(image, boxes, image.shape[1])
        if config.color_jitter > 0:
            image = color_jitter(image, rng, config.color_jitter)
        seq_in, seq_target, seq_weight = training_sequence(tokenizer, boxes, classes, config.max_objects, rng,
                                                           config.eos_weight)
        images.append(image)
        inputs.append(seq_in)
        targets.append(seq_target)
        weights.append(seq_weight)
    return (to_model_input(np.stack(images)), torch.as_tensor(np.stack(inputs)),
            torch.as_tensor(np.stack(targets)), torch.as_tensor(np.stack(weights)))


def learning_rate(config: PretrainConfig, step: int) -> float:
    """The rate of optimizer step `step` (0-based): warm-up, then cosine to 0 over `max_steps` if set.

    A function of the step alone, so a resumed run follows the same schedule."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    if config.max_steps <= 0:
        return config.lr
    progress = (step - config.warmup_steps) / max(1, config.max_steps - config.warmup_steps)
    return config.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def sequence_loss(logits: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted mean cross-entropy; logits (B, L, V), targets and weights (B, L)."""
    ce = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), reduction="none").view_as(weights)
    return (ce * weights).sum() / weights.sum()


def pretrain(config: PretrainConfig, frames: FrameSet, classes: tuple[str, ...],
             progress: bool = True, command: str = "") -> Path:
    """Train (or resume) in `config.out` until the time or step budget; returns the detector.pt path."""
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    state_path, detector_path = out / "last.pt", out / "detector.pt"

    # ---- model, tokenizer, optimizer --------------------------------------------------------------
    tokenizer = Tokenizer(classes, image_size=config.resolution, n_bins=config.resolution)
    if frames.images.shape[1:] != (config.resolution, config.resolution, 3):
        raise ValueError(f"frames are {frames.images.shape[1:]}, the config wants {config.resolution} px")
    torch.manual_seed(config.seed)
    model_config = DetectorConfig(vocab_size=tokenizer.vocab_size, max_len=sequence_length(config.max_objects),
                                  image_size=config.resolution, coordinate_bins=tokenizer.n_bins)
    model = Pix2SeqDetector(model_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    epoch, batch, step, elapsed, history = 0, 0, 0, 0.0, []

    # ---- resume -----------------------------------------------------------------------------------
    saved = load_resumable(state_path)
    if saved is not None:
        if saved["config"]["seed"] != config.seed or saved["config"]["frames"] != config.frames:
            raise ValueError(f"{state_path} was trained with seed {saved['config']['seed']} on "
                             f"{saved['config']['frames']} frames; use another --out or the same settings")
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        epoch, batch, step = saved["epoch"], saved["batch"], saved["step"]
        elapsed, history = saved["elapsed_s"], saved["history"]
        torch.set_rng_state(saved["torch_rng"])

    def checkpoint() -> None:
        save_atomic({"config": asdict(config), "model": model.state_dict(),
                     "optimizer": optimizer.state_dict(), "epoch": epoch, "batch": batch, "step": step,
                     "elapsed_s": elapsed, "history": history,
                     "torch_rng": torch.get_rng_state()}, state_path)
        meta = {"seed": config.seed, "steps": step, "epochs": epoch + batch / max(1, batches_per_epoch),
                "train_seconds": round(elapsed, 1), "command": command, "config": asdict(config),
                "final_loss": history[-1]["loss"] if history else None}
        export_detector(model, tokenizer, config.max_objects, meta, detector_path)

    # ---- training loop ----------------------------------------------------------------------------
    budget_s = config.minutes * 60.0
    batches_per_epoch = max(1, len(frames) // config.batch_size)
    model.train()

    def out_of_budget() -> bool:
        return elapsed >= budget_s or (config.max_steps > 0 and step >= config.max_steps)

    bar = None
    if progress:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(TextColumn("pretrain"), BarColumn(), TextColumn("{task.fields[status]}"),
                       TimeRemainingColumn())
        bar.start()
        task = bar.add_task("pretrain", total=budget_s, completed=elapsed, status="")
    try:
        while not out_of_budget():
            order = np.random.default_rng([config.seed, epoch]).permutation(len(frames))
            running, seen = 0.0, 0
            while batch < batches_per_epoch and not out_of_budget():
                t0 = time.perf_counter()
                rng = np.random.default_rng([config.seed, epoch, batch])
                index = order[batch * config.batch_size:(batch + 1) * config.batch_size]
                images, inputs, targets, weights = make_batch(frames, index, tokenizer, config, rng)
                loss = sequence_loss(model(images, inputs), targets, weights)
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(config, step)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                optimizer.step()
                batch, step = batch + 1, step + 1
                running, seen = running + loss.item(), seen + 1
                elapsed += time.perf_counter() - t0
                if bar is not None:
                    bar.update(task, completed=min(elapsed, budget_s),
                               status=f"epoch {epoch} step {step} loss {running / seen:.3f}")
            if batch >= batches_per_epoch:
                history.append({"epoch": epoch, "loss": running / max(1, seen), "step": step})
                epoch, batch = epoch + 1, 0
            elif seen:
                history.append({"epoch": epoch, "loss": running / seen, "step": step, "partial": True})
            checkpoint()
    finally:
        if bar is not None:
            bar.stop()
    if not detector_path.is_file():
        checkpoint()
    return detector_path


def config_with(config: PretrainConfig, **changes: object) -> PretrainConfig:
    """A copy of `config` with some fields changed (used by the CLI)."""
    return replace(config, **changes)
