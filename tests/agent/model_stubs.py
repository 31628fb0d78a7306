"""Tiny model configs and synthetic windows shared by the model tests (the real dataset's keys and shapes)."""
from __future__ import annotations

import numpy as np
import torch

from dizco_agent.config import DYNAMIC_CHANNELS, ProposerConfig, WorldModelConfig
from dizco_envs.overcooked.constants import Terrain
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import base_planes

LAYOUTS = {"counter_circuit": (8, 5), "multi_strategy": (6, 5)}
H = 32


def tiny_wm(layout: str = "counter_circuit", **kw) -> WorldModelConfig:
    base = dict(layout=layout, num_partners=3, hidden_channels=16, blocks=2, cond_dim=32, action_embed=4,
                batch_size=8, lr=2e-3, train_steps=10)
    return WorldModelConfig(**{**base, **kw})


def tiny_proposer(layout: str = "counter_circuit", **kw) -> ProposerConfig:
    base = dict(layout=layout, history=2, base_channels=16, cond_dim=32, state_embed=16, batch_size=8,
                lr=2e-3, train_steps=10)
    return ProposerConfig(**{**base, **kw})


class SyntheticWindows:
    """Windows with the real dataset's keys: the ego walks its plan on the layout's floor, the
    partner walks a pattern set by its id, and a pot's cook timer counts down (range 0-20)."""

    def __init__(self, layout: str, n: int, num_partners: int = 3, history: int = 2, seed: int = 0):
        lay = load_layout(layout)
        w, h = lay.width, lay.height
        rng = np.random.default_rng(seed)
        floor = np.flatnonzero(lay.terrain == Terrain.FLOOR)
        pot = lay.pot_cells[0]
        static = base_planes(lay)
        dyn = list(DYNAMIC_CHANNELS)

        def planes(ego: int, partner: int, timer: int) -> np.ndarray:
            p = static.copy()
            p[ego, 0] = p[partner, 1] = 1
            p[ego, 2] = p[partner, 6] = 1             # both face north
            p[pot, 16], p[pot, 20] = 3, timer
            return p.reshape(w, h, -1)

        self.items = []
        for _ in range(n):
            actions = rng.integers(0, 5, H)
            pid = int(rng.integers(num_partners))
            ego, partner, timer = int(rng.choice(floor)), int(rng.choice(floor)), int(rng.integers(H // 2, 21))
            state = planes(ego, partner, timer)
            frames = []
            for k in range(H):
                ego = int(lay.move_table[ego, actions[k]])
                partner = int(lay.move_table[partner, (pid + k) % 4])
                timer = max(timer - 1, 0)
                frames.append(planes(ego, partner, timer)[..., dyn].transpose(2, 0, 1))
            self.items.append({
                "state": state.astype(np.float32),
                "history": np.stack([state] * (history + 1)).astype(np.float32),
                "future": np.stack(frames).astype(np.float32),
                "ego_actions": actions.astype(np.int64),
                "partner_id": pid,
                "rtg": float(rng.uniform(0, 200)),
            })

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def batch_of(ds, n):
    return {k: torch.as_tensor(np.stack([np.asarray(ds[i][k]) for i in range(n)])) for k in ds[0]}
