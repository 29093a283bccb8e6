"""Pretraining smoke test: a few steps on tiny frames, checkpoints, and an exact resume."""

import numpy as np
import pytest
import torch

from safeperc.detector.augment import training_sequence
from safeperc.detector.checkpoint import load_policy
from safeperc.detector.dataset import synthetic_frames
from safeperc.detector.pretrain import PretrainConfig, pretrain
from safeperc.detector.tokenizer import Tokenizer

CLASSES = ("car", "van", "pedestrian")
FRAMES = synthetic_frames(48, seed=0, n_classes=3, resolution=32)


def config(out, max_steps: int) -> PretrainConfig:
    return PretrainConfig(out=str(out), seed=3, minutes=5.0, max_steps=max_steps, frames=48, resolution=32,
                          max_objects=3, batch_size=8, warmup_steps=5)


def test_pretrain_checkpoints_and_resumes_exactly(tmp_path):
    """Training 4 steps, stopping, then resuming to 9 gives the same weights as 9 steps straight
    (9 steps cross the 6-batch epoch boundary, so the epoch bookkeeping is exercised too)."""
    straight = pretrain(config(tmp_path / "a", 9), FRAMES, CLASSES, progress=False)
    pretrain(config(tmp_path / "b", 4), FRAMES, CLASSES, progress=False)
    first_part = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert first_part["step"] == 4 and (tmp_path / "b" / "detector.pt").is_file()
    resumed = pretrain(config(tmp_path / "b", 9), FRAMES, CLASSES, progress=False)
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert state["step"] == 9 and state["epoch"] == 1
    a, b = load_policy(straight).model.state_dict(), load_policy(resumed).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not list((tmp_path / "b").glob("*.tmp"))  # atomic writes leave no temporary files
    assert load_policy(resumed).rules.max_objects == 3


def test_loss_goes_down_on_a_fixed_batch(tmp_path):
    pretrain(config(tmp_path, 1), FRAMES, CLASSES, progress=False)
    first = torch.load(tmp_path / "last.pt", weights_only=False)["history"][0]["loss"]
    pretrain(config(tmp_path, 30), FRAMES, CLASSES, progress=False)
    last = torch.load(tmp_path / "last.pt", weights_only=False)["history"][-1]["loss"]
    assert last < first


def test_training_sequence_fills_with_weightless_noise_boxes():
    tok = Tokenizer(CLASSES, image_size=32, n_bins=32)
    boxes, classes = FRAMES.frame_boxes(int(np.argmax(FRAMES.count == 2)))
    inputs, target, weight = training_sequence(tok, boxes, classes, 4, np.random.default_rng(0))
    assert len(inputs) == len(target) == 21 and inputs[0] == tok.bos and target[-1] == tok.eos
    assert np.array_equal(inputs[1:], target[:-1])
    noise = target[10:20].reshape(2, 5)
    assert np.all(noise[:, 4] == tok.noise) and np.all(weight[10:20].reshape(2, 5)[:, :4] == 0)
    assert np.all(weight[:10] == 1) and weight[-1] == np.float32(0.1)
    assert np.all(noise[:, 1] >= noise[:, 0]) and np.all(noise[:, 3] >= noise[:, 2])


def test_learning_rate_warms_up_then_decays_to_zero_on_a_step_budget():
    from safeperc.detector.pretrain import learning_rate

    c = PretrainConfig(lr=1e-3, warmup_steps=10, max_steps=110)
    assert learning_rate(c, 0) == pytest.approx(1e-4) and learning_rate(c, 9) == pytest.approx(1e-3)
    assert learning_rate(c, 60) == pytest.approx(0.5e-3)  # half way through the cosine
    assert learning_rate(c, 110) == pytest.approx(0.0, abs=1e-12)
    assert learning_rate(PretrainConfig(lr=1e-3, warmup_steps=10, max_steps=0), 10_000) == 1e-3  # time budget only


def test_color_jitter_is_seeded_bounded_and_off_at_zero():
    from safeperc.detector.augment import color_jitter

    image = FRAMES.images[0]
    a = color_jitter(image, np.random.default_rng(1))
    assert a.dtype == np.uint8 and a.shape == image.shape and not np.array_equal(a, image)
    assert np.array_equal(a, color_jitter(image, np.random.default_rng(1)))
    assert np.array_equal(color_jitter(image, np.random.default_rng(1), strength=0.0), image)
