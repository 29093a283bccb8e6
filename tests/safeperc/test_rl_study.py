"""The study driver at a toy budget, end to end: train every arm x seed, evaluate, recompute from cells."""

import json
import time
from pathlib import Path

import pytest

from rulebook.cli import main
from safeperc.rl import evaluate as evaluate_module
from safeperc.rl.runs import sha256_file
from safeperc.rl.study import STUDY_ARMS, StudySpec, run_study

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def toy_study(tmp_path_factory, tiny_detector):
    root = tmp_path_factory.mktemp("study")
    spec = StudySpec(name="TOY", seeds=(0, 1), epochs=2, rollouts=2, steps=6, init=str(tiny_detector), fogs=(40.0,),
                     episodes=3, eval_steps=4, families=("lead_brake", "empty_road"),
                     results=str(root / "results"), work=str(root / "work"))
    t0 = time.perf_counter()
    summary = run_study(spec, progress=False, n_boot=300)
    return spec, summary, time.perf_counter() - t0


def test_the_toy_study_records_every_run_and_cell(toy_study):
    spec, summary, _ = toy_study
    root = spec.root
    for arm in ("pc", "rb", "mix", "control"):
        for seed in (0, 1):
            run = root / "runs" / f"{arm}_s{seed}"
            assert json.loads((run / "config.json").read_text())["reward"] == arm
            assert len((run / "metrics.jsonl").read_text().splitlines()) == 2
            prov = json.loads((run / "provenance.json").read_text())
            assert prov["init_sha256"] == sha256_file(spec.init) and len(prov["source_sha256"]) == 64
            assert (root / "cells" / f"{arm}_s{seed}" / "fog40.json").is_file()
            assert not (run / "last.pt").exists(), "checkpoints stay out of the results folder"
    for base in ("ground-truth", "perfect-boxes", "pretrained"):
        assert (root / "cells" / base / "fog40.json").is_file()
    study = json.loads((root / "study.json").read_text())
    assert study["provenance"]["init_sha256"] == sha256_file(spec.init)
    arms = summary["fog"]["40"]["arms"]
    assert arms["rb"]["seeds"] == 2 and arms["pretrained"]["seeds"] == 1
    assert (root / "tables.md").is_file() and (root / "tables.json").is_file()
    # perfect boxes are found exactly: recall and precision 1 wherever there is something to find
    pb = arms["perfect-boxes"]
    assert pb["prioritized_recall"]["est"] in (1.0, None) and pb["prioritized_precision"]["est"] in (1.0, None)
    assert pb["non_prioritized_recall"]["est"] in (1.0, None)


def test_from_cells_prints_the_contract_and_matches_the_study(toy_study, capsys):
    spec, summary, _ = toy_study
    t0 = time.perf_counter()
    assert main(["eval", "--from-cells", str(spec.root), "--json"]) == 0
    assert time.perf_counter() - t0 < 60
    out = json.loads(capsys.readouterr().out)
    fog = out["fog"]["40"]
    assert set(fog) == {"arms", "pairs"}
    assert list(fog["arms"]) == ["pretrained", "pc", "rb", "mix", "control"]
    for arm, entry in fog["arms"].items():
        assert set(entry) == {"total", "total_ci", "seeds", "collision_rate"}
        # the stats default to 4000 resamples, the study was written with 300: the estimates agree exactly
        assert entry["total"] == pytest.approx(summary["fog"]["40"]["arms"][arm]["total"]["est"])
        assert entry["seeds"] == (1 if arm == "pretrained" else 2)
    assert set(fog["pairs"]["rb-pc"]) == {"ratio", "ratio_ci"}
    assert {"rb-control", "control-rb", "mix-pc", "rb-pretrained"} <= set(fog["pairs"])
    assert len(fog["pairs"]) == 5 * 4


def test_a_rerun_of_the_study_trains_and_drives_nothing(toy_study, monkeypatch):
    spec, summary, _ = toy_study

    def refuse(*args, **kwargs):
        raise AssertionError("a finished study was driven again")

    monkeypatch.setattr(evaluate_module, "drive", refuse)
    monkeypatch.setattr("safeperc.rl.train.train", refuse)
    again = run_study(spec, progress=False, n_boot=300)
    assert json.dumps(again) == json.dumps(summary)


