"""The detector's vocabulary: 2D boxes and classes <-> token sequences (Pix2Seq's encoding).

Data flow: a frame's ground-truth boxes (pixels, nearest-first) -> `Tokenizer.encode` -> tokens that
pretraining feeds the model; the model's sampled tokens -> `Tokenizer.decode` -> boxes and classes
that evaluation and 3D fusion consume. Each object is five tokens `[x_min, x_max, y_min, y_max, cl]`
as in the paper (section IV-A). Vocabulary layout, in order: `n_bins` coordinate bins, one token per
world class, then the special tokens NOISE (Pix2Seq's class for augmentation boxes), EOS, BOS, PAD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOKENS_PER_OBJECT = 5
CLASS_SLOT = 4  # index of the class token inside an object's five tokens


@dataclass(frozen=True)
class Tokenizer:
    """Quantizes box coordinates into `n_bins` bins over an `image_size`-pixel square image."""

    classes: tuple[str, ...]
    """Names of the world's object classes; class index i is token `n_bins + i`."""
    image_size: int = 96
    """Side of the (square) image in pixels; coordinates live in [0, image_size]."""
    n_bins: int = 96
    """Number of coordinate bins (one per pixel by default, as the paper's 384 bins for 384 px)."""

    def __post_init__(self) -> None:
        if self.n_bins < 2:
            raise ValueError(f"n_bins must be >= 2, got {self.n_bins}")
        if not self.classes:
            raise ValueError("a tokenizer needs at least one class")

    # ---- vocabulary ---------------------------------------------------------------------------
    @property
    def n_classes(self) -> int:
        return len(self.classes)

    @property
    def class_offset(self) -> int:
        return self.n_bins

    @property
    def noise(self) -> int:
        return self.n_bins + self.n_classes

    @property
    def eos(self) -> int:
        return self.noise + 1

    @property
    def bos(self) -> int:
        return self.noise + 2

    @property
    def pad(self) -> int:
        return self.noise + 3

    @property
    def vocab_size(self) -> int:
        return self.noise + 4

    # ---- coordinates --------------------------------------------------------------------------
    def quantize(self, coords: np.ndarray) -> np.ndarray:
        """Pixel coordinates (any shape) -> bin indices in [0, n_bins)."""
        scaled = np.asarray(coords, dtype=np.float64) / self.image_size * (self.n_bins - 1)
        return np.clip(np.rint(scaled), 0, self.n_bins - 1).astype(np.int64)

    def dequantize(self, bins: np.ndarray) -> np.ndarray:
        """Bin indices -> pixel coordinates (the inverse of `quantize` up to half a bin)."""
        return np.asarray(bins, dtype=np.float64) * (self.image_size / (self.n_bins - 1))

    # ---- sequences ----------------------------------------------------------------------------
    def encode(self, boxes: np.ndarray, classes: np.ndarray) -> np.ndarray:
        """(K, 4) boxes `[x_min, x_max, y_min, y_max]` in pixels and (K,) class indices -> (5K,) tokens.

        The order of the rows is kept: callers pass objects nearest-first.
        """
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        classes = np.asarray(classes, dtype=np.int64).reshape(-1)
        if len(boxes) != len(classes):
            raise ValueError(f"{len(boxes)} boxes but {len(classes)} classes")
        if len(classes) and (classes.min() < 0 or classes.max() >= self.n_classes):
            raise ValueError(f"class indices must lie in [0, {self.n_classes}), got {classes}")
        tokens = np.empty((len(boxes), TOKENS_PER_OBJECT), dtype=np.int64)
        tokens[:, :4] = self.quantize(boxes)
        tokens[:, CLASS_SLOT] = classes + self.class_offset
        return tokens.reshape(-1)

    def decode(self, tokens: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L,) tokens -> (boxes (K, 4) pixels, classes (K,), start index of each object's tokens (K,)).

        Reads whole objects until EOS or PAD; objects whose class token is NOISE are dropped (they mean
        "no object here"); a trailing incomplete object is ignored.
        """
        tokens = np.asarray(tokens, dtype=np.int64).reshape(-1)
        stops = np.flatnonzero((tokens == self.eos) | (tokens == self.pad))
        end = int(stops[0]) if len(stops) else len(tokens)
        n_objects = end // TOKENS_PER_OBJECT
        objects = tokens[: n_objects * TOKENS_PER_OBJECT].reshape(n_objects, TOKENS_PER_OBJECT)
        starts = np.arange(n_objects, dtype=np.int64) * TOKENS_PER_OBJECT
        keep = objects[:, CLASS_SLOT] != self.noise
        objects, starts = objects[keep], starts[keep]
        coords_ok = (objects[:, :4] < self.n_bins).all(axis=1)
        class_ok = (objects[:, CLASS_SLOT] >= self.class_offset) & (objects[:, CLASS_SLOT] < self.noise)
        if not (coords_ok.all() and class_ok.all()):
            raise ValueError("ill-formed token sequence: a coordinate or class token is out of place")
        boxes = self.dequantize(objects[:, :4]).astype(np.float32)
        return boxes, objects[:, CLASS_SLOT] - self.class_offset, starts

    def to_dict(self) -> dict:
        return {"classes": list(self.classes), "image_size": self.image_size, "n_bins": self.n_bins}

    @classmethod
    def from_dict(cls, data: dict) -> Tokenizer:
        return cls(classes=tuple(data["classes"]), image_size=int(data["image_size"]),
                   n_bins=int(data["n_bins"]))
