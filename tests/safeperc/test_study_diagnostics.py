"""benchmarks/study_diagnostics.py reads a study's committed metrics.jsonl files: its numbers are the files'."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import study_diagnostics  # noqa: E402


def _run(folder: Path, epochs: list[dict]) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(e) + "\n" for e in epochs))


def _epoch(epoch: int, grad: float, update: float, charged: int, recall: float) -> dict:
    return {"epoch": epoch, "grad_norm": grad, "update_norm": update, "kl": update / 2, "charged_boxes": charged,
            "weight_rb": 10.0 * charged, "matched_below_threshold": 1, "collisions": 0, "recall": recall,
            "precision": 0.5}


def test_rows_are_computed_from_the_epochs_and_epoch_zero_is_no_update(tmp_path, capsys):
    _run(tmp_path / "runs" / "rb_s0", [_epoch(0, 0.0, 0.0, 3, 0.7), _epoch(1, 4.0, 0.1, 2, 0.6),
                                       _epoch(2, 0.0, 0.0, 0, 0.65), _epoch(3, 8.0, 0.2, 5, 0.8)])
    _run(tmp_path / "runs" / "rb_s1", [_epoch(0, 0.0, 0.0, 1, 0.5), _epoch(1, 2.0, 0.3, 1, 0.55)])
    (tmp_path / "runs" / "notes").mkdir()  # not a run folder: ignored
    runs = study_diagnostics.collect(tmp_path)
    r = runs["rb"][0]
    assert r["grad_norm_median"] == 4.0 and r["epochs_without_update"] == 1 and r["charged_boxes"] == 10
    assert abs(r["update_norm_mean"] - 0.1) < 1e-12 and r["recall_first"] == 0.7 and r["recall_last"] == 0.8
    assert sorted(runs) == ["rb"] and sorted(runs["rb"]) == [0, 1]
    assert study_diagnostics.main([str(tmp_path), "--markdown"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| rb")][0]
    assert "| 0,1 |" in line and "3 (2-4)" in line  # grad norm medians 4 and 2 -> median 3, range 2-4


def test_a_folder_without_runs_is_a_usage_error(tmp_path):
    assert study_diagnostics.main([str(tmp_path)]) == 2
