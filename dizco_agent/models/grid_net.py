"""A FiLM-conditioned residual conv net over the kitchen grid: the world model's denoiser body.

Why a grid net: Overcooked's rules are local (a chef moves one cell, an item changes hands with
the facing cell), so a 3x3 convolution sees exactly what decides each cell's next value. The
whole imagined future (H frames of C_dyn planes) is stacked along channels, so every layer
mixes all time steps at once and the net can follow a chef along the plan; the kitchens are
tiny (8 x 5, 6 x 5), so no down-sampling is needed - depth alone covers the grid, and each
block also adds a pooled summary of the whole grid so that far-apart cells (a pot and the chef
walking to it) meet early. A first design that flattened each frame into one vector and ran a
1D U-Net over time learned no more than "nothing changes" in 12k steps; this one has the
locality built in.

Shape glossary (B = batch, C = channels, W x Hg = grid, D = ``cond_dim``):

- grid features   (B, C, W, Hg)   channels-first for ``nn.Conv2d``
- conditioning    (B, D)          one vector per sample (noise level, state, partner)
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from .nets import group_count


class FiLMResBlock2d(nn.Module):
    """(B, C, W, Hg), (B, D) -> same: norm-act-conv3x3, FiLM, norm-act-conv3x3, plus a global mix.

    The second conv starts at zero so every block begins as the identity.
    """

    def __init__(self, ch: int, cond_dim: int):
        super().__init__()
        self.norm1 = nn.GroupNorm(group_count(ch), ch)
        self.conv1 = nn.Conv2d(ch, ch, 3, padding=1)
        self.film = nn.Linear(cond_dim, 2 * ch)
        self.norm2 = nn.GroupNorm(group_count(ch), ch)
        self.conv2 = nn.Conv2d(ch, ch, 3, padding=1)
        self.pooled = nn.Linear(ch, ch)     # the grid's mean, broadcast back to every cell
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)
        self.act = nn.SiLU()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        h = self.conv1(self.act(self.norm1(x)))
        h = h + self.pooled(h.mean(dim=(2, 3)))[:, :, None, None]
        scale, shift = self.film(cond)[:, :, None, None].chunk(2, dim=1)
        h = self.norm2(h) * (1 + scale) + shift
        return x + self.conv2(self.act(h))


class GridNet(nn.Module):
    """(B, in_ch, W, Hg), (B, cond_dim) -> (B, out_ch, W, Hg): 1x1 in, ``blocks`` residual blocks, 1x1 out."""

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, hidden: int = 64, blocks: int = 6):
        super().__init__()
        if blocks < 1:
            raise ValueError("GridNet needs at least one block")
        self.inp = nn.Conv2d(in_ch, hidden, 1)
        self.blocks = nn.ModuleList(FiLMResBlock2d(hidden, cond_dim) for _ in range(blocks))
        self.out_norm = nn.GroupNorm(group_count(hidden), hidden)
        self.out = nn.Conv2d(hidden, out_ch, 1)

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        cond = torch.nn.functional.silu(cond)   # once here rather than in every FiLM layer
        h = self.inp(x)
        for block in self.blocks:
            h = block(h, cond)
        return self.out(torch.nn.functional.silu(self.out_norm(h)))
