"""Fixtures shared by the safeperc tests: one torch thread, and a tiny random detector file."""

from pathlib import Path

import pytest
import torch

from safeperc.detector.augment import sequence_length
from safeperc.detector.checkpoint import export_detector
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.tokenizer import Tokenizer
from safeperc.world.actors import CLASSES


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread, as the entry points set it: 2 threads on 2 shared cores oversubscribe them."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_detector(tmp_path_factory) -> Path:
    """A randomly initialised small detector file, the same weights every run (seed 0); tests read it
    and never depend on a long pretraining run."""
    torch.manual_seed(0)
    tok = Tokenizer(CLASSES)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=tok.vocab_size, max_len=sequence_length(4), d_model=32,
                                           n_heads=2, n_decoder_layers=1, stem_channels=(8, 16)))
    path = tmp_path_factory.mktemp("init") / "detector.pt"
    export_detector(model, tok, 4, {"note": "random"}, path)
    return path
