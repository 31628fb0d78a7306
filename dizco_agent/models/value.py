"""V(s): a state-value net over the kitchen grid, the search's estimate of what follows a plan.

Why: the search scores each candidate on its grounded real successors, and in most searches no
candidate pots or delivers within reach (search trace: every candidate ties in 75% of the plans
re-planning every step), so the choice falls on the proposer's first sample. The shaped return
the data's players (the expert and a training partner) earned in the H steps after a state says
how promising that state is - an ego holding an onion beside a pot that needs one, a dish in hand
while a soup cooks - and ``PlannerConfig.value_steps`` adds V at the end of the grounded prefix
(model-predictive control with a terminal value).

Target: the sum over the window's H transitions of R (``PlaneReward`` with ``shaping_weight``: the
team reward plus the weighted shaping), steps past an episode end masked. Regression in units of one soup (20).

Shapes: state (B, W, Hg, 26) raw lossless planes -> (B,) value.
"""
from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
import torch
from torch import Tensor, nn

from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS

from ..config import ValueConfig
from .nets import Normalizer, as_tensor, group_count

VALUE_SCALE = 20.0     # one onion soup: targets of order one


class _ResBlock(nn.Module):
    def __init__(self, ch: int):
        super().__init__()
        self.norm1, self.conv1 = nn.GroupNorm(group_count(ch), ch), nn.Conv2d(ch, ch, 3, padding=1)
        self.norm2, self.conv2 = nn.GroupNorm(group_count(ch), ch), nn.Conv2d(ch, ch, 3, padding=1)
        self.pooled = nn.Linear(ch, ch)          # the grid's mean: a pot and a far chef meet early

    def forward(self, x: Tensor) -> Tensor:
        h = self.conv1(nn.functional.silu(self.norm1(x)))
        h = h + self.pooled(h.mean(dim=(2, 3)))[:, :, None, None]
        return x + self.conv2(nn.functional.silu(self.norm2(h)))


class ValueModel(nn.Module):
    def __init__(self, cfg: ValueConfig):
        super().__init__()
        self.cfg = cfg
        layout = load_layout(cfg.layout)
        self.width, self.height = layout.width, layout.height
        self.normalizer = Normalizer(NUM_CHANNELS)
        h = cfg.hidden_channels
        self.inp = nn.Conv2d(NUM_CHANNELS, h, 3, padding=1)
        self.blocks = nn.Sequential(*(_ResBlock(h) for _ in range(cfg.blocks)))
        self.head = nn.Sequential(nn.Linear(2 * h, h), nn.SiLU(), nn.Linear(h, 1))
        self._reward = None                      # PlaneReward for the targets, built on first use

    @property
    def device(self) -> torch.device:
        return self.normalizer.lo.device

    def fit_normalizer(self, batches: Iterable[Mapping[str, Tensor]]) -> None:
        """Per-channel ranges of the states in ``batches`` (chunks of training windows)."""
        self.normalizer.fit(b["state"] for b in batches)

    def forward(self, state) -> Tensor:
        """(B, W, Hg, 26) raw planes -> (B,) V in reward units."""
        x = as_tensor(state, torch.float32, self.device)
        if x.shape[1:] != (self.width, self.height, NUM_CHANNELS):
            raise ValueError(f"value model of layout {self.cfg.layout!r} wants states (B, {self.width}, "
                             f"{self.height}, {NUM_CHANNELS}), got {tuple(x.shape)}")
        h = self.blocks(self.inp(self.normalizer.normalize(x).permute(0, 3, 1, 2)))
        pooled = torch.cat([h.mean(dim=(2, 3)), h.amax(dim=(2, 3))], dim=1)
        return self.head(pooled).squeeze(1) * VALUE_SCALE

    def targets(self, batch: Mapping[str, Tensor]) -> Tensor:
        """(B,) the shaped return of each window's H transitions (the regression target)."""
        from ..planning.reward import PlaneReward, RewardConfig   # planning builds on models: import late
        if self._reward is None:
            self._reward = PlaneReward(self.cfg.layout, RewardConfig(shaping_weight=self.cfg.shaping_weight))
        state, future = batch["state"].numpy(), batch["future"].numpy()
        h = min(self.cfg.horizon, future.shape[1])
        # on real frames R's delivery term is the team reward (tests/agent/test_planning.py)
        steps = self._reward.step_rewards(state, future[:, :h]) * batch["mask"][:, :h].numpy()
        return torch.from_numpy(steps.sum(axis=1).astype(np.float32)).to(self.device)

    def loss(self, batch: Mapping[str, Tensor]) -> Tensor:
        target = self.targets(batch)
        return nn.functional.mse_loss(self(batch["state"]) / VALUE_SCALE, target / VALUE_SCALE)

    @torch.no_grad()
    def probe_sample(self) -> Tensor:
        """Values of a fixed seeded batch of states: the fp16 round-trip check of ``export_model``."""
        g = torch.Generator().manual_seed(0)
        lo, hi = self.normalizer.lo.cpu(), self.normalizer.hi.cpu()
        x = torch.rand(4, self.width, self.height, NUM_CHANNELS, generator=g) * (hi - lo) + lo
        return self(x.round().to(self.device)) / VALUE_SCALE

