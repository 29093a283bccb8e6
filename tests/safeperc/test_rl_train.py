"""Smoke tests of `rulebook train` and `rulebook eval` at a toy budget, from a random tiny detector."""

import json

import pytest
import torch

from rulebook.cli import main
from safeperc.rl.config import TrainConfig
from safeperc.rl.report import EvalRequest, evaluate
from safeperc.rl.train import LAST, read_metrics, train
from safeperc.world.actors import CLASSES

TOY = dict(epochs=2, rollouts=2, steps=10, families=("lead_brake", "ped_crossing"), minibatch=10)


pytestmark = pytest.mark.usefixtures("one_thread")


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
    for key in ("loss_total", "loss_pc", "loss_rb", "grad_norm", "violation", "collisions", "charged_boxes",
                "update_norm", "updated_fraction", "kl", "matched_below_threshold"):
        assert key in rows[0]
    pc = read_metrics(runs["pc"])[0]  # pc always has weight: the step moves the weights
    assert pc["grad_norm"] > 0 and pc["update_norm"] > 0 and 0 < pc["updated_fraction"] <= 1
    assert pc["kl"] >= 0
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
    request = EvalRequest((runs["pc"], runs["rb"]), (0.0, 40.0), episodes=2, out=tmp_path, steps=5)
    cells, summary = evaluate(request, progress=False)
    tables = (tmp_path / "tables.md").read_text()
    for title in ("Fog 0", "Fog 40", "prioritized recall", "rb-pc", "t-interval"):
        assert title in tables
    assert set(summary["fog"]["0"]["arms"]) == {"ground-truth", "pretrained", "pc", "rb"}
    gt = summary["fog"]["40"]["arms"]["ground-truth"]
    assert gt["seeds"] == 1 and summary["fog"]["40"]["episodes"] == 2
    for png in ("losses.png", "detections.png", "violations_per_fog.png"):
        assert (tmp_path / png).stat().st_size > 5_000, png
    assert len(list((tmp_path / "cells").glob("*/fog*.json"))) == 4 * 2  # one cached cell per (model, fog)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*/fog*.json")}
    again, summary2 = evaluate(request, progress=False)
    assert json.dumps(summary2) == json.dumps(summary), "a rerun reuses the cached cells"
    assert stamps == {p: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*/fog*.json")}


def test_attribution_rescores_exactly_the_rollouts_violations(tiny_detector):
    """The leave-one-out decomposition starts from the same realization the loop scored."""
    import numpy as np

    from safeperc.detector.checkpoint import load_policy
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
                                   torch.Generator().manual_seed(0))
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
    # a random detector often earns every rollout the same return: then every advantage is 0, there is
    # no gradient and (Adam, no weight decay) the weights stay; else they move
    assert torch.isfinite(torch.tensor(row["grad_norm"])) and torch.isfinite(torch.tensor(row["loss_total"]))
    assert (row["grad_norm"] > 0) == (row["update_norm"] > 0)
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


def test_the_update_diagnostics_measure_the_step(tiny_detector):
    """update_norm is the L2 distance between the weights before and after; KL is 0 for a step of size 0
    and positive for a real one."""
    import copy

    import numpy as np

    from safeperc.detector.checkpoint import load_policy
    from safeperc.rl.train import EpochTargets, update

    policy = load_policy(tiny_detector)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, size=(6, 96, 96, 3), dtype=np.uint8)
    tokens = policy.sample(images, 1.0, torch.Generator().manual_seed(0)).tokens
    w = torch.full(tokens.shape, 1.0 / tokens.numel())
    targets = EpochTargets(images, tokens, w, torch.zeros(tokens.shape), w, w, 1.0, 0.0, 0, tokens)
    stepped = copy.deepcopy(policy)
    before = [p.detach().clone() for p in stepped.model.parameters()]
    logged = update(stepped, torch.optim.SGD(stepped.model.parameters(), lr=0.5), targets, TrainConfig(),
                    np.arange(6))
    by_hand = torch.sqrt(sum(((p.detach() - b) ** 2).sum() for p, b in zip(stepped.model.parameters(), before)))
    assert logged["update_norm"] == pytest.approx(float(by_hand), rel=1e-6) and logged["update_norm"] > 0
    assert logged["kl"] > 0
    still = copy.deepcopy(policy)
    zero = update(still, torch.optim.SGD(still.model.parameters(), lr=0.0), targets, TrainConfig(), np.arange(6))
    assert zero["update_norm"] == 0 and zero["kl"] == pytest.approx(0.0, abs=1e-12)
    assert zero["updated_fraction"] == 0
    # training passes the log-probs recorded while sampling: the same estimate without the first pass
    samples = policy.sample(images, 1.0, torch.Generator().manual_seed(0))
    recorded = EpochTargets(images, tokens, w, torch.zeros(tokens.shape), w, w, 1.0, 0.0, 0, tokens,
                            samples.log_probs)
    again = copy.deepcopy(policy)
    logged2 = update(again, torch.optim.SGD(again.model.parameters(), lr=0.5), recorded, TrainConfig(), np.arange(6))
    assert logged2["kl"] == pytest.approx(logged["kl"], rel=1e-4, abs=1e-7)