def test_a_changed_scenario_set_or_rule_file_invalidates_a_cell(toy_study, tmp_path):
    from safeperc.rl.books import closed_loop_book
    from safeperc.rl.evaluate import Model, cell_key, eval_scenarios

    book = closed_loop_book("rules/paper.rb", "rules/paper.rb")
    model = Model("ground-truth", "ground-truth", -1, None)
    scenarios = eval_scenarios(book, 3)
    key = cell_key(model, ["rules/paper.rb"], 40.0, scenarios, 4)
    assert key == cell_key(model, ["rules/paper.rb"], 40.0, eval_scenarios(book, 3), 4)
    assert key != cell_key(model, ["rules/paper.rb"], 40.0, eval_scenarios(book, 3, seed=5), 4)
    assert key != cell_key(model, ["rules/paper.rb"], 20.0, scenarios, 4)
    other = tmp_path / "paper.rb"
    other.write_text(Path("rules/paper.rb").read_text() + "\n# a comment changes the text\n")
    assert key != cell_key(model, [str(other)], 40.0, scenarios, 4)
    assert key != cell_key(model, ["rules/paper.rb", "rules/paper.rb"], 40.0, scenarios, 4)


def test_a_study_refuses_other_settings_under_its_name(toy_study):
    spec, _, _ = toy_study
    from dataclasses import replace

    with pytest.raises(ValueError, match="other settings"):
        run_study(replace(spec, episodes=4), progress=False, n_boot=10)
    with pytest.raises(ValueError, match="other settings"):
        run_study(replace(spec, lr=3e-4, work=str(Path(spec.work) / "elsewhere")), progress=False, n_boot=10)
    with pytest.raises(ValueError, match=r"other settings \(rules\)"):
        run_study(replace(spec, rules="rules/paper.rb"), progress=False, n_boot=10)
    with pytest.raises(ValueError, match="unknown arm"):
        StudySpec(arms=("rb", "rbb"))


def test_the_toy_study_fits_the_test_budget(toy_study):
    _, _, seconds = toy_study
    assert seconds < 120, f"the toy study took {seconds:.0f} s"


class Killed(Exception):
    """Stands for a kill of the study process."""


