"""Tokenizer: boxes -> tokens -> boxes round trip, vocabulary layout, and decoding rules."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeperc.detector.tokenizer import Tokenizer
from tests.profiles import examples

CLASSES = ("car", "van", "truck", "motorbike", "pedestrian")


@st.composite
def boxes_and_classes(draw, size: int = 96):
    n = draw(st.integers(0, 8))
    coords = draw(st.lists(st.floats(0, size, allow_nan=False), min_size=4 * n, max_size=4 * n))
    boxes = np.sort(np.asarray(coords, dtype=np.float64).reshape(n, 2, 2), axis=2).reshape(n, 4)
    classes = np.asarray(draw(st.lists(st.integers(0, len(CLASSES) - 1), min_size=n, max_size=n)), np.int64)
    return boxes, classes


@settings(max_examples=examples(2), deadline=None)
@given(boxes_and_classes(), st.sampled_from([96, 48, 200]))
def test_round_trip_within_half_a_bin(data, n_bins):
    """decode(encode(boxes)) returns every box within half a bin and every class exactly, in order."""
    boxes, classes = data
    tok = Tokenizer(CLASSES, image_size=96, n_bins=n_bins)
    tokens = np.concatenate([tok.encode(boxes, classes), [tok.eos]])
    decoded, decoded_classes, starts = tok.decode(tokens)
    half_bin = 96 / (n_bins - 1) / 2
    assert decoded.shape == boxes.shape
    assert np.all(np.abs(decoded - boxes) <= half_bin + 1e-4)
    assert np.array_equal(decoded_classes, classes)
    assert np.array_equal(starts, np.arange(len(boxes)) * 5)


def test_vocabulary_layout_is_disjoint():
    tok = Tokenizer(CLASSES, image_size=96, n_bins=96)
    specials = [tok.noise, tok.eos, tok.bos, tok.pad]
    assert tok.class_offset == 96 and tok.noise == 96 + len(CLASSES)
    assert len(set(specials)) == 4 and max(specials) == tok.vocab_size - 1


def test_decode_drops_noise_and_stops_at_eos():
    tok = Tokenizer(CLASSES)
    real = tok.encode(np.array([[10, 20, 30, 40.0]]), np.array([4]))
    noise = real.copy()
    noise[4] = tok.noise
    after_eos = tok.encode(np.array([[1, 2, 3, 4.0]]), np.array([0]))
    boxes, classes, starts = tok.decode(np.concatenate([noise, real, [tok.eos], after_eos]))
    assert classes.tolist() == [4] and starts.tolist() == [5]
    assert np.allclose(boxes, [[10, 20, 30, 40]], atol=0.6)


def test_decode_refuses_an_ill_formed_sequence():
    tok = Tokenizer(CLASSES)
    bad = np.array([1, 2, 3, 4, 5, tok.eos])  # a coordinate where the class belongs
    with pytest.raises(ValueError, match="ill-formed"):
        tok.decode(bad)


def test_encode_rejects_unknown_class():
    with pytest.raises(ValueError, match="class indices"):
        Tokenizer(CLASSES).encode(np.zeros((1, 4)), np.array([len(CLASSES)]))
