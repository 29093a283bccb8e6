"""Saving and loading detector files: atomic writes, the shipped checkpoint, and policy loading.

Data flow: pretraining writes a resumable training state (`last.pt`: weights, optimizer, progress)
and an exported detector (`detector.pt`: weights + tokenizer + model config + provenance); every
command that needs a detector calls `load_policy`, by default on the checkpoint shipped in
safeperc/checkpoints/.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from rulebook.atomic import atomic_path
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.policy import DecodingRules, DetectorPolicy
from safeperc.detector.tokenizer import Tokenizer

FORMAT = "safeperc-detector/1"
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "detector.pt"


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or not a detector checkpoint."""


def save_atomic(obj: Any, path: Path) -> None:
    """torch.save to a temporary file, then rename: a kill mid-write never leaves a torn file.

    Serialized to memory first: given a path, torch names the zip archive's records after the file it
    writes (here the temporary file, whose name holds the process id), so the same weights saved by two
    processes, or under two names, gave files with different bytes (and different sha256, which key the
    evaluation's cells). From a buffer the records are always `archive/...`: the bytes depend on the
    object alone."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


def export_detector(model: Pix2SeqDetector, tokenizer: Tokenizer, max_objects: int, meta: dict,
                    path: Path) -> None:
    """Write the weights-only detector file (what gets shipped and what `load_policy` reads)."""
    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    save_atomic({"format": FORMAT, "model_config": model.config.to_dict(), "tokenizer": tokenizer.to_dict(),
                 "max_objects": max_objects, "state_dict": state, "meta": meta}, path)


def read_checkpoint(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a corrupt or foreign file
        raise CheckpointError(f"cannot read checkpoint {path}: {err}") from err
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a detector checkpoint (expected format {FORMAT!r})")
    return data


def load_policy(path: Path | None = None, allow_noise: bool = False) -> DetectorPolicy:
    """A detector file (default: the shipped one) -> a `DetectorPolicy` in eval mode."""
    data = read_checkpoint(SHIPPED_CHECKPOINT if path is None else path)
    model = Pix2SeqDetector(DetectorConfig.from_dict(data["model_config"]))
    model.load_state_dict(data["state_dict"])
    model.eval()
    rules = DecodingRules(Tokenizer.from_dict(data["tokenizer"]), int(data["max_objects"]), allow_noise)
    return DetectorPolicy(model, rules)