def test_a_study_killed_mid_run_and_mid_cells_resumes_to_the_same_tables(toy_study, tmp_path, monkeypatch):
    import shutil
    from dataclasses import replace

    import safeperc.rl.study as study_module
    import safeperc.rl.train as train_module

    spec, summary, _ = toy_study
    spec = replace(spec, results=str(tmp_path / "results"), work=str(tmp_path / "work"))
    real_train, real_cell = train_module.train, study_module.cached_or_driven
    calls = {"train": 0, "cells": 0}
    kill_at = {"train": 3}

    def killed_in_a_run(config, out, **kw):
        calls["train"] += 1
        if calls["train"] == kill_at["train"]:  # killed after the first epoch of that run
            kw["on_epoch"] = lambda epoch: (_ for _ in ()).throw(Killed())
        return real_train(config, out, **kw)

    monkeypatch.setattr(train_module, "train", killed_in_a_run)
    with pytest.raises(Killed):
        run_study(spec, progress=False, n_boot=300)
    third = tmp_path / "work" / "TOY" / "mix_s0"  # baselines first, then seed by seed: pc_s0, rb_s0, mix_s0
    assert (third / "last.pt").is_file() and len((third / "metrics.jsonl").read_text().splitlines()) == 1
    assert sorted(p.parent.name for p in (spec.root / "cells").glob("*/fog*.json")) == \
        ["ground-truth", "perfect-boxes", "pretrained"]
    assert not (tmp_path / "work" / "TOY" / "pc_s1").exists(), "seed 1 waits for every arm of seed 0"
    kill_at["train"] = None

    def killed_at_fifth_cell(*args, **kw):
        calls["cells"] += 1
        if calls["cells"] == 5:
            raise Killed()
        return real_cell(*args, **kw)

    monkeypatch.setattr(study_module, "cached_or_driven", killed_at_fifth_cell)
    with pytest.raises(Killed):
        run_study(spec, progress=False, n_boot=300)
    assert len(list((spec.root / "cells").glob("*/fog*.json"))) == 4
    monkeypatch.setattr(study_module, "cached_or_driven", real_cell)
    kill_at["train"] = calls["train"] + 2  # the second run of seed 1 (rb_s1)
    with pytest.raises(Killed):
        run_study(spec, progress=False, n_boot=300)
    partial = json.loads((spec.root / "tables.json").read_text())
    assert partial["partial"] == "partial: 1 of 2 seeds"
    assert {a: e["seeds"] for a, e in partial["fog"]["40"]["arms"].items()} == \
        {"ground-truth": 1, "perfect-boxes": 1, "pretrained": 1, "pc": 1, "rb": 1, "mix": 1, "control": 1}
    assert "partial: 1 of 2 seeds" in (spec.root / "tables.md").read_text()
    kill_at["train"] = None
    unfinished = tmp_path / "work" / "TOY" / "rb_s1" / "config.json"  # as if started from another checkout
    config = json.loads(unfinished.read_text())
    config["rules"] = config["controller_rules"] = "/another/checkout/" + "/".join(Path(spec.rules).parts[-2:])
    unfinished.write_text(json.dumps(config))
    moved = tmp_path / "moved"  # the results folder moved (e.g. into a checkout): the study resumes there
    shutil.copytree(spec.root, moved / "TOY")
    # ... started from another checkout, whose default rule file had another absolute path
    stored = json.loads((moved / "TOY" / "study.json").read_text())
    stored["spec"]["rules"] = "/another/checkout/" + "/".join(Path(spec.rules).parts[-2:])
    (moved / "TOY" / "study.json").write_text(json.dumps(stored))
    spec = replace(spec, results=str(moved))
    resumed = run_study(spec, progress=False, n_boot=300)
    assert json.dumps(resumed) == json.dumps(summary), "the resumed study equals the uninterrupted one"
    assert "partial" not in json.loads((spec.root / "tables.json").read_text())
    log = [json.loads(line) for line in (spec.root / "log.jsonl").read_text().splitlines()]
    assert sum(e["event"] == "cell" for e in log) == 3 + 8 and all(e["seconds"] >= 0 for e in log)


def test_the_study_order_makes_every_prefix_balanced():
    from safeperc.rl.study import study_order

    order = study_order(StudySpec(seeds=(0, 1, 2)))
    assert order[:5] == [("pc", 0), ("rb", 0), ("mix", 0), ("control", 0), ("pc", 1)]
    for k in range(1, 4):  # after k seeds' blocks every arm has exactly the seeds 0..k-1
        done = order[: 4 * k]
        assert all(sorted(s for a2, s in done if a2 == arm) == list(range(k)) for arm in STUDY_ARMS)


def test_from_cells_on_an_unfinished_study_summarizes_its_balanced_prefix(toy_study, tmp_path, capsys):
    import shutil

    from safeperc.rl.evaluate import read_cells
    from safeperc.rl.report import from_cells
    from safeperc.rl.stats import summarize_cells

    spec, summary, _ = toy_study
    root = tmp_path / "TOY"
    shutil.copytree(spec.root, root)
    assert "partial" not in from_cells(root, n_boot=300)
    # killed during seed 1: pc_s1 and rb_s1 have their cells, mix_s1 and control_s1 not yet
    for name in ("mix_s1", "control_s1"):
        shutil.rmtree(root / "cells" / name)
    got = from_cells(root, n_boot=300)
    assert got["partial"] == "partial: 1 of 2 seeds"
    arms = got["fog"]["40"]["arms"]
    assert all(arms[a]["seeds"] == 1 and arms[a]["seed_ids"] == [0] for a in ("pc", "rb", "mix", "control"))
    seed0 = [c for c in read_cells(spec.root) if c["seed"] in (-1, 0)]
    assert json.dumps(got["fog"]) == json.dumps(summarize_cells(seed0, n_boot=300)["fog"]), \
        "the prefix's tables are those of its cells alone"
    assert main(["eval", "--from-cells", str(root), "--json"]) == 0
    captured = capsys.readouterr()
    assert "partial: 1 of 2 seeds" in captured.err and "2 cell(s) of later seeds left out" in captured.err
    out = json.loads(captured.out)
    assert set(out) == {"fog"} and out["fog"]["40"]["arms"]["rb"]["seeds"] == 1
    assert main(["eval", "--from-cells", str(root)]) == 0
    assert (root / "tables.md").read_text().startswith("**partial: 1 of 2 seeds**")
    # a seed missing at one arm before a later seed is complete: the prefix stops at the gap
    shutil.rmtree(root / "cells" / "pc_s0")
    assert from_cells(root, n_boot=300)["partial"] == "partial: 0 of 2 seeds"