def test_a_kill_between_last_and_the_export_leaves_no_stale_detector(tiny_detector, tmp_path):
    """Simulate the kill: last.pt holds epoch 2, detector.pt still epoch 1. Resuming re-exports it."""
    config = TrainConfig(reward="pc", init=str(tiny_detector), **TOY)
    run = tmp_path / "run"
    train(config, run, progress=False, stop_after=1)
    stale = (run / "detector.pt").read_bytes()
    train(config, run, resume=True, progress=False)
    fresh = (run / "detector.pt").read_bytes()
    (run / "detector.pt").write_bytes(stale)  # as if killed right after last.pt of epoch 2
    train(config, run, resume=True, progress=False)  # nothing left to train: only the export
    det = torch.load(run / "detector.pt", map_location="cpu", weights_only=True)
    assert det["meta"]["epochs_done"] == 2
    for name, w in _weights(run).items():
        assert torch.equal(w, det["state_dict"][name]), name
    assert len(fresh) > 0


def test_every_train_config_field_is_a_flag_with_its_default(tmp_path):
    import argparse
    from dataclasses import fields

    from safeperc.rl.cli import add_train_config_flags

    parser = argparse.ArgumentParser()
    add_train_config_flags(parser)
    defaults = parser.parse_args([])
    assert TrainConfig(**{f.name: getattr(defaults, f.name) for f in fields(TrainConfig)}) == TrainConfig()
    args = parser.parse_args(["--kl-images", "3", "--no-normalize", "--families", "lead_brake,empty_road",
                              "--state-cap", "none", "--horizon", "7", "--lr", "3e-4", "--reward", "control",
                              "--families-weights", "1,3"])
    config = TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})
    assert (config.kl_images, config.normalize, config.families, config.state_cap, config.horizon, config.lr,
            config.reward, config.families_weights) == (3, False, ("lead_brake", "empty_road"), None, 7, 3e-4,
                                                         "control", (1.0, 3.0))
    help_text = parser.format_help()
    assert "KL between the policy before and after" in help_text, "a field's docstring is its flag's help"


def test_the_control_arm_needs_the_paper_estimator():
    with pytest.raises(ValueError, match="control"):
        TrainConfig(reward="control", estimator="loo")
    assert TrainConfig(reward="control").effective_beta == 0.0


def test_eval_baselines_need_no_run_folder_and_print_the_contract(runs, tmp_path, capsys):
    """Issue 13's contract: --baselines without runs; keys fog -> model -> collision_rate, totals, by_family;
    run folders given as arguments appear keyed by their name."""
    from safeperc.rl.evaluate import read_cells

    args = ["eval", "--baselines", "ground-truth,perfect-boxes,pretrained", "--fog", "0,40", "--episodes", "3",
            "--steps", "4", "--json", "--no-figures", "--out", str(tmp_path / "a")]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"fog"} and set(out["fog"]) == {"0", "40"}
    for fog in ("0", "40"):
        assert set(out["fog"][fog]) == {"ground-truth", "perfect-boxes", "pretrained"}
        for entry in out["fog"][fog].values():
            assert set(entry) == {"collision_rate", "totals", "by_family"}
            assert set(entry["totals"]) == {"collision", "clearance", "unnecessary_brake", "progress"}
            assert set(entry["by_family"]) == {"lead_brake", "ped_crossing", "stopped_vehicle"}
            assert all(set(v) == {"collision_rate"} for v in entry["by_family"].values())
    perfect = [c for c in read_cells(tmp_path / "a") if c["name"] == "perfect-boxes"]
    found = sum(r["prio_hit"] for c in perfect for r in c["episodes"])
    visible = sum(r["prio_total"] for c in perfect for r in c["episodes"])
    assert visible > 0 and found == visible, "perfect boxes find every prioritized object"
    boxes = sum(r["prio_pred"] + r["other_pred"] for c in perfect for r in c["episodes"])
    hits = sum(r["prio_pred_hit"] + r["other_pred_hit"] for c in perfect for r in c["episodes"])
    assert boxes > 0 and hits == boxes, "and every perfect box is a true positive"
    assert main(["eval", str(runs["rb"]), "--baselines", "ground-truth", "--fog", "0", "--episodes", "2",
                 "--steps", "3", "--json", "--no-figures", "--out", str(tmp_path / "b")]) == 0
    assert set(json.loads(capsys.readouterr().out)["fog"]["0"]) == {"ground-truth", "rb"}
    assert main(["eval", "--baselines", "ground-truth,oracle", "--out", str(tmp_path / "c")]) == 2
    assert "oracle" in capsys.readouterr().err
    assert main(["eval", "--from-cells", str(tmp_path / "nothing"), "--json"]) == 2


