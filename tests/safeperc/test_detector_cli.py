"""CLI: bad input exits 2 with one line on stderr; `detect --json` prints the contract's object."""

import json

import numpy as np
import pytest

from safeperc.detector import cli
from safeperc.detector.checkpoint import export_detector
from safeperc.detector.dataset import synthetic_frames
from safeperc.detector.evaluate import FogMetrics
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.tokenizer import Tokenizer


@pytest.mark.parametrize("argv, message", [
    (["detect", "--fog", "thick"], "comma-separated"),
    (["detect", "--fog", "0,200"], "0..100"),
    (["detect", "--map", "mars"], "unknown map"),
    (["detect", "--images", "0"], "--images"),
    (["detect", "no/such/detector.pt"], "not found"),
    (["pretrain", "--map", "mars"], "unknown map"),
    (["pretrain", "--minutes", "0"], "--minutes"),
])
def test_bad_input_exits_2_without_traceback(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_foreign_file_is_not_a_checkpoint(tmp_path, capsys):
    bogus = tmp_path / "bogus.pt"
    bogus.write_text("not a checkpoint")
    assert cli.main(["detect", str(bogus)]) == 2
    assert "cannot read checkpoint" in capsys.readouterr().err


def test_detect_json_contract(tmp_path, monkeypatch, capsys):
    tok = Tokenizer(("car", "van", "truck", "motorbike", "pedestrian"), image_size=32, n_bins=32)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=tok.vocab_size, max_len=11, image_size=32, d_model=32))
    export_detector(model, tok, 2, {}, tmp_path / "d.pt")
    small = synthetic_frames(4, 0, tok.n_classes, resolution=32)
    monkeypatch.setattr("safeperc.detector.dataset.render_frames", lambda *a, **k: small)
    assert cli.main(["detect", str(tmp_path / "d.pt"), "--fog", "0,40", "--images", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["fog"]) == {"0", "40"}
    assert set(out["fog"]["0"]) == {"AP", "AP50", "recall", "nearest_in_path_recall", "AP50_all", "recall_all"}
    assert set(FogMetrics.__dataclass_fields__) >= set(out["fog"]["0"])
    assert all(np.isfinite(v) for v in out["fog"]["40"].values() if v is not None)


def test_pretrain_says_when_the_time_budget_cut_the_step_budget(tmp_path, monkeypatch, capsys):
    """A run stopped by --minutes before --max-steps is not the model the step budget describes."""
    small = synthetic_frames(16, 0, 5, resolution=96)
    monkeypatch.setattr("safeperc.detector.dataset.render_frames", lambda *a, **k: small)
    argv = ["pretrain", "--out", str(tmp_path / "run"), "--minutes", "0.0001", "--frames", "16", "--quiet",
            "--threads", "1"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "detector written to" in out and "ran out after 1 of 8000 steps" in out
