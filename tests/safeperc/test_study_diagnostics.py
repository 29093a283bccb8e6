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


def test_lr_sweep_rows_come_from_each_studys_cells_and_metrics(tmp_path, capsys):
    """benchmarks/lr_sweep.py on the committed study (lr 1e-4) and a copy relabelled lr 3e-4 whose rb cell's
    episodes are doubled: each row's total is the mean of its own cell's episode totals, its update norm
    the mean of its own metrics; a study without that run or cell gives no row."""
    import shutil

    import lr_sweep

    root = Path(__file__).resolve().parents[2] / "results" / "STUDY"
    other = tmp_path / "LR3e-4"
    for arm in ("rb", "control"):
        shutil.copytree(root / "runs" / f"{arm}_s0", other / "runs" / f"{arm}_s0")
        config = json.loads((other / "runs" / f"{arm}_s0" / "config.json").read_text())
        (other / "runs" / f"{arm}_s0" / "config.json").write_text(json.dumps({**config, "lr": 3e-4}))
        cell = json.loads((root / "cells" / f"{arm}_s0" / "fog60.json").read_text())
        if arm == "rb":
            for e in cell["episodes"]:
                e["totals"] = [2 * x for x in e["totals"]]
        (other / "cells" / f"{arm}_s0").mkdir(parents=True)
        (other / "cells" / f"{arm}_s0" / "fog60.json").write_text(json.dumps(cell))
    cells, diagnostics, rates = lr_sweep.gather([root, other], seed=0, fog=60.0)
    expected = [f"{a} @ 0.0001" for a in ("pc", "rb", "mix", "control")] + ["rb @ 0.0003", "control @ 0.0003"]
    assert rates == [1e-4, 3e-4] and sorted(diagnostics) == sorted(expected)
    assert lr_sweep.main([str(root), str(other), "--markdown"]) == 0
    out = capsys.readouterr().out
    rows = {tuple(c.strip() for c in ln.strip("|").split("|")[:2]): ln
            for ln in out.splitlines() if ln.startswith("| ")}
    base = json.loads((root / "cells" / "rb_s0" / "fog60.json").read_text())["episodes"]
    mean = sum(sum(e["totals"]) for e in base) / len(base)
    assert f"{mean:.1f} [" in rows[("rb", "0.0001")] and f"{2 * mean:.1f} [" in rows[("rb", "0.0003")]
    assert ("mix", "0.0003") not in rows and ("pretrained", "-") in rows
    assert "| rb / control | 0.0003 |" in out
