"""The Pix2Seq-style detector network: a CNN stem + transformer encoder, an autoregressive decoder.

Data flow: images (B, 3, S, S) float in [0, 1] -> `encode` -> memory (B, P, C) -> the decoder reads
token prefixes and returns logits over the tokenizer's vocabulary. `forward` is teacher-forced (all
positions at once, used by pretraining and `log_prob`); `start`/`step` decode one token at a time
with a KV cache (used by sampling). No BatchNorm and no dropout: the network computes the same
function in train and eval mode, so log-probabilities recomputed for RL match the sampled ones.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclass(frozen=True)
class DetectorConfig:
    vocab_size: int
    """Size of the token vocabulary (`Tokenizer.vocab_size`)."""
    max_len: int
    """Longest decoder input (the full sequence length, `5 * max_objects + 1`)."""
    image_size: int = 96
    """Side of the square input image in pixels; must be divisible by 8 (the stem's stride)."""
    d_model: int = 128
    """Width of every transformer layer."""
    n_heads: int = 4
    """Attention heads per layer."""
    n_encoder_layers: int = 1
    """Transformer layers over the stem's feature map."""
    n_decoder_layers: int = 2
    """Autoregressive decoder layers (the paper uses 6 with a ViT-B/16; 2 train on CPU)."""
    stem_channels: tuple[int, int] = (32, 64)
    """Channels of the first two stride-2 convolutions; the third outputs `d_model`."""
    coordinate_bins: int = 0
    """The first this many tokens are coordinate bins (`Tokenizer.n_bins`); their embeddings start as
    sinusoids of the bin, so neighbouring bins start alike (0: every embedding starts random)."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> DetectorConfig:
        return cls(**{**data, "stem_channels": tuple(data["stem_channels"])})


def sinusoids(n: int, width: int) -> torch.Tensor:
    """(n, width) Transformer sinusoids of positions 0..n-1: sin and cos at geometric frequencies."""
    position = torch.arange(n, dtype=torch.float32)[:, None]
    frequency = torch.exp(-math.log(10_000.0) * torch.arange(width // 2, dtype=torch.float32) * 2 / width)
    return torch.cat([torch.sin(position * frequency), torch.cos(position * frequency)], dim=1)


def grid_sinusoids(side: int, width: int) -> torch.Tensor:
    """(side * side, width) 2-D sinusoids of a row-major grid: half the channels the row, half the column."""
    rows = sinusoids(side, width // 2)[:, None].expand(side, side, width // 2)
    cols = sinusoids(side, width // 2)[None].expand(side, side, width // 2)
    return torch.cat([rows, cols], dim=-1).reshape(side * side, width)


def conv_block(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.GroupNorm(8, c_out), nn.GELU())


class ConvStem(nn.Module):
    """Stride-8 CNN: (B, 3, S, S) -> (B, C, S/8, S/8)."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        c1, c2 = config.stem_channels
        c3 = config.d_model
        self.layers = nn.Sequential(conv_block(3, c1, 2), conv_block(c1, c2, 2), conv_block(c2, c2, 1),
                                    conv_block(c2, c3, 2), conv_block(c3, c3, 1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.layers(images)


class Attention(nn.Module):
    """Multi-head attention; `kv` is the (keys, values) source, the queries' own input when None."""

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        self.n_heads = config.n_heads
        self.q = nn.Linear(config.d_model, config.d_model)
        self.kv = nn.Linear(config.d_model, 2 * config.d_model)
        self.out = nn.Linear(config.d_model, config.d_model)

    def split(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C = x.shape
        return x.view(B, T, self.n_heads, C // self.n_heads).transpose(1, 2)  # (B, H, T, C/H)

    def keys_values(self, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv(source).chunk(2, dim=-1)
        return self.split(k), self.split(v)

    def attend(self, x: torch.Tensor, k: torch.Tensor, v: torch.Tensor, causal: bool) -> torch.Tensor:
        B, T, C = x.shape
        y = F.scaled_dot_product_attention(self.split(self.q(x)), k, v, is_causal=causal)  # (B, H, T, C/H)
        return self.out(y.transpose(1, 2).reshape(B, T, C))


class MLP(nn.Sequential):
    def __init__(self, d: int) -> None:
        super().__init__(nn.Linear(d, 4 * d), nn.GELU(), nn.Linear(4 * d, d))


class EncoderBlock(nn.Module):
    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(config.d_model), nn.LayerNorm(config.d_model)
        self.attn, self.mlp = Attention(config), MLP(config.d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.ln1(x)
        x = x + self.attn.attend(h, *self.attn.keys_values(h), causal=False)
        return x + self.mlp(self.ln2(x))


class DecoderBlock(nn.Module):
    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        self.ln1, self.ln2, self.ln3 = (nn.LayerNorm(config.d_model) for _ in range(3))
        self.self_attn, self.cross_attn, self.mlp = Attention(config), Attention(config), MLP(config.d_model)

    def forward(self, x: torch.Tensor, cross_kv: tuple[torch.Tensor, torch.Tensor],
                past: tuple[torch.Tensor, torch.Tensor] | None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """x (B, T, C); `past` holds the self-attention keys/values of earlier positions (KV cache)."""
        h = self.ln1(x)
        k, v = self.self_attn.keys_values(h)
        if past is not None:
            assert x.shape[1] == 1, f"cached decoding takes one token at a time, got {x.shape[1]}"
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        # With a cache the new queries come after every cached key, so no mask is needed for T = 1.
        x = x + self.self_attn.attend(h, k, v, causal=past is None)
        x = x + self.cross_attn.attend(self.ln2(x), *cross_kv, causal=False)
        return x + self.mlp(self.ln3(x)), (k, v)


@dataclass(frozen=True)
class DecoderState:
    """What `step` needs to continue decoding: cross-attention keys/values and the KV cache."""

    cross_kv: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    self_kv: tuple[tuple[torch.Tensor, torch.Tensor], ...] | None
    position: int


class Pix2SeqDetector(nn.Module):
    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        assert config.image_size % 8 == 0, f"image_size {config.image_size} must be divisible by 8"
        self.config = config
        n_patches = (config.image_size // 8) ** 2
        self.stem = ConvStem(config)
        self.patch_pos = nn.Parameter(torch.zeros(1, n_patches, config.d_model))
        self.encoder = nn.ModuleList(EncoderBlock(config) for _ in range(config.n_encoder_layers))
        self.ln_memory = nn.LayerNorm(config.d_model)
        self.token_emb = nn.Embedding(config.vocab_size, config.d_model)
        self.token_pos = nn.Parameter(torch.zeros(1, config.max_len, config.d_model))
        self.decoder = nn.ModuleList(DecoderBlock(config) for _ in range(config.n_decoder_layers))
        self.ln_out = nn.LayerNorm(config.d_model)
        self.head = nn.Linear(config.d_model, config.vocab_size)
        nn.init.normal_(self.token_pos, std=0.02)
        # Sinusoidal starts, still learned: feature positions and coordinate bins begin on one smooth
        # scale, so the decoder can read an object's position off cross-attention from the first steps.
        # Measured (benchmarks/ablate_detector.py): 2,500 steps reach eval-map AP50 0.41 this way, 0.10
        # from random starts (both at lr 1e-3).
        with torch.no_grad():
            self.patch_pos.copy_(0.5 * grid_sinusoids(config.image_size // 8, config.d_model)[None])
            bins = config.coordinate_bins
            if bins:
                self.token_emb.weight[:bins] = 0.5 * sinusoids(bins, config.d_model)

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        S = self.config.image_size
        assert images.shape[1:] == (3, S, S), f"expected (B, 3, {S}, {S}) images, got {tuple(images.shape)}"
        x = self.stem(images).flatten(2).transpose(1, 2) + self.patch_pos  # (B, P, C)
        for block in self.encoder:
            x = block(x)
        return self.ln_memory(x)

    def cross_kv(self, memory: torch.Tensor) -> tuple[tuple[torch.Tensor, torch.Tensor], ...]:
        return tuple(block.cross_attn.keys_values(memory) for block in self.decoder)

    def decode(self, tokens: torch.Tensor, state: DecoderState) -> tuple[torch.Tensor, DecoderState]:
        """tokens (B, T) starting at `state.position` -> logits (B, T, V) and the advanced state."""
        B, T = tokens.shape
        end = state.position + T
        assert end <= self.config.max_len, f"sequence of {end} tokens exceeds max_len {self.config.max_len}"
        x = self.token_emb(tokens) + self.token_pos[:, state.position:end]  # (B, T, C)
        new_kv = []
        for i, block in enumerate(self.decoder):
            x, kv = block(x, state.cross_kv[i], None if state.self_kv is None else state.self_kv[i])
            new_kv.append(kv)
        logits = self.head(self.ln_out(x))  # (B, T, V)
        return logits, DecoderState(state.cross_kv, tuple(new_kv), end)

    def start(self, images: torch.Tensor) -> DecoderState:
        """Encode images once; the returned state decodes from position 0 with `decode`."""
        return DecoderState(self.cross_kv(self.encode(images)), None, 0)

    def forward(self, images: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """Teacher forcing: images (B, 3, S, S), decoder inputs (B, T) -> logits (B, T, V)."""
        logits, _ = self.decode(tokens, self.start(images))
        return logits
