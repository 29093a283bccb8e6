"""Rewards of section V-D and of REINFORCE: per-token targets and weights for the policy-gradient loss.

Data flow: per step, the sampled tokens, the decoded boxes, the frame's ground truth and the step's
`BoxBlame` (attribution.py) -> `corrected_sequence` -> (target tokens, perception weights, rulebook
weights) per image -> `mix_weights` (r = beta r_pc + (1 - beta) r_rb, after normalising each part over
the epoch) -> train.py's loss  -(1/N) sum_i sum_j w_ij log pi(target_ij | image_i).

The paper's design (V-D), as implemented by `corrected_sequence`:
* the *corrected sequence* lists the frame's visible ground-truth objects nearest-first (the
  pretraining order), each as the sampled five tokens of the box that matched it (a correct detection
  is kept) or else as the ground-truth tokens (a wrong detection is replaced by ground truth), then EOS;
  false positives are left out (the ground truth there is "no object"), at most `max_objects` objects;
* perception reward r_pc = w_percp on every token of the corrected sequence (kept or replaced: "assign
  the same reward"), EOS included (stopping is what removes false positives);
* rulebook reward r_rb: a missed object's five tokens carry the violation attributed to it (the
  sampled tokens when a box below the score threshold found it: raising their probability raises
  the box's score; else the ground-truth tokens); a false
  positive that was the m-th sampled object charges its violation to what replaces it, the m-th
  object of the corrected sequence (or its EOS when there is none); correct boxes carry 0.
So with beta = 0 only wrong boxes that triggered a violation carry weight: rb's targets are sparse.

The control arm (`permute_box_weights`): the epoch's per-box rulebook weights shuffled by a seeded
permutation — each object slot's weight to a random object slot of the epoch's corrected sequences,
each EOS weight (a phantom's charge) to a random EOS. The update keeps rb's number of weighted boxes,
their sizes and the total weight on tokens (so the same step size), and loses which box earned which
charge: what rb gains over it is the reward's information.

REINFORCE with a leave-one-out baseline (`loo_advantages`, Pinto et al. 2023): the sampled tokens are
the targets; each step's weight is its return-to-go minus the mean return-to-go of the other rollouts
of the same start state at the same step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeperc.detector.tokenizer import TOKENS_PER_OBJECT, Tokenizer
from safeperc.rl.attribution import BoxBlame


@dataclass(frozen=True)
class TokenTargets:
    """One image's training target (L tokens)."""

    tokens: np.ndarray  # (L,) int64 target sequence (PAD after EOS)
    w_pc: np.ndarray  # (L,) perception weight per token
    w_rb: np.ndarray  # (L,) rulebook weight per token


def corrected_sequence(tokenizer: Tokenizer, max_objects: int, length: int, sampled: np.ndarray,
                       token_start: np.ndarray, gt_boxes: np.ndarray, gt_classes: np.ndarray, blame: BoxBlame,
                       w_percp: float) -> TokenTargets:
    """The V-D target of one image (module docstring). `sampled` (L,) are the policy's tokens,
    `token_start` (P,) each decoded box's first token, `gt_*` the visible objects nearest-first."""
    gt_of_pred = {int(g): int(p) for p, g in enumerate(blame.match) if g >= 0}
    chunks: list[np.ndarray] = []
    w_rb_obj: list[float] = []
    for g in range(min(len(gt_classes), max_objects)):
        if g in gt_of_pred:
            s = int(token_start[gt_of_pred[g]])
            chunks.append(np.asarray(sampled[s:s + TOKENS_PER_OBJECT], dtype=np.int64))
            # 0 for a correct detection; a box that found the object below the score threshold is a
            # miss for the controller (attribution.py) and carries its charge on its own tokens
            w_rb_obj.append(float(blame.missed_rb[g].sum()))
        else:
            chunks.append(tokenizer.encode(gt_boxes[g:g + 1], gt_classes[g:g + 1]))
            w_rb_obj.append(float(blame.missed_rb[g].sum()))
    n_obj = len(chunks)
    w_eos_rb = 0.0
    for p in np.flatnonzero(blame.match < 0):
        charge = float(blame.pred_rb[p].sum())
        m = int(token_start[p]) // TOKENS_PER_OBJECT  # its position among the sampled objects
        if m < n_obj:
            w_rb_obj[m] += charge
        else:
            w_eos_rb += charge
    tokens = np.full(length, tokenizer.pad, dtype=np.int64)
    w_pc = np.zeros(length)
    w_rb = np.zeros(length)
    end = n_obj * TOKENS_PER_OBJECT
    assert end < length, f"{n_obj} objects and EOS do not fit in {length} tokens"
    if n_obj:
        tokens[:end] = np.concatenate(chunks)
        w_rb[:end] = np.repeat(w_rb_obj, TOKENS_PER_OBJECT)
    tokens[end] = tokenizer.eos
    w_pc[:end + 1] = w_percp
    w_rb[end] = w_eos_rb
    return TokenTargets(tokens, w_pc, w_rb)


