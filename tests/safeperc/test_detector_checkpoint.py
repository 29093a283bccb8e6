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


def test_shipped_checkpoint_detects_on_the_held_out_map(tmp_path):
    """Pretrained on procedural maps only, it detects on map eval: 200 frames of seed 90001 measured
    AP50 0.43, recall 0.65, nearest in-path recall 0.79 (docs/detector.md); these 40 frames
    (seed 4242) get floors well below that so that only a real regression fails."""
    policy = load_policy()
    assert policy.tokenizer.classes == CLASSES
    frames = render_frames("eval", 40, seed=4242, cache_dir=tmp_path, progress=False)
    metrics = evaluate(policy, frames)
    assert metrics.AP50 >= 0.25 and metrics.recall >= 0.45 and metrics.nearest_in_path_recall >= 0.55
    assert np.isfinite(metrics.AP) and metrics.AP50_all <= metrics.AP50 + 0.05
