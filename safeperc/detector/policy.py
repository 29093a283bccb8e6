"""The detector as a stochastic policy: constrained sampling, log-probabilities, greedy decoding.

Data flow: camera images -> `DetectorPolicy.sample` / `greedy` -> `TokenSamples` (tokens, per-token
log-probabilities, mask, class scores) -> `detections` -> boxes, classes, scores for evaluation and
3D fusion. RL fine-tuning calls `sample` on rollout images and later `log_prob` on the same tokens to
get differentiable log-probabilities. Both read one grammar, `DecodingRules` (`allowed` for whole
sequences, `blocked_at` for one position while decoding; tested to be each other's negation), so they
apply exactly the same masks: coordinates where coordinates go (with x_max >= x_min and
y_max >= y_min), a class at every fifth position, EOS only between objects, PAD after EOS.

The detection score of a box is the probability of its class token among the class-slot tokens
(the world's classes and NOISE) at temperature 1 — Pix2Seq's score: mass the model gives to "noise"
lowers it even when decoding is not allowed to emit NOISE.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from safeperc.detector.augment import sequence_length
from safeperc.detector.model import Pix2SeqDetector
from safeperc.detector.tokenizer import CLASS_SLOT, TOKENS_PER_OBJECT, Tokenizer


class GrammarTables(NamedTuple):
    """The slot grammar of one (allow_noise, device), as tensors built once (`DecodingRules._tables`)."""

    allowed: torch.Tensor
    """(L + 1, V) tokens allowed at each position by the slot grammar alone."""
    pad_only: torch.Tensor
    """(V,) the row of a finished sequence: PAD only."""
    blocked: torch.Tensor
    """~allowed, for decoding's per-position masks (`blocked_at`)."""
    not_pad: torch.Tensor
    """~pad_only."""
    vocab: torch.Tensor
    """(V,) the token indices, for the x_max >= x_min and y_max >= y_min rule."""


