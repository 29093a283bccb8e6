"""Smoke tests of `rulebook train` and `rulebook eval` at a toy budget, from a random tiny detector."""

import json

import pytest
import torch

from rulebook.cli import main
from safeperc.detector.augment import sequence_length
from safeperc.detector.checkpoint import export_detector
from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.tokenizer import Tokenizer
from safeperc.rl.config import TrainConfig
from safeperc.rl.report import EvalRequest, evaluate_runs
from safeperc.rl.train import LAST, read_metrics, train
from safeperc.world.actors import CLASSES

TOY = dict(epochs=2, rollouts=2, steps=10, families=("lead_brake", "ped_crossing"), minibatch=10)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread, as the entry points set it: 2 threads on 2 shared cores oversubscribe them."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny_detector(tmp_path_factory):
    """A randomly initialised small detector (tests never depend on a long pretraining run)."""
    torch.manual_seed(0)
    tok = Tokenizer(CLASSES)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=tok.vocab_size, max_len=sequence_length(4), d_model=32,
                                           n_heads=2, n_decoder_layers=1, stem_channels=(8, 16)))
    path = tmp_path_factory.mktemp("init") / "detector.pt"
    export_detector(model, tok, 4, {"note": "random"}, path)
    return path


@pytest.fixture(scope="module")
def runs(tiny_detector, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for reward in ("pc", "rb"):
        out[reward] = root / reward
        train(TrainConfig(reward=reward, init=str(tiny_detector), **TOY), out[reward], progress=False)
    return out


def _weights(run):
    return torch.load(run / LAST, map_location="cpu", weights_only=True)["model"]


def test_training_writes_one_metrics_line_per_epoch(runs):
    rows = read_metrics(runs["rb"])
    assert [r["epoch"] for r in rows] == [0, 1]
    for key in ("loss_total", "loss_pc", "loss_rb", "grad_norm", "violation", "collisions", "charged_boxes"):
        assert key in rows[0]
    assert json.loads((runs["rb"] / "config.json").read_text())["reward"] == "rb"


def test_resume_after_an_interruption_loses_nothing_and_repeats_the_run(runs, tiny_detector, tmp_path):
    config = TrainConfig(reward="pc", init=str(tiny_detector), **TOY)
    train(config, tmp_path / "run", progress=False, stop_after=1)  # "killed" after its first epoch
    assert [r["epoch"] for r in read_metrics(tmp_path / "run")] == [0]
    with pytest.raises(ValueError, match="--resume"):
        train(config, tmp_path / "run", progress=False)
    train(config, tmp_path / "run", resume=True, progress=False)
    resumed, straight = read_metrics(tmp_path / "run"), read_metrics(runs["pc"])
    assert [r["epoch"] for r in resumed] == [0, 1]
    for a, b in zip(resumed, straight):
        assert a["loss_total"] == b["loss_total"] and a["violation"] == b["violation"]
    for name, w in _weights(runs["pc"]).items():
        assert torch.equal(w, _weights(tmp_path / "run")[name]), name


def test_cli_errors_are_one_line_and_exit_2(runs, capsys):
    assert main(["train", "--out", str(runs["rb"]), "--epochs", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err
    assert main(["train", "--rules", "rules/examples/pedestrian_clearance.rb", "--out", "x"]) == 2
    assert "obj.lateral" in capsys.readouterr().err
    assert main(["eval", str(runs["rb"]) + "_missing", "--out", "r"]) == 2


def test_eval_on_a_tiny_budget_writes_every_table_and_figure(runs, tmp_path):
    summary = evaluate_runs(EvalRequest((runs["pc"], runs["rb"]), (0.0, 40.0), episodes=2, out=tmp_path, steps=5),
                            progress=False)
    tables = (tmp_path / "tables.md").read_text()
    for title in ("Violations at fog 0", "Violations at fog 40", "Accuracy on prioritized", "rb - pc"):
        assert title in tables
    assert set(summary["table"]["0"]) == {"pretrained", "pc", "rb", "ground truth"}
    gt = summary["table"]["40"]["ground truth"]
    assert gt["regret"][0] == 0 and gt["episodes"] == 2
    for png in ("losses.png", "detections.png", "violations_per_fog.png"):
        assert (tmp_path / png).stat().st_size > 5_000, png
    episodes = json.loads((tmp_path / "results.json").read_text())["episodes"]
    assert len(episodes) == 2 * 2 * 4  # episodes x fogs x (pretrained, pc, rb, ground truth)
    assert len(list((tmp_path / "cells").glob("*.json"))) == 3 * 2  # one cached cell per (model, fog)
    again = evaluate_runs(EvalRequest((runs["pc"], runs["rb"]), (0.0, 40.0), episodes=2, out=tmp_path, steps=5),
                          progress=False)
    assert json.dumps(again["table"]) == json.dumps(summary["table"]), "a rerun reuses the cached cells"


def test_attribution_rescores_exactly_the_rollouts_violations(tiny_detector):
    """The leave-one-out decomposition starts from the same realization the loop scored."""
    import numpy as np

    from safeperc.detector.checkpoint import load_policy
    from safeperc.detector.fusion import FusionConfig
    from safeperc.rl.attribution import object_shares
    from safeperc.rl.books import closed_loop_book
    from safeperc.rl.train import sample_rollouts, scenario_for
    from safeperc.world.loop import Episode

    config = TrainConfig(init=str(tiny_detector), **TOY)
    book = closed_loop_book(config.rules, config.controller_rules)
    scenarios = [scenario_for(config, book, 0, r) for r in range(2)]
    episodes = [Episode(book, sc) for sc in scenarios]
    try:
        rollouts = sample_rollouts(load_policy(tiny_detector), episodes, scenarios, 8, 1.0,
                                   torch.Generator().manual_seed(0), FusionConfig())
        for ro in rollouts:
            violation, phi, psi = object_shares(book.score, ro.steps, episodes[0].lane, episodes[0].max_objects)
            np.testing.assert_allclose(violation, ro.violations)
            np.testing.assert_allclose(phi.sum(axis=1) + psi, np.maximum(violation, phi.sum(axis=1)))
    finally:
        for ep in episodes:
            ep.close()


def test_reinforce_with_a_leave_one_out_baseline_trains(tiny_detector, tmp_path):
    config = TrainConfig(reward="mix", estimator="loo", init=str(tiny_detector), **{**TOY, "epochs": 1})
    train(config, tmp_path / "loo", progress=False)
    row = read_metrics(tmp_path / "loo")[0]
    assert len(set(row["families"])) == 1, "rollouts of a leave-one-out epoch share one start state"
    # a random detector often earns every rollout the same return: then every advantage is 0
    assert row["grad_norm"] >= 0 and torch.isfinite(torch.tensor(row["loss_total"]))
    assert (tmp_path / "loo" / "detector.pt").is_file()


def test_update_with_sparse_weights_equals_full_autograd(tiny_detector):
    """Images without weight skip autograd in `update`; the step must equal the one full autograd takes."""
    import copy

    import numpy as np

    from safeperc.detector.checkpoint import load_policy
    from safeperc.rl.train import EpochTargets, update

    policy = load_policy(tiny_detector)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, size=(7, 96, 96, 3), dtype=np.uint8)
    tokens = policy.sample(images, 1.0, torch.Generator().manual_seed(0)).tokens
    w_rb = torch.zeros(tokens.shape)
    w_rb[[1, 5], :4] = torch.tensor([0.5, 1.0, 0.25, 2.0])  # two weighted images, one per minibatch
    unit = torch.full(tokens.shape, 1.0 / tokens.numel())
    targets = EpochTargets(images, tokens, torch.zeros(tokens.shape), w_rb, unit, unit, 1.0, 1.0, 2)
    config = TrainConfig(minibatch=4)
    sparse = copy.deepcopy(policy)
    optimizer = torch.optim.SGD(sparse.model.parameters(), lr=0.1)
    logged = update(sparse, optimizer, targets, config)
    full = copy.deepcopy(policy)
    full.model.train()
    loss = -(w_rb * full.log_prob(images, tokens)).sum()
    loss.backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(list(full.model.parameters()), config.grad_clip)
    torch.optim.SGD(full.model.parameters(), lr=0.1).step()
    assert logged["grad_norm"] == pytest.approx(float(grad_norm), rel=1e-5)
    assert logged["loss_total"] == pytest.approx(float(loss.detach()), rel=1e-5)
    for a, b in zip(sparse.model.parameters(), full.model.parameters()):
        assert torch.allclose(a, b, atol=1e-6)
