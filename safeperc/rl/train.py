"""`rulebook train`: RL fine-tuning of the detector with rulebook rewards (the paper's Algorithms 1-2).

Data flow, one epoch (Algorithm 1):
  for each of `rollouts` rollouts, a random initial state (a scenario of the training map) ->
  Algorithm 2, all rollouts in lockstep, for T steps (fewer for a rollout that collides: the loop
  ends it at its contact state, which is scored): the frame s_t -> tokens sampled from pi_theta
  (policy.sample) -> the tracked perception (rl/perception.py: fusion with radar, Kalman tracker; one
  stack per rollout) -> the rule file's controller -> one world step; the realization's per-step
  violations from the compiled rules ->
  rewards: per-box attribution (attribution.py) -> per-token targets and weights (rewards.py) ->
  Loss = -(1/N) sum_i sum_j log pi(A_ij | T_i) R_ij, gradients accumulated over every image of every
  rollout, one Adam step (lr 1e-4, clip 1.0) -> checkpoint + one JSONL line, written atomically.

The run folder (`--out`, runs.py): config.json, metrics.jsonl (one object per finished epoch), last.pt
(weights, optimizer, epochs done), detector.pt (the fine-tuned detector, loadable by load_policy),
provenance.json (code commit, starting checkpoint's sha256). `--resume` continues after the last
finished epoch; every epoch's scenarios, token samples and mini-batch order derive from (seed, epoch),
so a resumed run repeats an uninterrupted one; a detector.pt older than last.pt (a kill between the
two writes) is re-exported from last.pt.

Per-update diagnostics in metrics.jsonl (is the update in a useful regime?):
* grad_norm: global L2 norm of the accumulated gradient before clipping;
* update_norm: L2 norm of theta_after - theta_before over all weights; updated_fraction: the share
  of weights the step changed;
* kl: KL(pi_before || pi_after) of the sampling policies (at `temperature`) on `kl_images` of the
  epoch's images (a seeded subset), per image summed over tokens, with the unbiased "k3" estimator
  on the rollout's own tokens (sampled from pi_before, whose log-probs sampling recorded): per token
  r - 1 - log r with r = pi_after / pi_before, >= 0 and exact in expectation; one forward pass over
  the subset after the step.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from safeperc.detector.checkpoint import export_detector, load_policy, save_atomic
from safeperc.detector.policy import DetectorPolicy
from safeperc.rl.attribution import BoxBlame, StepPerception, attribute
from safeperc.rl.books import ClosedLoopBook, closed_loop_book
from safeperc.rl.config import TrainConfig
from safeperc.rl.outcomes import rule_totals
from safeperc.rl.perception import SCORE_THRESHOLD, new_stacks, perceive
from safeperc.rl.rewards import (
    corrected_sequence,
    loo_advantages,
    mix_weights,
    perception_step_reward,
    permute_box_weights,
    returns_to_go,
)
from safeperc.rl.runs import (
    CONFIG,
    DETECTOR,
    LAST,
    METRICS,
    PROVENANCE,
    RunFolderError,
    provenance,
    read_metrics,
    write_json_atomic,
    write_text_atomic,
)
from safeperc.world.loop import Collision, Episode, step_lockstep
from safeperc.world.scenarios import Scenario, make_scenario

RESUMABLE_CHANGES = ("epochs", "threads")  # settings a resumed run may change
__all__ = ["CONFIG", "DETECTOR", "LAST", "METRICS", "RunFolderError", "read_metrics", "train"]


# =====================================================================================================
# Rollouts (Algorithm 2)
# =====================================================================================================
@dataclass(frozen=True)
class Rollout:
    """One rollout of T steps: what the loss and the attribution need."""

    scenario: Scenario
    images: np.ndarray  # (T, H, W, 3) uint8 frames s_t
    tokens: np.ndarray  # (T, L) sampled token sequences A_t
    log_probs: np.ndarray  # (T, L) their log-probs under the sampling policy (0 after EOS)
    token_starts: tuple[np.ndarray, ...]  # (T) first token of each decoded box
    steps: tuple[StepPerception, ...]  # (T) boxes, ground truth, command
    violations: np.ndarray  # (T, K) per-step violations of x_t (T < steps after a collision)
    collided: bool  # the rollout reached a contact state (world.loop.contact_states) and ended there
    collision: Collision | None = None  # the loop's record of it (step, impact speed)


def scenario_for(config: TrainConfig, book: ClosedLoopBook, epoch: int, rollout: int) -> Scenario:
    """The random initial state of one rollout, a function of (seed, epoch, rollout) only.

    With the leave-one-out estimator every rollout of an epoch shares rollout 0's start state.
    """
    rollout = 0 if config.estimator == "loo" else rollout
    rng = np.random.default_rng([config.seed, epoch, rollout, 7])
    weights = np.asarray(config.families_weights or [1.0] * len(config.families), dtype=np.float64)
    family = config.families[int(rng.choice(len(config.families), p=weights / weights.sum()))]
    return make_scenario(family, config.map_name, int(rng.integers(1 << 30)), book.params)


def sample_rollouts(policy: DetectorPolicy, episodes: list[Episode], scenarios: list[Scenario], steps: int,
                    temperature: float, generator: torch.Generator, on_step=None) -> list[Rollout]:
    """Run all episodes in lockstep for up to `steps` steps with tokens sampled from the policy.

    Each episode restarts from its scenario with a fresh perception stack (rl/perception.py); an
    episode that reaches a contact state ends there (world/loop.py: its contact state is recorded and
    scored, it takes no further step), so its rollout has fewer than `steps` steps."""
    for ep, sc in zip(episodes, scenarios):
        ep.reset(sc)
    stacks = new_stacks(episodes)
    R = len(episodes)
    images = [[] for _ in range(R)]
    tokens = [[] for _ in range(R)]
    log_probs = [[] for _ in range(R)]
    starts = [[] for _ in range(R)]
    records: list[list[StepPerception]] = [[] for _ in range(R)]
    for _ in range(steps):
        live = [r for r in range(R) if not episodes[r].done]
        if not live:
            break
        frames = [episodes[r].observe() for r in live]
        batch = np.stack([f.rgb for f in frames])  # (live, H, W, 3)
        samples = policy.sample(batch, temperature=temperature, generator=generator)
        detections = policy.detections(samples)
        seen = perceive([stacks[r] for r in live], frames, detections)
        truths = [tuple(episodes[r].true_boxes()) for r in live]
        speeds = [episodes[r].ego_v for r in live]
        perceived: list = [()] * R
        for j, r in enumerate(live):
            perceived[r] = seen[j].boxes
        done = step_lockstep(episodes, perceived)
        for j, r in enumerate(live):
            f, d = frames[j], detections[j]
            actor_of = {box: i for i, box in enumerate(truths[j])}
            records[r].append(StepPerception(
                pred_boxes=d.boxes, pred_classes=d.classes, used=d.scores >= SCORE_THRESHOLD,
                perceived=seen[j].boxes, gt_boxes=f.boxes, gt_classes=f.classes, gt_boxes3d=f.boxes3d,
                gt_actor=np.array([actor_of[b] for b in f.boxes3d], dtype=np.int64), true_boxes=truths[j],
                ego_v=float(speeds[j]), command=float(done[r].command), box_track=seen[j].box_track))
            images[r].append(f.rgb)
            tokens[r].append(samples.tokens[j].numpy())
            log_probs[r].append(samples.log_probs[j].detach().numpy())
            starts[r].append(d.token_start)
        if on_step is not None:
            on_step()
    return [Rollout(sc, np.stack(images[r]), np.stack(tokens[r]), np.stack(log_probs[r]), tuple(starts[r]),
                    tuple(records[r]), ep.violations(), ep.collision is not None, ep.collision)
            for r, (ep, sc) in enumerate(zip(episodes, scenarios))]


# =====================================================================================================
# Rewards (section V-D, or REINFORCE with a leave-one-out baseline)
# =====================================================================================================
@dataclass(frozen=True)
class EpochTargets:
    images: np.ndarray  # (B, H, W, 3), B = rollouts x steps
    tokens: torch.Tensor  # (B, L) targets
    w_pc: torch.Tensor  # (B, L) perception part of the weight, scaled (beta and normalisation applied)
    w_rb: torch.Tensor  # (B, L) rulebook part
    unit_pc: torch.Tensor  # (B, L) the raw perception weights scaled to unit sum (for the logged loss_pc)
    unit_rb: torch.Tensor  # (B, L) the same for the rulebook weights (loss_rb)
    raw_pc: float  # sums of the unscaled weights (how much signal the epoch had)
    raw_rb: float
    charged_boxes: int  # boxes (wrong detections or misses) charged with a violation
    sampled: torch.Tensor | None = None  # (B, L) the rollouts' sampled tokens (the KL estimate's samples)
    sampled_log_probs: torch.Tensor | None = None  # (B, L) their log-probs when sampled (None: recomputed)


def reward_score(book: ClosedLoopBook, config: TrainConfig):
    """The scorer rewards are computed with: the rule book's, each state's rule value capped at `state_cap`."""
    if config.state_cap is None:
        return book.score
    cap = float(config.state_cap)
    return lambda world: np.minimum(book.score(world), cap)


def paper_targets(policy: DetectorPolicy, rollouts: list[Rollout], blames: list[list[BoxBlame]],
                  config: TrainConfig, epoch: int = 0) -> EpochTargets:
    tok, L, max_obj = policy.tokenizer, policy.rules.length, policy.rules.max_objects
    seqs, w_pc, w_rb, charged = [], [], [], 0
    for ro, bl in zip(rollouts, blames):
        for t, (step, blame) in enumerate(zip(ro.steps, bl)):
            target = corrected_sequence(tok, max_obj, L, ro.tokens[t], ro.token_starts[t], step.gt_boxes,
                                        step.gt_classes, blame, config.w_percp)
            seqs.append(target.tokens)
            w_pc.append(target.w_pc)
            w_rb.append(target.w_rb)
            charged += int((blame.pred_rb.sum(axis=1) > 0).sum() + (blame.missed_rb.sum(axis=1) > 0).sum())
    seqs_arr, w_rb_arr = np.stack(seqs), np.stack(w_rb)
    if config.reward == "control":  # rb's weights on random boxes of the epoch (rewards.py, control arm)
        rng = np.random.default_rng([config.seed, epoch, 11])
        w_rb_arr = permute_box_weights(w_rb_arr, seqs_arr, tok.eos, rng)
    return _finish(rollouts, seqs_arr, np.stack(w_pc), w_rb_arr, config, charged)


def loo_targets(policy: DetectorPolicy, rollouts: list[Rollout], blames: list[list[BoxBlame]],
                config: TrainConfig, epoch: int = 0) -> EpochTargets:
    """REINFORCE: sampled tokens weighted by leave-one-out advantages of the returns-to-go."""
    # rollouts that ended at a collision are shorter: their missing steps earn 0 reward (padding), and
    # only their real steps carry tokens
    lengths = [len(ro.steps) for ro in rollouts]
    T = max(lengths)
    r_pc, r_rb = np.zeros((len(rollouts), T)), np.zeros((len(rollouts), T))
    cap = np.inf if config.state_cap is None else config.state_cap
    for r, (ro, bl) in enumerate(zip(rollouts, blames)):
        r_pc[r, :lengths[r]] = [perception_step_reward(b, config.w_percp) for b in bl]
        r_rb[r, :lengths[r]] = -np.minimum(ro.violations, cap).sum(axis=1)  # less is better
    a_pc, a_rb = (loo_advantages(returns_to_go(r)) for r in (r_pc, r_rb))
    a_pc, a_rb = (np.concatenate([a[r, :n] for r, n in enumerate(lengths)]) for a in (a_pc, a_rb))
    if config.normalize:  # each part to unit scale before mixing (NOTES: the parts differ by 10-100x)
        a_pc, a_rb = (a / (np.abs(a).mean() + 1e-12) / a.size for a in (a_pc, a_rb))
    tokens = np.concatenate([ro.tokens for ro in rollouts])  # (B, L)
    mask = tokens != policy.tokenizer.pad
    w_pc = a_pc.reshape(-1, 1) * mask
    w_rb = a_rb.reshape(-1, 1) * mask
    return _finish(rollouts, tokens, w_pc, w_rb, config, int((np.abs(a_rb) > 0).sum()), scaled=True)


def _finish(rollouts: list[Rollout], tokens: np.ndarray, w_pc: np.ndarray, w_rb: np.ndarray, config: TrainConfig,
            charged: int, scaled: bool = False) -> EpochTargets:
    beta = config.effective_beta
    if scaled:
        s_pc, s_rb = beta * w_pc, (1 - beta) * w_rb
    else:
        s_pc, s_rb = mix_weights(w_pc, w_rb, beta, config.normalize)
        if not config.normalize:  # the paper's 1/N over the epoch's images
            s_pc, s_rb = s_pc / len(tokens), s_rb / len(tokens)
    def unit(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x / max(float(np.abs(x).sum()), 1e-12), dtype=torch.float32)

    return EpochTargets(np.concatenate([ro.images for ro in rollouts]), torch.as_tensor(tokens),
                        torch.as_tensor(s_pc, dtype=torch.float32), torch.as_tensor(s_rb, dtype=torch.float32),
                        unit(w_pc), unit(w_rb), float(np.abs(w_pc).sum()), float(np.abs(w_rb).sum()), charged,
                        torch.as_tensor(np.concatenate([ro.tokens for ro in rollouts])),
                        torch.as_tensor(np.concatenate([ro.log_probs for ro in rollouts])))


# =====================================================================================================
# Update (Algorithm 1: gradients accumulated over all rollouts, one Adam step)
# =====================================================================================================
def update(policy: DetectorPolicy, optimizer: torch.optim.Optimizer, targets: EpochTargets,
           config: TrainConfig, kl_index: np.ndarray | None = None) -> dict[str, float]:
    """One epoch's step. Returns the losses (total, and perception / rulebook parts each normalised to
    unit weight, as the paper's Fig. 3 plots them) and the diagnostics of the module docstring:
    grad_norm (before clipping), update_norm, updated_fraction, and kl on the images `kl_index`."""
    model = policy.model
    before = [p.detach().clone() for p in model.parameters()]
    kl_old = None
    if kl_index is not None and len(kl_index):
        kl_old = (targets.sampled_log_probs[torch.as_tensor(kl_index)] if targets.sampled_log_probs is not None
                  else _kl_log_probs(policy, targets, kl_index, config.temperature))
    model.train()
    optimizer.zero_grad(set_to_none=True)
    w = targets.w_pc + targets.w_rb  # (B, L)
    unit_pc, unit_rb = targets.unit_pc, targets.unit_rb
    total = part_pc = part_rb = 0.0
    B = len(targets.tokens)
    for lo in range(0, B, config.minibatch):
        index = torch.arange(lo, min(B, lo + config.minibatch))
        lp = _log_probs(policy, targets, index, weighted=w[index].abs().sum(dim=1) > 0)
        loss = -(w[index] * lp).sum()
        if lp.requires_grad:
            loss.backward()
        total += float(loss.detach())
        part_pc += float(-(unit_pc[index] * lp.detach()).sum())
        part_rb += float(-(unit_rb[index] * lp.detach()).sum())
    params = [p for p in model.parameters() if p.grad is not None]
    grad_norm = float(torch.nn.utils.clip_grad_norm_(params, config.grad_clip)) if params else 0.0
    if params:
        optimizer.step()
    model.eval()
    with torch.no_grad():
        deltas = [p.detach() - b for p, b in zip(model.parameters(), before)]
        update_norm = float(torch.sqrt(sum((d.double() ** 2).sum() for d in deltas)))
        changed = sum(int((d != 0).sum()) for d in deltas) / max(1, sum(d.numel() for d in deltas))
    out = {"loss_total": total, "loss_pc": part_pc, "loss_rb": part_rb, "grad_norm": grad_norm,
           "update_norm": update_norm, "updated_fraction": changed}
    if kl_old is not None:
        kl_new = _kl_log_probs(policy, targets, kl_index, config.temperature)
        log_ratio = (kl_new - kl_old).double()  # (n, L): log pi_after - log pi_before, 0 at PAD
        out["kl"] = float((torch.expm1(log_ratio) - log_ratio).sum(dim=1).mean())
    return out


def _kl_log_probs(policy: DetectorPolicy, targets: EpochTargets, index: np.ndarray | None,
                  temperature: float) -> torch.Tensor | None:
    """(n, L) log pi of the sampled tokens of images `index` (no gradient), or None without a subset."""
    if index is None or len(index) == 0 or targets.sampled is None:
        return None
    with torch.no_grad():
        return policy.log_prob(targets.images[index], targets.sampled[torch.as_tensor(index)], temperature)


def kl_subset(config: TrainConfig, epoch: int, n_images: int) -> np.ndarray:
    """The images of an epoch the KL is estimated on: `kl_images` of them, seeded by (seed, epoch)."""
    rng = np.random.default_rng([config.seed, epoch, 13])
    return np.sort(rng.choice(n_images, size=min(config.kl_images, n_images), replace=False))


def _log_probs(policy: DetectorPolicy, targets: EpochTargets, index: torch.Tensor,
               weighted: torch.Tensor) -> torch.Tensor:
    """log pi of the target tokens of images `index` (b, L): with gradients only where a row has weight.

    The losses of Fig. 3 need every image's log-probabilities, the gradient only the weighted ones; the
    rulebook reward weighs a few dozen of an epoch's 500 images, so the rest skip autograd."""
    images, tokens = targets.images[index.numpy()], targets.tokens[index]
    if bool(weighted.all()):
        return policy.log_prob(images, tokens)
    rest = torch.nonzero(~weighted).squeeze(1)
    with torch.no_grad():
        lp = torch.zeros(tokens.shape).index_put((rest,), policy.log_prob(images[rest.numpy()], tokens[rest]))
    if bool(weighted.any()):
        rows = torch.nonzero(weighted).squeeze(1)
        lp = lp.index_put((rows,), policy.log_prob(images[rows.numpy()], tokens[rows]))
    return lp


