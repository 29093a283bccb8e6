"""Pix2Seq's training-time augmentation: noise boxes in the target sequence; image flips and colour jitter.

Data flow: pretraining takes a frame's ground-truth boxes (nearest-first) -> `training_sequence` ->
(decoder input, target, per-token loss weight). The sequence is filled up to `max_objects` with noise
boxes (jittered copies of real boxes and random boxes) whose class target is NOISE and whose
coordinates carry no loss: the model learns to keep proposing boxes after the real ones and to
label duplicates and background as noise, which is what lets greedy decoding reach high recall
(Pix2Seq, section 3.4). Images are mirrored and colour-jittered (brightness, contrast, per-channel
gain): with the procedural maps this keeps the detector from keying on one map's palette. Everything
draws from the `numpy.random.Generator` it is given.
"""

from __future__ import annotations

import numpy as np

from safeperc.detector.tokenizer import CLASS_SLOT, TOKENS_PER_OBJECT, Tokenizer


def sequence_length(max_objects: int) -> int:
    """Tokens in a full sequence: five per object plus the closing EOS."""
    return TOKENS_PER_OBJECT * max_objects + 1


def noise_boxes(boxes: np.ndarray, n: int, image_size: int, rng: np.random.Generator) -> np.ndarray:
    """`n` noise boxes (n, 4) `[x_min, x_max, y_min, y_max]`: half jittered real boxes, half random."""
    out = np.empty((n, 4), dtype=np.float64)
    if n == 0:
        return out
    use_jitter = rng.random(n) < 0.5 if len(boxes) else np.zeros(n, dtype=bool)
    # Random boxes: centre uniform, size log-uniform between 2 px and half the image.
    centre = rng.uniform(0, image_size, size=(n, 2))
    size = np.exp(rng.uniform(np.log(2.0), np.log(image_size / 2), size=(n, 2)))
    random_boxes = np.stack([centre[:, 0] - size[:, 0] / 2, centre[:, 0] + size[:, 0] / 2,
                             centre[:, 1] - size[:, 1] / 2, centre[:, 1] + size[:, 1] / 2], axis=1)
    out[:] = random_boxes
    if use_jitter.any():
        source = np.asarray(boxes, dtype=np.float64)[rng.integers(0, len(boxes), size=int(use_jitter.sum()))]
        extent = np.repeat(np.stack([source[:, 1] - source[:, 0], source[:, 3] - source[:, 2]], 1), 2, axis=1)
        out[use_jitter] = source + rng.normal(0.0, 0.25, size=source.shape) * np.maximum(extent, 1.0)
    out = np.clip(out, 0, image_size)
    # Keep each box well-formed (max >= min), as constrained decoding would produce.
    out[:, [0, 1]] = np.sort(out[:, [0, 1]], axis=1)
    out[:, [2, 3]] = np.sort(out[:, [2, 3]], axis=1)
    return out


def training_sequence(tokenizer: Tokenizer, boxes: np.ndarray, classes: np.ndarray, max_objects: int,
                      rng: np.random.Generator, eos_weight: float = 0.1
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame -> (input tokens (L,), target tokens (L,), loss weights (L,)), L = 5 * max_objects + 1.

    Real objects beyond `max_objects` are dropped (they are the farthest, as boxes come nearest-first).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)[:max_objects]
    classes = np.asarray(classes, dtype=np.int64).reshape(-1)[:max_objects]
    n_real = len(boxes)
    n_noise = max_objects - n_real
    real = tokenizer.encode(boxes, classes)
    fake = tokenizer.encode(noise_boxes(boxes, n_noise, tokenizer.image_size, rng),
                            np.zeros(n_noise, dtype=np.int64)).reshape(n_noise, TOKENS_PER_OBJECT)
    fake[:, CLASS_SLOT] = tokenizer.noise
    target = np.concatenate([real, fake.reshape(-1), [tokenizer.eos]])
    weights = np.ones(len(target), dtype=np.float32)
    noise_weights = weights[len(real):-1].reshape(n_noise, TOKENS_PER_OBJECT)
    noise_weights[:, :CLASS_SLOT] = 0.0  # a noise box's coordinates are inputs, not targets
    weights[-1] = eos_weight
    inputs = np.concatenate([[tokenizer.bos], target[:-1]])
    return inputs, target, weights


def hflip(images: np.ndarray, boxes: np.ndarray, image_width: int) -> tuple[np.ndarray, np.ndarray]:
    """Mirror (H, W, 3) images and their (K, 4) boxes left-right."""
    flipped = np.asarray(boxes, dtype=np.float64).copy()
    flipped[:, 0], flipped[:, 1] = image_width - boxes[:, 1], image_width - boxes[:, 0]
    return images[:, ::-1], flipped


def color_jitter(image: np.ndarray, rng: np.random.Generator, strength: float = 0.25) -> np.ndarray:
    """An (H, W, 3) uint8 image with random brightness, contrast and per-channel gain (±`strength`)."""
    x = image.astype(np.float32)
    mean = x.mean()
    contrast = rng.uniform(1 - strength, 1 + strength)
    gain = rng.uniform(1 - strength, 1 + strength) * rng.uniform(1 - strength / 2, 1 + strength / 2, size=3)
    x = ((x - mean) * contrast + mean) * gain.astype(np.float32)
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)
