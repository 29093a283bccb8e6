"""Settings of one RL fine-tuning run (`rulebook train`): what Algorithms 1-2 and section V-D need.

Data flow: cli.py builds a `TrainConfig` from the command line -> train.py writes it to the run
folder as config.json (so `--resume` and `rulebook eval` read back exactly what was trained) ->
rewards.py and attribution.py read the reward fields. Defaults are the paper's (section V-A:
20 epochs x 5 rollouts x 100 steps, Adam, lr 1e-4, gradient clip 1.0) unless a field says otherwise.
"""

from __future__ import annotations

import ast
import inspect
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from safeperc.world.rules import DEFAULT_RULES
from safeperc.world.scenarios import FAMILIES

REWARDS: tuple[str, ...] = ("pc", "rb", "mix", "control")
ESTIMATORS: tuple[str, ...] = ("paper", "loo")
DEFAULT_CONTROLLER_RULES = str(DEFAULT_RULES)  # rules/repaired.rb (safeperc.world.rules)


@dataclass(frozen=True)
class TrainConfig:
    rules: str = str(DEFAULT_RULES)
    """Rule file whose rules give the violations (the reward). Any `.rb` works: when it declares no
    controller, or lacks the parameters the simulator needs, `controller_rules` drives the car."""
    controller_rules: str = DEFAULT_CONTROLLER_RULES
    """Rule file whose `controller` (and dt, a_brake, a_max, v_lim) drives the ego when `rules` has none."""
    reward: str = "rb"
    """"pc" (beta = 1), "rb" (beta = 0) or "mix" (beta = `beta`): r = beta r_pc + (1 - beta) r_rb (V-D);
    "control": rb's weights, each box's rulebook weight moved to a random box of the epoch (a seeded
    permutation of object slots among object slots and EOS among EOS of the epoch's corrected
    sequences): the same number, size and sum of weights as rb, without which box earned them."""
    beta: float = 0.5
    """Weight of the perception reward in "mix"; ignored by pc and rb."""
    estimator: str = "paper"
    """"paper": section V-D's per-token rewards on the ground-truth-corrected sequence (weighted teacher
    forcing); "loo": REINFORCE on the sampled tokens with a leave-one-out baseline over rollouts that
    share a start state (Pinto et al. 2023)."""
    epochs: int = 20
    """max_epoch of Algorithm 1."""
    rollouts: int = 5
    """max_traj of Algorithm 1: rollouts per epoch, run in lockstep (one batched forward pass per step)."""
    steps: int = 100
    """T of Algorithm 2: simulation steps per rollout (dt from the rule file, 0.1 s in repaired.rb)."""
    seed: int = 0
    """Seeds the weights' fine-tuning: scenarios, token sampling and mini-batch order derive from it."""
    init: str | None = None
    """Detector file to start from; None = the shipped safeperc/checkpoints/detector.pt."""
    lr: float = 1e-4
    """Adam learning rate (paper: 1e-4)."""
    grad_clip: float = 1.0
    """Global gradient-norm clip (paper: 1.0)."""
    temperature: float = 1.0
    """Sampling temperature of the policy during rollouts."""
    map_name: str = "train"
    """Map of the training scenarios (evaluation uses another one, as in the paper)."""
    fog: float = 0.0
    """Fog density during training (the paper trains in normal weather only)."""
    families: tuple[str, ...] = FAMILIES
    """Scenario families a rollout's random initial state is drawn from (uniformly)."""
    iou_threshold: float = 0.5
    """A box is a correct detection when IoU >= this with an unmatched ground-truth box of its class."""
    w_percp: float = 1.0
    """w_percp of V-D: the perception reward of each (kept or replaced) box."""
    control_tol: float = 1e-6
    """A box 'triggers' a violation only if fixing it changes the command by more than this (m/s^2)."""
    horizon: int | None = None
    """Steps of the rest of the realization a box is charged for; None = to the end (the paper's x_t..x_T)."""
    state_cap: float | None = 1000.0
    """Cap on one state's violation of one rule when it becomes a reward (None: no cap). The paper's r4
    divides by a_target, which is ~1e-13 when v_e is just below v_lim: braking there scores ~1e13 in a
    single state (measured in training), and one such state would outweigh every other box of the epoch.
    A collision at v_lim scores 225 per state, so 1000 never clips an ordinary violation."""
    normalize: bool = True
    """Scale the perception and rulebook weights of an epoch to sum to 1 each before mixing (NOTES: the
    raw perception weights swamp the rulebook ones); False keeps the paper's raw magnitudes."""
    minibatch: int = 25
    """Images per forward/backward pass; gradients accumulate over all rollouts of the epoch."""
    threads: int = 1
    """torch.set_num_threads in the entry point. One: rendering is single-threaded and a second torch
    thread on 2 shared cores oversubscribes them (measured: a 500-step epoch took 431 s of rollouts with
    2 threads beside another job, 13 s with 1), and the study runs two trainings at once. With the 2
    cores to itself a run is faster with 2 (the image encoder's convolutions and the gradient pass:
    `benchmarks/bench_train.py`, which uses 2, docs/results.md "Speed")."""
    families_weights: tuple[float, ...] = field(default=())
    """Optional weights of `families` (empty = uniform)."""
    kl_images: int = 64
    """Images of the epoch (a seeded random subset) on which the KL between the policy before and after
    the update is estimated (metrics.jsonl "kl"); 0 skips the estimate."""

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"--reward must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"--estimator must be one of {', '.join(ESTIMATORS)}, got {self.estimator!r}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"--beta must lie in [0, 1], got {self.beta:g}")
        for name in ("epochs", "rollouts", "steps", "minibatch", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if self.kl_images < 0:
            raise ValueError(f"--kl-images must be >= 0, got {self.kl_images}")
        if self.reward == "control" and self.estimator != "paper":
            raise ValueError("--reward control permutes V-D's per-box weights: it needs --estimator paper")
        if self.estimator == "loo" and self.rollouts < 2:
            raise ValueError("the leave-one-out baseline needs --rollouts >= 2")
        if self.lr <= 0 or self.grad_clip <= 0 or self.temperature <= 0:
            raise ValueError("lr, grad_clip and temperature must be > 0")
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown or not self.families:
            raise ValueError(f"unknown scenario families {unknown}; choose from {', '.join(FAMILIES)}")
        if self.families_weights and len(self.families_weights) != len(self.families):
            raise ValueError("families_weights must have one weight per family")

    @property
    def effective_beta(self) -> float:
        """beta of r = beta r_pc + (1 - beta) r_rb for this setting."""
        return {"pc": 1.0, "rb": 0.0, "control": 0.0}.get(self.reward, self.beta)

    @classmethod
    def field_docs(cls) -> dict[str, str]:
        """Each field's docstring (the string literal under it), read from this module's source: the
        help text of `rulebook train`'s flags, so a flag and its field can never disagree."""
        return _field_docs(cls)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in data.items() if k in known}
        for key in ("families", "families_weights"):
            if key in kw:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        return cls.from_dict(json.loads(Path(path).read_text()))


def _field_docs(cls: type) -> dict[str, str]:
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, following in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)):
            docs[node.target.id] = " ".join(following.value.value.split())
    return docs