# =====================================================================================================
# The run folder: config, checkpoints, metrics, resume
# =====================================================================================================
def init_path(config: TrainConfig) -> Path:
    from safeperc.rl.runs import init_path as _init_path

    return _init_path(config.init)


def _prepare_folder(config: TrainConfig, out: Path, resume: bool) -> int:
    """Check the run folder; returns the number of finished epochs (0 for a fresh run)."""
    last = out / LAST
    if last.is_file() and not resume:
        raise RunFolderError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    if not last.is_file():
        out.mkdir(parents=True, exist_ok=True)
        config.save(out / CONFIG)
        write_json_atomic(out / PROVENANCE, provenance(config.init), indent=2)
        write_text_atomic(out / METRICS, "")
        return 0
    stored = TrainConfig.load(out / CONFIG)
    changed = [k for k, v in config.to_dict().items() if k not in RESUMABLE_CHANGES and stored.to_dict()[k] != v]
    if changed:
        raise RunFolderError(f"{out} was trained with other settings ({', '.join(changed)}); "
                             "resume with the same ones")
    config.save(out / CONFIG)
    done = int(torch.load(last, map_location="cpu", weights_only=True)["epochs_done"])
    # keep exactly the finished epochs' metrics: a kill between the metrics line and the checkpoint
    # would otherwise leave a line for an epoch that is about to be redone
    kept = [m for m in read_metrics(out) if m["epoch"] < done]
    write_text_atomic(out / METRICS, "".join(json.dumps(m) + "\n" for m in kept))
    return done