def mix_weights(w_pc: np.ndarray, w_rb: np.ndarray, beta: float, normalize: bool) -> tuple[np.ndarray, np.ndarray]:
    """r = beta r_pc + (1 - beta) r_rb, each part optionally scaled to sum to 1 over the epoch.

    Returns the two scaled parts (their sum is the per-token weight of the loss); a part that is all
    zero stays zero (an epoch without any triggered violation gives rb nothing to learn from).
    """
    def scale(w: np.ndarray) -> np.ndarray:
        total = float(np.abs(w).sum())
        return w / total if normalize and total > 0 else w

    return beta * scale(w_pc), (1.0 - beta) * scale(w_rb)


def box_slots(tokens: np.ndarray, eos: int) -> list[int]:
    """First token of every box slot of one corrected sequence (L,): each object's five tokens, then its EOS."""
    end = int(np.flatnonzero(np.asarray(tokens) == eos)[0])
    assert end % TOKENS_PER_OBJECT == 0, f"EOS at {end} is not at an object boundary"
    return list(range(0, end + 1, TOKENS_PER_OBJECT))


def permute_box_weights(w_rb: np.ndarray, tokens: np.ndarray, eos: int, rng: np.random.Generator) -> np.ndarray:
    """The control arm's weights (module docstring): (B, L) rulebook weights of B corrected sequences
    -> the same per-slot weights in a random order over every slot of the B sequences.

    A slot's weight is constant over its tokens (five for an object, one for EOS): it moves whole."""
    slots = [(i, s) for i in range(len(tokens)) for s in box_slots(tokens[i], eos)]
    out = np.zeros_like(w_rb, dtype=np.float64)
    for is_eos in (False, True):  # objects among objects, EOS among EOS: the tokens' total weight is kept
        kind = [(i, s) for i, s in slots if (tokens[i, s] == eos) == is_eos]
        values = np.array([w_rb[i, s] for i, s in kind], dtype=np.float64)
        width = 1 if is_eos else TOKENS_PER_OBJECT
        for (i, s), v in zip(kind, values[rng.permutation(len(values))]):
            out[i, s:s + width] = v
    return out


def perception_step_reward(blame: BoxBlame, w_percp: float) -> float:
    """REINFORCE's per-step perception reward: w_percp x (matched boxes) / max(1, predicted, visible)."""
    n_pred, n_gt = len(blame.match), len(blame.missed)
    return w_percp * float((blame.match >= 0).sum()) / max(1, n_pred, n_gt)


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """(R, T) per-step rewards -> (R, T) undiscounted sums over s = t..T."""
    return np.flip(np.cumsum(np.flip(rewards, axis=1), axis=1), axis=1).copy()


def loo_advantages(returns: np.ndarray) -> np.ndarray:
    """(R, T) returns of R rollouts from one start state -> returns minus the leave-one-out mean.

    A_r = G_r - (1 / (R - 1)) sum_{r' != r} G_r'  (Pinto et al.: the other samples are the baseline).
    """
    R = returns.shape[0]
    if R < 2:
        raise ValueError("a leave-one-out baseline needs at least 2 rollouts")
    total = returns.sum(axis=0, keepdims=True)
    return returns - (total - returns) / (R - 1)