def test_control_targets_are_rbs_weights_on_other_boxes(tiny_detector):
    """The same rollouts and blames: control's rulebook weights are rb's, slot for slot permuted
    (same sum, same multiset of slot weights), and the perception part and targets are unchanged."""
    import numpy as np

    from safeperc.detector.checkpoint import load_policy
    from safeperc.detector.tokenizer import TOKENS_PER_OBJECT
    from safeperc.rl.attribution import BoxBlame, StepPerception
    from safeperc.rl.train import Rollout, paper_targets

    policy = load_policy(tiny_detector)
    tok, L = policy.tokenizer, policy.rules.length
    car = CLASSES.index("car")
    gt = np.array([[10.0, 20.0, 40.0, 50.0], [60.0, 70.0, 40.0, 52.0]], dtype=np.float32)
    steps, blames, seqs = [], [], []
    for t in range(6):
        seq = np.full(L, tok.pad, dtype=np.int64)
        seq[0] = tok.eos  # nothing detected: both objects missed
        seqs.append(seq)
        steps.append(StepPerception(np.zeros((0, 4)), np.zeros(0, np.int64), np.zeros(0, bool), (), gt,
                                    np.array([car, car]), (), np.array([0, 1]), (), 10.0, 0.0))
        missed_rb = np.zeros((2, 4))
        missed_rb[t % 2, 0] = float(t + 1)  # one charged miss per step, of size t + 1
        blames.append(BoxBlame(np.zeros(0, np.int64), np.ones(2, bool), np.zeros((0, 4)), missed_rb))
    no_boxes = tuple(np.zeros(0, np.int64) for _ in range(6))
    ro = Rollout(None, np.zeros((6, 96, 96, 3), np.uint8), np.stack(seqs), np.zeros((6, L)), no_boxes, tuple(steps),
                 np.zeros((6, 4)), False)
    rb = paper_targets(policy, [ro], [blames], TrainConfig(reward="rb", normalize=False), epoch=0)
    ctrl = paper_targets(policy, [ro], [blames], TrainConfig(reward="control", normalize=False), epoch=0)
    assert torch.equal(rb.tokens, ctrl.tokens) and torch.equal(rb.w_pc, ctrl.w_pc)
    assert float(rb.w_rb.sum()) == pytest.approx(float(ctrl.w_rb.sum()))

    def slot_weights(w, tokens):
        out = []
        for i in range(len(tokens)):
            end = int((tokens[i] == tok.eos).nonzero()[0])
            out += [float(w[i, s]) for s in range(0, end + 1, TOKENS_PER_OBJECT)]
        return sorted(out)

    assert slot_weights(rb.w_rb, rb.tokens) == pytest.approx(slot_weights(ctrl.w_rb, ctrl.tokens))
    assert not torch.equal(rb.w_rb, ctrl.w_rb), "the weights moved"
    again = paper_targets(policy, [ro], [blames], TrainConfig(reward="control", normalize=False), epoch=0)
    assert torch.equal(again.w_rb, ctrl.w_rb), "seeded by (seed, epoch)"
    other = paper_targets(policy, [ro], [blames], TrainConfig(reward="control", normalize=False), epoch=1)
    assert not torch.equal(other.w_rb, ctrl.w_rb)


def test_eval_of_baselines_alone_draws_its_figures(tmp_path, capsys):
    """Without run folders there is no training curve and no "after" detector: the figures that exist
    are drawn, the rest skipped (a baselines-only eval once crashed in the losses figure)."""
    args = ["eval", "--baselines", "ground-truth,pretrained", "--fog", "0", "--episodes", "1", "--steps", "3",
            "--json", "--out", str(tmp_path)]
    assert main(args) == 0, capsys.readouterr().err
    assert set(json.loads(capsys.readouterr().out)["fog"]["0"]) == {"ground-truth", "pretrained"}
    assert (tmp_path / "violations_per_fog.png").stat().st_size > 5_000
    assert not (tmp_path / "losses.png").exists()
