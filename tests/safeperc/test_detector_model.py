"""Model: KV-cached incremental decoding computes the same logits as teacher forcing."""

import torch

from safeperc.detector.model import DecoderState, DetectorConfig, Pix2SeqDetector


def test_kv_cache_matches_full_forward():
    torch.manual_seed(0)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=40, max_len=16, image_size=32, d_model=64)).eval()
    images, tokens = torch.rand(3, 3, 32, 32), torch.randint(0, 40, (3, 16))
    full = model(images, tokens)  # (B, T, V)
    state = model.start(images)
    steps = []
    for t in range(16):
        logits, state = model.decode(tokens[:, t:t + 1], state)
        steps.append(logits)
    assert isinstance(state, DecoderState) and state.position == 16
    assert torch.allclose(torch.cat(steps, dim=1), full, atol=1e-5)


def test_same_function_in_train_and_eval_mode():
    """No BatchNorm or dropout: RL recomputes log-probs in train mode and must get the sampled ones."""
    torch.manual_seed(0)
    model = Pix2SeqDetector(DetectorConfig(vocab_size=40, max_len=16, image_size=32, d_model=64))
    images, tokens = torch.rand(2, 3, 32, 32), torch.randint(0, 40, (2, 16))
    assert torch.equal(model.train()(images, tokens), model.eval()(images, tokens))
