"""The shipped checkpoint: loads as a policy, records how it was made, and detects on held-out frames."""

import numpy as np

from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, load_policy, read_checkpoint
from safeperc.detector.dataset import render_frames
from safeperc.detector.evaluate import evaluate
from safeperc.world.actors import CLASSES


def test_shipped_checkpoint_records_its_command_and_seed():
    meta = read_checkpoint(SHIPPED_CHECKPOINT)["meta"]
    assert meta["command"].startswith("rulebook pretrain") and "--seed" in meta["command"]
    assert meta["seed"] == meta["config"]["seed"] and meta["train_seconds"] <= 15 * 60 + 30
    assert SHIPPED_CHECKPOINT.stat().st_size < 6_000_000


def test_shipped_checkpoint_detects_on_held_out_frames(tmp_path):
    """Measured on these 40 frames: AP50 0.18, recall 0.29, nearest in-path recall 0.54 (map train,
    held-out seed). The shipped model is undertrained (docs/detector.md); raise these with it."""
    policy = load_policy()
    assert policy.tokenizer.classes == CLASSES
    frames = render_frames("train", 40, seed=777, cache_dir=tmp_path, progress=False)
    metrics = evaluate(policy, frames)
    assert metrics.AP50 >= 0.12 and metrics.recall >= 0.2 and metrics.nearest_in_path_recall >= 0.4
    assert np.isfinite(metrics.AP)
