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


def test_coordinate_bins_start_as_sinusoids():
    """Neighbouring bins start alike and far ones differ: the decoder's coordinates begin on one scale."""
    torch.manual_seed(0)
    config = DetectorConfig(vocab_size=40, max_len=16, image_size=32, d_model=64, coordinate_bins=32)
    emb = Pix2SeqDetector(config).token_emb.weight.detach()
    cos = torch.nn.functional.cosine_similarity
    near = cos(emb[:31], emb[1:32], dim=1)
    far = cos(emb[:16], emb[16:32], dim=1)
    assert near.min() > 0.8 and far.max() < near.min()
    # the tokens after the bins (classes, specials) keep their random start: no order among them
    random_start = Pix2SeqDetector(DetectorConfig(vocab_size=40, max_len=16, image_size=32, d_model=64))
    assert cos(random_start.token_emb.weight[:31], random_start.token_emb.weight[1:32], dim=1).mean() < 0.3


def test_feature_positions_start_as_a_2d_grid():
    from safeperc.detector.model import grid_sinusoids

    grid = grid_sinusoids(4, 32)
    assert grid.shape == (16, 32)
    # row-major: cells 0 and 1 share a row (first half equal), cells 0 and 4 share a column (second half)
    assert torch.equal(grid[0, :16], grid[1, :16]) and torch.equal(grid[0, 16:], grid[4, 16:])
    assert not torch.equal(grid[0], grid[1]) and not torch.equal(grid[0], grid[4])
    model = Pix2SeqDetector(DetectorConfig(vocab_size=40, max_len=16, image_size=32, d_model=32))
    assert torch.equal(model.patch_pos.detach()[0], 0.5 * grid)
