"""Policy: constrained decoding is always well formed; sample and log_prob agree to 1e-5."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from safeperc.detector.model import DetectorConfig, Pix2SeqDetector
from safeperc.detector.policy import DecodingRules, DetectorPolicy
from safeperc.detector.tokenizer import Tokenizer
from tests.profiles import examples

TOK = Tokenizer(("car", "van", "pedestrian"), image_size=32, n_bins=32)


def make_policy(seed: int, max_objects: int = 4, bias_scale: float = 0.0, allow_noise: bool = False):
    """A random tiny detector; a large random output bias makes it push for arbitrary tokens."""
    torch.manual_seed(seed)
    rules = DecodingRules(TOK, max_objects, allow_noise)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=TOK.vocab_size, max_len=rules.length, image_size=32,
                                           d_model=32, n_heads=2))
    with torch.no_grad():
        model.head.bias.normal_(0.0, bias_scale)
    return DetectorPolicy(model.eval(), rules)


def images(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, 32, 32, 3), dtype=np.uint8)


def assert_well_formed(tokens: np.ndarray, max_objects: int, allow_noise: bool) -> None:
    stops = np.flatnonzero(tokens == TOK.eos)
    assert len(stops) == 1, f"exactly one EOS expected: {tokens}"
    end = stops[0]
    assert end % 5 == 0 and end <= 5 * max_objects, f"EOS inside an object: {tokens}"
    assert np.all(tokens[end + 1:] == TOK.pad)
    objects = tokens[:end].reshape(-1, 5)
    assert np.all(objects[:, :4] < TOK.n_bins)
    assert np.all(objects[:, 1] >= objects[:, 0]) and np.all(objects[:, 3] >= objects[:, 2])
    top = TOK.noise if allow_noise else TOK.noise - 1
    assert np.all((objects[:, 4] >= TOK.class_offset) & (objects[:, 4] <= top))


@settings(max_examples=examples(0.25), deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.5, 1.0, 2.0]), st.sampled_from([0.0, 8.0]),
       st.booleans())
def test_sampling_never_emits_an_ill_formed_sequence(seed, temperature, bias_scale, allow_noise):
    """Whatever the network prefers, every sampled sequence follows the grammar of objects."""
    policy = make_policy(seed % 7, bias_scale=bias_scale, allow_noise=allow_noise)
    out = policy.sample(images(seed, 3), temperature, torch.Generator().manual_seed(seed))
    for row, mask in zip(out.tokens.numpy(), out.mask.numpy()):
        assert_well_formed(row, 4, allow_noise)
        assert mask.sum() == np.flatnonzero(row == TOK.eos)[0] + 1
    assert np.all(out.log_probs.numpy() <= 1e-6)
    assert np.all((out.scores.numpy() >= 0) & (out.scores.numpy() <= 1))


@pytest.mark.parametrize("temperature", [1.0, 0.7, 0.0])
def test_log_prob_recomputes_the_sampled_log_probs(temperature):
    policy = make_policy(1, bias_scale=1.0)
    batch = images(3, 5)
    out = policy.sample(batch, temperature, torch.Generator().manual_seed(0))
    again = policy.log_prob(batch, out.tokens, temperature if temperature > 0 else 1.0)
    assert again.requires_grad
    assert torch.allclose(again, out.log_probs, atol=1e-5)
    assert torch.all(again[~out.mask] == 0)


def test_log_prob_refuses_tokens_the_rules_forbid():
    policy = make_policy(2)
    tokens = torch.full((1, policy.rules.length), TOK.pad)
    tokens[0, 0] = TOK.class_offset  # a class where x_min belongs
    with pytest.raises(ValueError, match="do not allow"):
        policy.log_prob(images(0, 1), tokens)


def test_batched_greedy_equals_one_image_at_a_time():
    policy = make_policy(4, bias_scale=1.0)
    batch = images(5, 4)
    together = policy.greedy(batch).tokens
    alone = torch.cat([policy.greedy(batch[i:i + 1]).tokens for i in range(4)])
    assert torch.equal(together, alone)


def test_detections_carry_class_token_scores():
    policy = make_policy(6, bias_scale=1.0)
    out = policy.sample(images(7, 2), 1.0, torch.Generator().manual_seed(1))
    for i, det in enumerate(policy.detections(out)):
        assert np.allclose(det.scores, out.scores[i, det.token_start + 4].numpy())
        assert det.boxes.shape == (len(det.classes), 4)


def test_grammar_tables_are_the_instances_own_and_not_part_of_its_value():
    """The tables are built once per (allow_noise, device) and held by the instance that built them
    (a declared field, not a memo slipped into __dict__); two equal rules stay equal and hash alike
    whatever either has built, and a copy made with replace() starts with no tables of its own."""
    import dataclasses

    a, b = DecodingRules(TOK, 3), DecodingRules(TOK, 3)
    prev, pos, done = torch.zeros(2, dtype=torch.long), torch.tensor([0, 4]), torch.zeros(2, dtype=torch.bool)
    first = a.allowed(prev, pos, done)
    tables = a._tables(False, prev.device)
    assert a._tables(False, prev.device)[0] is tables[0]  # built once
    assert set(a._tables_by_key) == {(False, "cpu")} and not b._tables_by_key
    assert a == b and hash(a) == hash(b) and "_tables" not in repr(a)
    a.allowed(prev, pos, done, allow_noise=True)
    assert set(a._tables_by_key) == {(False, "cpu"), (True, "cpu")}
    c = dataclasses.replace(a, allow_noise=True)
    assert not c._tables_by_key and torch.equal(b.allowed(prev, pos, done), first)


@settings(max_examples=examples(0.25), deadline=None)
@given(st.integers(0, 10_000), st.booleans(), st.sampled_from([None, False, True]))
def test_blocked_at_is_the_negation_of_allowed_at_every_position(seed, allow_noise, noise_override):
    """Decoding reads `blocked_at` (one position, a Python int); log_prob reads `allowed` (any
    positions): the two must be one grammar, at every position, after any token, finished or not."""
    rules = DecodingRules(TOK, 4, allow_noise)
    g = torch.Generator().manual_seed(seed)
    B = 1 + seed % 6
    for position in range(rules.length):
        prev = torch.randint(0, TOK.vocab_size, (B,), generator=g)
        finished = torch.rand(B, generator=g) < 0.3
        expected = ~rules.allowed(prev, torch.full((B,), position), finished, allow_noise=noise_override)
        assert torch.equal(rules.blocked_at(prev, position, finished, allow_noise=noise_override), expected)


@pytest.mark.parametrize("seed", range(40))
def test_sample_categorical_draws_what_torch_multinomial_draws(seed):
    """The sampler without multinomial's checks is multinomial's algorithm on the same draws: the same
    indices and the same generator state afterwards (so a rollout's later draws do not shift)."""
    from safeperc.detector.policy import sample_categorical

    g = torch.Generator().manual_seed(seed)
    B, V = 1 + seed % 7, 5 + 37 * seed % 200
    allowed = torch.rand(B, V, generator=g) < 0.5
    allowed[:, seed % V] = True
    logits = torch.randn(B, V, generator=g) * (1 + seed % 4)
    probs = torch.log_softmax(logits.masked_fill(~allowed, float("-inf")), dim=-1).exp()
    g_torch, g_ours = torch.Generator().manual_seed(seed + 1), torch.Generator().manual_seed(seed + 1)
    for _ in range(3):  # consecutive draws from one generator, as in decoding
        expected = torch.multinomial(probs, 1, generator=g_torch).squeeze(1)
        assert torch.equal(sample_categorical(probs, g_ours), expected)
    assert torch.equal(g_ours.get_state(), g_torch.get_state())


def test_samples_are_ordinary_tensors_that_autograd_and_callers_may_use():
    """Sampling runs in inference mode; what it returns must not be inference tensors: RL feeds the
    tokens to `log_prob` under autograd and callers may write into them."""
    policy = make_policy(3)
    imgs = images(5, 2)
    out = policy.sample(imgs, 1.0, torch.Generator().manual_seed(0))
    assert not any(t.is_inference() for t in (out.tokens, out.log_probs, out.mask, out.scores))
    policy.model.train()
    logp = policy.log_prob(imgs, out.tokens)
    logp.sum().backward()
    assert policy.model.head.weight.grad is not None and policy.model.head.weight.grad.abs().sum() > 0
    assert torch.allclose(logp.detach(), out.log_probs, atol=1e-5)
    out.tokens[0, 0] = TOK.eos  # writable