def _detector_epochs(out: Path) -> int | None:
    """epochs_done recorded in the run's detector.pt (None when missing or unreadable)."""
    try:
        return int(torch.load(out / DETECTOR, map_location="cpu", weights_only=True)["meta"]["epochs_done"])
    except Exception:  # missing, torn by a kill, or written by an older version
        return None


def train(config: TrainConfig, out: Path | str, resume: bool = False, progress: bool = True,
          stop_after: int | None = None, on_epoch: Callable[[int], None] | None = None) -> Path:
    """Fine-tune per `config` into the run folder `out`; returns the path of the fine-tuned detector.

    `stop_after` ends the process's work after that many epochs of this call (tests use it to simulate
    a kill between epochs); `on_epoch(epoch)` is called after each finished epoch (the study driver's
    progress bar: rich allows one live display, so the driver passes progress=False).
    """
    out = Path(out)
    torch.set_num_threads(config.threads)  # deliberately: see TrainConfig.threads
    book = closed_loop_book(config.rules, config.controller_rules)
    policy = load_policy(init_path(config))
    start = _prepare_folder(config, out, resume)
    torch.manual_seed(config.seed)
    optimizer = torch.optim.Adam(policy.model.parameters(), lr=config.lr)
    meta = {"init": str(init_path(config)), "rules": config.rules, "reward": config.reward,
            "beta": config.effective_beta, "estimator": config.estimator, "seed": config.seed}
    if start > 0:
        state = torch.load(out / LAST, map_location="cpu", weights_only=True)
        policy.model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        if _detector_epochs(out) != start:  # killed between last.pt and detector.pt: detector.pt is stale
            export_detector(policy.model, policy.tokenizer, policy.rules.max_objects,
                            {**meta, "epochs_done": start}, out / DETECTOR)
    policy.model.eval()
    lane_book = book
    episodes: list[Episode] = []
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=not progress, transient=False) as bar:
        epochs_task = bar.add_task(f"train {config.reward}", total=config.epochs, completed=start)
        steps_task = bar.add_task("  rollout steps", total=config.steps)
        try:
            for epoch in range(start, config.epochs):
                if stop_after is not None and epoch - start >= stop_after:
                    break
                t0 = time.perf_counter()
                # ---- Algorithm 1: max_traj random initial states, rollouts in lockstep
                scenarios = [scenario_for(config, book, epoch, r) for r in range(config.rollouts)]
                if not episodes:
                    episodes = [Episode(lane_book, sc, fog=config.fog) for sc in scenarios]
                generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
                bar.reset(steps_task, total=config.steps)
                rollouts = sample_rollouts(policy, episodes, scenarios, config.steps, config.temperature, generator,
                                           on_step=lambda: bar.advance(steps_task))
                t_roll = time.perf_counter() - t0
                # ---- rewards from violations
                lane, max_objects = episodes[0].lane, episodes[0].max_objects
                blames = [attribute(reward_score(book, config), book.control, book.overs, ro.steps, lane, max_objects,
                                    config.iou_threshold, config.control_tol, config.horizon) for ro in rollouts]
                make = loo_targets if config.estimator == "loo" else paper_targets
                targets = make(policy, rollouts, blames, config, epoch)
                # ---- update
                kl_index = kl_subset(config, epoch, len(targets.images)) if config.kl_images else None
                losses = update(policy, optimizer, targets, config, kl_index)
                metrics = _epoch_metrics(epoch, book, rollouts, blames, targets, losses, t_roll,
                                         time.perf_counter() - t0)
                # metrics line first, then the checkpoint: resume drops lines of unfinished epochs
                with open(out / METRICS, "a") as fh:
                    fh.write(json.dumps(metrics) + "\n")
                save_atomic({"model": policy.model.state_dict(), "optimizer": optimizer.state_dict(),
                             "epochs_done": epoch + 1}, out / LAST)
                export_detector(policy.model, policy.tokenizer, policy.rules.max_objects,
                                {**meta, "epochs_done": epoch + 1}, out / DETECTOR)
                bar.advance(epochs_task)
                if on_epoch is not None:
                    on_epoch(epoch)
        finally:
            for ep in episodes:
                ep.close()
    return out / DETECTOR


