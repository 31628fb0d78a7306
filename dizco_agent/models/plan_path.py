"""Dead-reckoned ego path of an action plan: a spatial form of the plan for the world model.

The world model sees the plan as per-step action embeddings broadcast over the grid, so a cell
learns that "the ego is to my west and step k says EAST" only by combining a neighbour's location
plane with a grid-wide action channel. The path planes hand it that conjunction directly: plane
k marks where the ego would stand after actions 0..k if only the static map stopped it (moves
into a counter, pot, dispenser or serving cell, or off the grid, keep the ego in place; the
partner is ignored, so collisions are still the network's to predict).

Shapes: state (B, W, Hg, 26) raw lossless planes; actions (B, H) ids, where ids >= 6 (the null
"no plan" id) give an all-zero plane from that step on; out (B, H, W, Hg) float 0/1.
"""
from __future__ import annotations

import torch
from torch import Tensor

from dizco_envs.overcooked.constants import DIRECTION_DELTAS, NUM_ACTIONS
from dizco_envs.overcooked.lossless import STATIC

EGO_LOC = 0   # lossless channel player_i_loc


def move_deltas(device: torch.device) -> Tensor:
    """(NUM_ACTIONS + 1, 2) grid step of each action id; STAY, INTERACT and the null id do not move."""
    d = torch.zeros(NUM_ACTIONS + 1, 2, dtype=torch.long, device=device)
    d[:len(DIRECTION_DELTAS)] = torch.as_tensor(DIRECTION_DELTAS, device=device)
    return d


def walkable(static_planes: Tensor) -> Tensor:
    """(W, Hg, 26) layout planes -> (W, Hg) bool: cells with no static object (floor)."""
    return static_planes[..., STATIC].sum(-1) == 0


def plan_path_planes(state: Tensor, actions: Tensor, floor: Tensor) -> Tensor:
    """(B, H, W, Hg) one-hot dead-reckoned ego positions after each planned step (see module doc)."""
    b, h = actions.shape
    w, hg = floor.shape
    flat = state[..., EGO_LOC].reshape(b, -1).argmax(-1)
    x, y = flat // hg, flat % hg
    deltas = move_deltas(actions.device)
    known = actions <= NUM_ACTIONS - 1
    out = torch.zeros(b, h, w, hg, dtype=torch.float32, device=actions.device)
    rows = torch.arange(b, device=actions.device)
    for k in range(h):
        step = deltas[actions[:, k].clamp(0, NUM_ACTIONS)]
        nx, ny = x + step[:, 0], y + step[:, 1]
        inside = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < hg)
        ok = inside & floor[nx.clamp(0, w - 1), ny.clamp(0, hg - 1)]
        x, y = torch.where(ok, nx, x), torch.where(ok, ny, y)
        out[rows, k, x, y] = known[:, k].float()
        known[:, k + 1:] &= known[:, k:k + 1]     # nothing is known after a null step
    return out