@dataclass(frozen=True)
class DecodingRules:
    """The grammar of a well-formed output sequence, as token masks."""

    tokenizer: Tokenizer
    max_objects: int
    """Most objects in one sequence; EOS is forced after this many."""
    allow_noise: bool = False
    """Whether the class slot may emit NOISE ("no object"); off for evaluation, as in Pix2Seq."""
    _tables_by_key: dict[tuple[bool, str], GrammarTables] = field(
        default_factory=dict, init=False, repr=False, compare=False)
    """The grammar tables this instance built, per (allow_noise, device) (`_tables`); not part of its value."""

    @property
    def length(self) -> int:
        return sequence_length(self.max_objects)

    def allowed(self, prev: torch.Tensor, position: torch.Tensor, finished: torch.Tensor,
                allow_noise: bool | None = None) -> torch.Tensor:
        """Which tokens may come next: prev, position, finished of any shape S -> (*S, V) bool.

        prev: the previous token; position: index of the token being chosen (0 = first after BOS);
        finished: whether EOS (or PAD) already occurred before `position`.
        """
        allow_noise = self.allow_noise if allow_noise is None else allow_noise
        tables = self._tables(allow_noise, prev.device)
        mask = tables.allowed[position]  # (*S, V): what each slot allows, before the x_max >= x_min rule
        slot = (position % TOKENS_PER_OBJECT).unsqueeze(-1)
        # x_max, y_max (slots 1 and 3) may not fall below the x_min, y_min just emitted
        mask = mask & (((slot != 1) & (slot != 3)) | (tables.vocab >= prev.unsqueeze(-1)))
        return torch.where(finished.unsqueeze(-1), tables.pad_only, mask)

    def blocked_at(self, prev: torch.Tensor, position: int, finished: torch.Tensor,
                   allow_noise: bool | None = None) -> torch.Tensor:
        """`~allowed` for a batch at one position: prev, finished (B,) -> (B, V) bool, True where a token
        may not come next. The same masks as `allowed` with fewer tensor operations (decoding calls it
        once per token: the position is one Python int, so the slot rules are chosen here, not per row)."""
        allow_noise = self.allow_noise if allow_noise is None else allow_noise
        tables = self._tables(allow_noise, prev.device)
        blocked = tables.blocked[position]  # (V,)
        if position % TOKENS_PER_OBJECT in (1, 3):  # x_max, y_max may not fall below the x_min, y_min just emitted
            blocked = blocked | (tables.vocab < prev.unsqueeze(-1))
        else:
            blocked = blocked.expand(prev.shape[0], -1)
        return torch.where(finished.unsqueeze(-1), tables.not_pad, blocked)

    def _tables(self, allow_noise: bool, device: torch.device) -> GrammarTables:
        """The slot grammar's tables (`GrammarTables`).

        Built once per (allow_noise, device): decoding reads them once per token, and rebuilding the
        grammar every time cost a seventh of the sampling time."""
        key = (allow_noise, str(device))
        cache = self._tables_by_key
        if key not in cache:
            tok = self.tokenizer
            v = torch.arange(tok.vocab_size, device=device)
            is_class = (v >= tok.class_offset) & (v < tok.noise)
            if allow_noise:
                is_class = is_class | (v == tok.noise)
            rows = []
            for position in range(self.length + 1):
                if position >= TOKENS_PER_OBJECT * self.max_objects:
                    rows.append(v == tok.eos)
                elif position % TOKENS_PER_OBJECT == CLASS_SLOT:
                    rows.append(is_class)
                else:
                    rows.append((v < tok.n_bins) | ((position % TOKENS_PER_OBJECT == 0) & (v == tok.eos)))
            allowed, pad_only = torch.stack(rows), v == tok.pad
            cache[key] = GrammarTables(allowed, pad_only, ~allowed, ~pad_only, v)
        return cache[key]

    def masks_for(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Masks of a whole (B, L) sequence -> (allowed (B, L, V), finished (B, L))."""
        tok = self.tokenizer
        B, L = tokens.shape
        prev = torch.cat([torch.full((B, 1), tok.bos, dtype=tokens.dtype, device=tokens.device),
                          tokens[:, :-1]], dim=1)
        stop = (prev == tok.eos) | (prev == tok.pad)
        finished = stop.cumsum(dim=1) > 0
        position = torch.arange(L, device=tokens.device).expand(B, L)
        return self.allowed(prev, position, finished), finished


@dataclass(frozen=True)
class TokenSamples:
    """A batch of decoded sequences, padded to the full length L."""

    tokens: torch.Tensor
    """(B, L) int64; PAD after EOS."""
    log_probs: torch.Tensor
    """(B, L) float; log-prob of each token under the masked, temperature-scaled softmax; 0 after EOS."""
    mask: torch.Tensor
    """(B, L) bool; True at generated tokens up to and including EOS."""
    scores: torch.Tensor
    """(B, L) float; at class positions the box's detection score (see module docstring), else 0."""

    @property
    def lengths(self) -> torch.Tensor:
        return self.mask.sum(dim=1)


@dataclass(frozen=True)
class Detections:
    """One image's decoded boxes (NOISE objects dropped), in the order they were emitted."""

    boxes: np.ndarray
    """(K, 4) float32 `[x_min, x_max, y_min, y_max]` in pixels."""
    classes: np.ndarray
    """(K,) int64 indices into the tokenizer's classes."""
    scores: np.ndarray
    """(K,) float32 class-token probabilities."""
    token_start: np.ndarray
    """(K,) int64 position of each box's first token in the sequence (its five tokens follow)."""


def sample_categorical(probs: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """One index per row of `probs` (B, V), drawn with probability proportional to the row.

    `torch.multinomial(probs, 1, generator=generator)` without its argument checks (a max, a min, a row
    sum and two host syncs per call, which cost a decoding step ~50 us): the same algorithm on the same
    draws, so the same indices and the same generator state (argmax of probs / q, q ~ Exp(1) drawn with
    `exponential_`; tests/safeperc/test_detector_policy.py compares both). The rows come from a masked
    softmax, so they are finite, non-negative and sum to 1, which is what the checks test."""
    q = torch.empty_like(probs).exponential_(1, generator=generator)
    return (probs / q).argmax(dim=-1)


def to_model_input(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Camera images uint8 (B, H, W, 3) (numpy or torch) -> float (B, 3, H, W) in [0, 1]."""
    x = torch.as_tensor(np.ascontiguousarray(images) if isinstance(images, np.ndarray) else images)
    assert x.ndim == 4 and x.shape[-1] == 3, f"expected (B, H, W, 3) images, got {tuple(x.shape)}"
    return x.permute(0, 3, 1, 2).float().div(255.0)


class DetectorPolicy:
    """A `Pix2SeqDetector` with its tokenizer and decoding rules: the perception policy pi_theta."""

    def __init__(self, model: Pix2SeqDetector, rules: DecodingRules) -> None:
        assert rules.length <= model.config.max_len, "decoding rules are longer than the model's max_len"
        assert rules.tokenizer.vocab_size == model.config.vocab_size, "tokenizer and model disagree on V"
        self.model = model
        self.rules = rules

    @property
    def tokenizer(self) -> Tokenizer:
        return self.rules.tokenizer

    def _class_scores(self, logits: torch.Tensor, prev: torch.Tensor, position: int,
                      finished: torch.Tensor, chosen: torch.Tensor) -> torch.Tensor:
        """(B,) detection scores at a class position: the chosen class token's probability among the
        class-slot tokens, NOISE included, at temperature 1 (0 where the sequence ended or chose EOS)."""
        class_slot = self.rules.blocked_at(prev, position, finished, allow_noise=True)
        probs = F.softmax(logits.masked_fill(class_slot, float("-inf")), dim=-1)
        score = probs.gather(-1, chosen.unsqueeze(-1)).squeeze(-1)
        is_class = ~finished & (chosen != self.tokenizer.eos)
        return torch.where(is_class, score, torch.zeros_like(score))

    def sample(self, images: np.ndarray | torch.Tensor, temperature: float = 1.0,
               generator: torch.Generator | None = None) -> TokenSamples:
        """Decode a batch with a KV cache; temperature 0 means greedy (argmax, log-probs at T = 1)."""
        if temperature < 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        # Inference mode, not only no_grad: no version counters or view tracking on the ~70 small tensor
        # operations of every decoding step (sampling ~10 % faster, the same values). Its tensors may not
        # enter autograd later (RL feeds the tokens to `log_prob`), so the results leave as copies.
        with torch.inference_mode():
            samples = self._decode(images, temperature, generator)
        return TokenSamples(samples.tokens.clone(), samples.log_probs.clone(), samples.mask.clone(),
                            samples.scores.clone())

    def _decode(self, images: np.ndarray | torch.Tensor, temperature: float,
                generator: torch.Generator | None) -> TokenSamples:
        x = to_model_input(images)
        B, L, tok = x.shape[0], self.rules.length, self.tokenizer
        state = self.model.start(x)
        prev = torch.full((B,), tok.bos, dtype=torch.long)
        finished = torch.zeros(B, dtype=torch.bool)
        tokens = torch.full((B, L), tok.pad, dtype=torch.long)
        log_probs, scores = torch.zeros(B, L), torch.zeros(B, L)
        for t in range(L):
            if bool(finished.all()):
                break  # every sequence ended: the rest is PAD with log-prob 0
            logits, state = self.model.decode(prev.unsqueeze(1), state)
            logits = logits[:, 0]  # (B, V)
            blocked = self.rules.blocked_at(prev, t, finished)
            # x / 1 is x in IEEE arithmetic: T = 1 (the rollouts' temperature) skips the division
            scaled = logits / temperature if temperature not in (0.0, 1.0) else logits
            logp = F.log_softmax(scaled.masked_fill(blocked, float("-inf")), dim=-1)  # (B, V)
            if temperature > 0:
                chosen = sample_categorical(logp.exp(), generator)
            else:
                chosen = logp.argmax(dim=-1)
            log_probs[:, t] = logp.gather(1, chosen.unsqueeze(1)).squeeze(1)
            if t % TOKENS_PER_OBJECT == CLASS_SLOT:  # scores are 0 elsewhere: skip the second softmax
                scores[:, t] = self._class_scores(logits, prev, t, finished, chosen)
            tokens[:, t] = chosen
            finished = finished | (chosen == tok.eos) | (chosen == tok.pad)
            prev = chosen
        mask = ~self.rules.masks_for(tokens)[1] & (tokens != tok.pad)
        return TokenSamples(tokens, log_probs * mask, mask, scores)

    def greedy(self, images: np.ndarray | torch.Tensor) -> TokenSamples:
        return self.sample(images, temperature=0.0)

    def log_prob(self, images: np.ndarray | torch.Tensor, tokens: torch.Tensor,
                 temperature: float = 1.0) -> torch.Tensor:
        """Differentiable per-token log-probs (B, L) of `tokens` under the same masks as `sample`."""
        if temperature <= 0:
            raise ValueError(f"log_prob needs temperature > 0, got {temperature}")
        tok = self.tokenizer
        B, L = tokens.shape
        assert self.rules.length == L, f"expected sequences of {self.rules.length} tokens, got {L}"
        inputs = torch.cat([torch.full((B, 1), tok.bos, dtype=torch.long), tokens[:, :-1]], dim=1)
        logits = self.model(to_model_input(images), inputs)  # (B, L, V)
        allowed, finished = self.rules.masks_for(tokens)
        if not bool(allowed.gather(-1, tokens.unsqueeze(-1)).all()):
            raise ValueError("tokens contain a token the decoding rules do not allow")
        logp = F.log_softmax((logits / temperature).masked_fill(~allowed, float("-inf")), dim=-1)
        chosen = logp.gather(-1, tokens.unsqueeze(-1)).squeeze(-1)  # (B, L)
        generated = ~finished & (tokens != tok.pad)
        return torch.where(generated, chosen, torch.zeros_like(chosen))

    def detections(self, samples: TokenSamples) -> list[Detections]:
        """Token sequences -> boxes, classes and scores per image."""
        out = []
        for tokens, scores in zip(samples.tokens.numpy(), samples.scores.numpy()):
            boxes, classes, starts = self.tokenizer.decode(tokens)
            out.append(Detections(boxes, classes, scores[starts + CLASS_SLOT].astype(np.float32), starts))
        return out

    def detect(self, images: np.ndarray | torch.Tensor) -> list[Detections]:
        """Greedy decoding -> detections: what evaluation and the controller consume."""
        return self.detections(self.greedy(images))