def _epoch_metrics(epoch: int, book: ClosedLoopBook, rollouts: list[Rollout], blames: list[list[BoxBlame]],
                   targets: EpochTargets, losses: dict[str, float], t_roll: float, seconds: float) -> dict:
    matched = sum(int((~b.missed).sum()) for bl in blames for b in bl)  # found by a box the controller used
    visible = sum(len(b.missed) for bl in blames for b in bl)
    predicted = sum(int(np.count_nonzero(st.used)) for ro in rollouts for st in ro.steps)  # used boxes
    below = sum(int((b.match >= 0).sum() - (~b.missed).sum()) for bl in blames for b in bl)
    totals = np.array([rule_totals(ro.violations, book.overs) for ro in rollouts]).mean(axis=0)
    return {
        "epoch": epoch, **{k: round(v, 6) for k, v in losses.items()},
        "weight_pc": round(targets.raw_pc, 4), "weight_rb": round(targets.raw_rb, 4),
        "charged_boxes": targets.charged_boxes,
        "violation": {name: round(float(v), 4) for name, v in zip(book.rule_names, totals)},
        "violation_total": round(float(totals.sum()), 4),
        "collisions": int(sum(ro.collided for ro in rollouts)),
        "recall": round(matched / max(visible, 1), 4), "precision": round(matched / max(predicted, 1), 4),
        "matched_below_threshold": below,
        "families": [ro.scenario.family for ro in rollouts],
        "rollout_seconds": round(t_roll, 2), "seconds": round(seconds, 2),
    }
