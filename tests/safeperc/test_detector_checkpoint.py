"""The shipped checkpoint: loads as a policy, records how it was made, and detects on held-out frames."""

import numpy as np

from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, load_policy, read_checkpoint
from safeperc.detector.dataset import render_frames
from safeperc.detector.evaluate import evaluate
from safeperc.world.actors import CLASSES


def test_shipped_checkpoint_records_its_command_and_seed():
    meta = read_checkpoint(SHIPPED_CHECKPOINT)["meta"]
    assert meta["command"].startswith("rulebook pretrain") and "--seed" in meta["command"]
    assert meta["seed"] == meta["config"]["seed"]
    # a step budget makes the checkpoint reproducible whatever the load: 8000 steps ~ 14 min on quiet cores
    assert meta["steps"] == meta["config"]["max_steps"] == 8000 and "--max-steps 8000" in meta["command"]
    assert SHIPPED_CHECKPOINT.stat().st_size < 6_000_000


def test_shipped_checkpoint_detects_on_held_out_frames(tmp_path):
    """Measured on 100 frames of this held-out seed (map train): AP50 0.52, recall 0.66, nearest in-path
    recall 0.81. On the evaluation map it is still poor (docs/detector.md)."""
    policy = load_policy()
    assert policy.tokenizer.classes == CLASSES
    frames = render_frames("train", 40, seed=777, cache_dir=tmp_path, progress=False)
    metrics = evaluate(policy, frames)
    assert metrics.AP50 >= 0.35 and metrics.recall >= 0.5 and metrics.nearest_in_path_recall >= 0.6
    assert np.isfinite(metrics.AP)
