"""The shipped checkpoint: loads as a policy, records how it was made, and detects on held-out frames."""

import numpy as np

from safeperc.detector.checkpoint import SHIPPED_CHECKPOINT, load_policy, read_checkpoint
from safeperc.detector.cli import EVAL_SEED
from safeperc.detector.dataset import render_frames
from safeperc.detector.evaluate import evaluate
from safeperc.world.actors import CLASSES


def test_shipped_checkpoint_records_its_command_and_seed():
    meta = read_checkpoint(SHIPPED_CHECKPOINT)["meta"]
    assert meta["command"].startswith("rulebook pretrain") and "--seed" in meta["command"]
    assert meta["seed"] == meta["config"]["seed"]
    # a step budget makes the checkpoint reproducible whatever the load (8000 is the default of --max-steps)
    assert meta["steps"] == meta["config"]["max_steps"] == 8000
    # The shipped checkpoint was trained with 1 torch thread on a shared, loaded machine (3021 s; docs/detector.md):
    # its wall time is not the recipe's. The budget (8,000 steps in <= 15 min on 2 cores) was measured
    # for the same recipe at 2 threads on a quiet machine (770 s) and is benchmarks/bench_detector.py's to check.
    assert meta["config"]["threads"] in (1, 2) and meta["train_seconds"] > 0
    assert SHIPPED_CHECKPOINT.stat().st_size < 6_000_000


def test_shipped_checkpoint_meets_the_target_on_the_held_out_map(tmp_path):
    """The issue's "done when": pretrained on procedural maps only, AP50 >= 0.6 on the 200 held-out fog-0
    frames of map eval that `rulebook detect` scores (measured 0.781, recall 0.902, nearest in-path
    recall 0.939 on frame cache version 2; docs/detector.md), and worse in fog."""
    policy = load_policy()
    assert policy.tokenizer.classes == CLASSES
    clear = evaluate(policy, render_frames("eval", 200, seed=EVAL_SEED, cache_dir=tmp_path, progress=False))
    assert clear.AP50 >= 0.6 and clear.recall >= 0.75 and clear.nearest_in_path_recall >= 0.75
    assert np.isfinite(clear.AP) and clear.AP50_all <= clear.AP50 + 0.05
    foggy = evaluate(policy, render_frames("eval", 200, seed=EVAL_SEED, fog=60, cache_dir=tmp_path, progress=False))
    assert foggy.AP50 < clear.AP50 - 0.3 and foggy.recall < clear.recall


def test_shipped_checkpoint_detects_on_other_scenes_of_the_held_out_map(tmp_path):
    """Other scenes than the documented ones (seed 4242, 40 frames: AP50 0.79 measured), a floor well
    below that so that only a real regression fails."""
    metrics = evaluate(load_policy(), render_frames("eval", 40, seed=4242, cache_dir=tmp_path, progress=False))
    assert metrics.AP50 >= 0.6 and metrics.recall >= 0.7 and metrics.nearest_in_path_recall >= 0.75


def test_a_saved_checkpoints_bytes_depend_on_the_object_alone(tmp_path):
    """The same weights saved under two names, and by another process, give the same bytes (torch names
    a zip archive's records after the file it writes to: the temporary file's name held the pid, so each
    process wrote other bytes, and an evaluation cell keyed by the detector's sha256 was driven again)."""
    import subprocess
    import sys

    import torch

    from safeperc.detector.checkpoint import save_atomic

    obj = {"state_dict": {"w": torch.arange(6.0).reshape(2, 3)}, "meta": {"epochs_done": 3}}
    save_atomic(obj, tmp_path / "a" / "detector.pt")
    save_atomic(obj, tmp_path / "b" / "last.pt")
    code = ("import sys, torch; from safeperc.detector.checkpoint import save_atomic; "
            "save_atomic({'state_dict': {'w': torch.arange(6.0).reshape(2, 3)}, 'meta': {'epochs_done': 3}}, "
            "sys.argv[1])")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "c" / "detector.pt")], check=True)
    first = (tmp_path / "a" / "detector.pt").read_bytes()
    assert first == (tmp_path / "b" / "last.pt").read_bytes() == (tmp_path / "c" / "detector.pt").read_bytes()
    back = torch.load(tmp_path / "c" / "detector.pt", weights_only=True)
    assert torch.equal(back["state_dict"]["w"], obj["state_dict"]["w"]) and back["meta"] == {"epochs_done": 3}
