"""Small building blocks of the two denoisers: embeddings, FiLM residual blocks, a temporal U-Net.

Both DiZCo models denoise a length-H sequence (H = 32): the world model a sequence of embedded
frames, the proposer a sequence of one-hot actions. A 1D U-Net over time (as in Diffuser and
Diffusion Policy) is the cheapest denoiser that sees the whole horizon: on one core of a 2-core
CPU the default ~1.7M parameter world model runs in ~7 ms at batch 10 and ~15-19 ms at batch
30 (3 guidance variants of 10 futures), which is what a 4-step sampler inside a real-time
planner can afford. Everything the sample does not depend on (noise level, state,
partner, reward-to-go) enters through one conditioning vector that FiLM-modulates every block.

Shape glossary (B = batch, L = sequence length, C = channels, D = ``cond_dim``):

- sequences      (B, L, C)   token-major at the U-Net's boundary, (B, C, L) inside (``nn.Conv1d``);
                             L divisible by 2**(levels - 1)
- conditioning   (B, D)      one vector per sample, shared by all time steps
- state planes   (B, W, Hg, 26) channel-last, the lossless encoding (see ``dizco_envs``)
"""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np
import torch
from torch import Tensor, nn


def as_tensor(a, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Numpy arrays, lists or tensors -> a tensor of ``dtype`` on ``device`` (no copy when it fits)."""
    if isinstance(a, np.ndarray):
        a = torch.from_numpy(a)
    return torch.as_tensor(a, dtype=dtype, device=device)


class FourierFeatures(nn.Module):
    """Scalar (B,) -> (B, dim) random Fourier features [cos, sin](2 pi f x).

    Used for the EDM noise level c_noise = ln(sigma) / 4 and for the scaled reward-to-go.
    The frequencies are a fixed buffer (saved with the weights), drawn from a seeded generator
    so that two freshly built models agree.
    """

    def __init__(self, dim: int, std: float = 1.0, seed: int = 0):
        super().__init__()
        if dim % 2:
            raise ValueError(f"FourierFeatures needs an even dim, got {dim}")
        g = torch.Generator().manual_seed(seed)
        self.register_buffer("freqs", torch.randn(dim // 2, generator=g) * std)

    def forward(self, x: Tensor) -> Tensor:
        angles = 2 * math.pi * x.float()[:, None] * self.freqs[None]
        return torch.cat([angles.cos(), angles.sin()], dim=-1)


class NoiseEmbedding(nn.Module):
    """EDM c_noise (B,) -> (B, dim): Fourier features then a 2-layer MLP (as in DIAMOND / EDM)."""

    def __init__(self, dim: int):
        super().__init__()
        self.net = nn.Sequential(FourierFeatures(dim), nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, c_noise: Tensor) -> Tensor:
        return self.net(c_noise)


class Normalizer(nn.Module):
    """Per-channel affine map of the 26 lossless channels to [-1, 1], fitted on training data.

    The planes are small integers (0-3 counts, cook time up to 20); diffusion wants values of
    order one. ``lo``/``hi`` are buffers so the statistics travel inside the weights file and the
    decoder can clamp generated values to the range seen in training.
    """

    def __init__(self, num_channels: int):
        super().__init__()
        self.register_buffer("lo", torch.zeros(num_channels))
        self.register_buffer("hi", torch.ones(num_channels))

    @torch.no_grad()
    def set_range(self, lo: Tensor, hi: Tensor) -> None:
        """Per-channel data range (C,) seen in training; a constant channel keeps a width of 1."""
        self.lo.copy_(lo)
        self.hi.copy_(torch.maximum(hi, lo + 1))

    @torch.no_grad()
    def fit(self, planes: Iterable[Tensor]) -> None:
        """The per-channel range of channel-last raw ``planes`` (any leading dims), over all of them."""
        ranges = [(x.flatten(0, -2).amin(0), x.flatten(0, -2).amax(0))
                  for x in (p.to(self.lo.device).float() for p in planes)]
        if not ranges:
            raise ValueError("fit_normalizer needs at least one batch")
        lows, highs = zip(*ranges)
        self.set_range(torch.stack(lows).amin(0), torch.stack(highs).amax(0))

    def _affine(self, channels: slice | list[int] | None, shape: tuple[int, ...]) -> tuple[Tensor, Tensor]:
        lo, hi = (self.lo, self.hi) if channels is None else (self.lo[channels], self.hi[channels])
        return ((hi + lo) / 2).view(shape), ((hi - lo) / 2).view(shape)

    def normalize(self, planes: Tensor, channels: list[int] | None = None, channel_dim: int = -1) -> Tensor:
        """Channels along ``channel_dim`` (the subset ``channels`` of the 26 if given) -> ~[-1, 1]."""
        shape = [1] * planes.dim()
        shape[channel_dim] = -1
        offset, scale = self._affine(channels, tuple(shape))
        return (planes.float() - offset) / scale

    def denormalize(self, x: Tensor, channels: list[int] | None = None, channel_dim: int = -1) -> Tensor:
        shape = [1] * x.dim()
        shape[channel_dim] = -1
        offset, scale = self._affine(channels, tuple(shape))
        return x * scale + offset


class StateEncoder(nn.Module):
    """State planes (B, W, Hg, 26) -> (B, out_dim): a 3x3 conv then an MLP over the whole grid.

    The kitchens are tiny (8x5, 6x5), so flattening keeps every cell's identity (positions
    matter: a dish on the counter next to the pot is not one on the far side) while the conv
    gives neighbourhood features first. Input is expected already normalised.
    """

    def __init__(self, width: int, height: int, out_dim: int, channels: int = 26, hidden: int = 32):
        super().__init__()
        self.conv = nn.Conv2d(channels, hidden, 3, padding=1)
        self.mlp = nn.Sequential(nn.SiLU(), nn.Flatten(), nn.Linear(hidden * width * height, out_dim),
                                 nn.SiLU(), nn.Linear(out_dim, out_dim))

    def forward(self, planes: Tensor) -> Tensor:
        return self.mlp(self.conv(planes.permute(0, 3, 1, 2)))


def group_count(channels: int, max_groups: int = 8) -> int:
    """The number of GroupNorm groups: the largest divisor of ``channels`` up to ``max_groups``."""
    g = min(max_groups, channels)
    while channels % g:
        g -= 1
    return g


class FiLMResBlock1d(nn.Module):
    """(B, C_in, L), (B, D) -> (B, C_out, L): norm-act-conv, FiLM on the second norm, norm-act-conv.

    FiLM (a per-channel scale and shift predicted from the conditioning vector) is how the
    noise level and the conditions reach every layer. The last conv starts at zero so that each
    block begins as the identity (a common trick that makes the first training steps stable).
    """

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel: int = 3):
        super().__init__()
        self.norm1 = nn.GroupNorm(group_count(in_ch), in_ch)
        self.conv1 = nn.Conv1d(in_ch, out_ch, kernel, padding=kernel // 2)
        self.film = nn.Linear(cond_dim, 2 * out_ch)
        self.norm2 = nn.GroupNorm(group_count(out_ch), out_ch)
        self.conv2 = nn.Conv1d(out_ch, out_ch, kernel, padding=kernel // 2)
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)
        self.skip = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()
        self.act = nn.SiLU()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        h = self.conv1(self.act(self.norm1(x)))
        scale, shift = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.norm2(h) * (1 + scale) + shift
        return self.skip(x) + self.conv2(self.act(h))


class Downsample1d(nn.Module):
    """Halves L with a strided conv (learned, unlike pooling)."""

    def __init__(self, ch: int):
        super().__init__()
        self.conv = nn.Conv1d(ch, ch, 3, stride=2, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x)


class Upsample1d(nn.Module):
    """Doubles L with a transposed conv (kernel 4, stride 2: exact 2x, no checkerboard at k % s == 0)."""

    def __init__(self, ch: int):
        super().__init__()
        self.conv = nn.ConvTranspose1d(ch, ch, 4, stride=2, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x)


class TemporalUNet(nn.Module):
    """(B, L, in_ch), (B, cond_dim) -> (B, L, out_ch): a FiLM-conditioned 1D U-Net over time.

    Inputs and outputs are token-major (one row per time step, what the models hold); inside,
    activations are channels-first for ``nn.Conv1d``. Level i works at length L / 2**i with
    ``base * mults[i]`` channels and ``blocks`` residual blocks; one skip per level joins the
    matching up level; two blocks sit at the bottom. The output head is a per-step linear map:
    the temporal mixing has already happened, and on CPU a matmul on token-major rows is ~1.5x
    faster than a 1x1 conv for the wide world-model head (800 numbers per frame).
    """

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, base: int = 64,
                 mults: tuple[int, ...] = (1, 2), blocks: int = 1):
        super().__init__()
        if not mults or blocks < 1:
            raise ValueError("TemporalUNet needs at least one level and one block per level")
        self.levels = len(mults)
        chans = [base * m for m in mults]
        self.in_conv = nn.Conv1d(in_ch, base, 3, padding=1)
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        prev = base
        for i, ch in enumerate(chans):
            self.down.append(nn.ModuleList(FiLMResBlock1d(prev if b == 0 else ch, ch, cond_dim) for b in range(blocks)))
            self.downsample.append(Downsample1d(ch) if i < self.levels - 1 else nn.Identity())
            prev = ch
        self.mid = nn.ModuleList([FiLMResBlock1d(prev, prev, cond_dim), FiLMResBlock1d(prev, prev, cond_dim)])
        self.up = nn.ModuleList()
        self.upsample = nn.ModuleList()
        for i in reversed(range(self.levels)):
            ch = chans[i]
            self.up.append(nn.ModuleList(FiLMResBlock1d(prev + ch if b == 0 else ch, ch, cond_dim)
                                         for b in range(blocks)))
            self.upsample.append(Upsample1d(ch) if i > 0 else nn.Identity())
            prev = ch
        self.out_norm = nn.GroupNorm(group_count(prev), prev)
        self.out = nn.Linear(prev, out_ch)

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        if x.shape[1] % (2 ** (self.levels - 1)):
            raise ValueError(f"sequence length {x.shape[1]} is not divisible by 2**{self.levels - 1}")
        cond = torch.nn.functional.silu(cond)   # once here rather than in every FiLM layer
        h = self.in_conv(x.transpose(1, 2))
        skips = []
        for blocks, down in zip(self.down, self.downsample):
            for block in blocks:
                h = block(h, cond)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, cond)
        for blocks, up in zip(self.up, self.upsample):
            h = torch.cat([h, skips.pop()], dim=1)
            for block in blocks:
                h = block(h, cond)
            h = up(h)
        return self.out(torch.nn.functional.silu(self.out_norm(h)).transpose(1, 2))


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