def test_two_worker_processes_give_the_same_runs_cells_and_tables(toy_study, tmp_path):
    """--jobs 2: a seed's trainings, then its cells, in two spawned processes: every run's metrics, every
    cell and the tables are the one-process study's, byte for byte (content keys and seeds decide them,
    not the process); the log has one line per run and cell all the same."""
    spec, _, _ = toy_study
    import dataclasses

    parallel = dataclasses.replace(spec, results=str(tmp_path / "results"), work=str(tmp_path / "work"))
    run_study(parallel, progress=False, n_boot=300, jobs=2)
    one, two = spec.root, parallel.root
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file() and p.name not in ("log.jsonl",
                                                                                                  "study.json"))
    assert files and files == sorted(p.relative_to(two) for p in two.rglob("*")
                                     if p.is_file() and p.name not in ("log.jsonl", "study.json"))
    def content(path: Path) -> bytes:  # a run's wall times are the only thing allowed to differ
        if path.name != "metrics.jsonl":
            return path.read_bytes()
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        timed = ("seconds", "rollout_seconds")
        return json.dumps([{k: v for k, v in r.items() if k not in timed} for r in rows]).encode()

    assert [str(f) for f in files if content(one / f) != content(two / f)] == []
    events = [json.loads(line)["event"] for line in (two / "log.jsonl").read_text().splitlines()]
    assert events.count("train") == 8 and events.count("cell") == 3 + 8  # 3 baselines + 8 runs, one fog


def test_jobs_must_be_a_positive_whole_number(toy_study):
    spec, _, _ = toy_study
    for jobs in (0, -1, True, 1.5):
        with pytest.raises(ValueError, match="--jobs"):
            run_study(spec, progress=False, jobs=jobs)


def test_the_queue_worker_gives_the_studys_runs_and_cells(toy_study, tmp_path, capsys):
    """scripts/study_queue.py (how seeds 2-3 of results/STUDY were produced): one worker over seed 0 of the
    toy study's settings gives the same run files and cells as the study; a second worker finds every task
    claimed and does nothing."""
    import importlib.util

    spec, _, _ = toy_study
    path = Path(__file__).resolve().parents[2] / "scripts" / "study_queue.py"
    module_spec = importlib.util.spec_from_file_location("study_queue", path)
    queue = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(queue)
    results, work = tmp_path / "results", tmp_path / "work"
    argv = ["--name", "TOY", "--seeds", "0", "--epochs", "2", "--rollouts", "2", "--steps", "6", "--init", spec.init,
            "--fogs", "40", "--episodes", "3", "--eval-steps", "4", "--families", "lead_brake,empty_road",
            "--results", str(results), "--work", str(work)]
    assert queue.main([*argv, "--worker", "A"]) == 0
    assert queue.main([*argv, "--worker", "B"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 8 and all(" A " in line for line in lines)  # 4 trainings + 4 cells, all worker A's
    for arm in STUDY_ARMS:
        cell = f"cells/{arm}_s0/fog40.json"
        assert (results / "TOY" / cell).read_bytes() == (spec.root / cell).read_bytes()
        for small in ("config.json", "provenance.json"):
            assert (results / "TOY" / "runs" / f"{arm}_s0" / small).is_file()
