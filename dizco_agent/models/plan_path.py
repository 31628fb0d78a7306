"""Dead-reckoned ego path of an action plan: a spatial form of the plan for the world model.

The world model sees the plan as per-step action embeddings broadcast over the grid, so a cell
learns that "the ego is to my west and step k says EAST" only by combining a neighbour's location
plane with a grid-wide action channel. The path planes hand it that conjunction directly: plane
k marks where the ego would stand after actions 0..k if only the static map stopped it. The
moves are the layout's own ``move_table`` (the engine's: a move into a counter, pot, dispenser
or serving cell keeps the ego in place); the partner is ignored, so collisions are still the
network's to predict.

Shapes: state (B, W, Hg, 26) raw lossless planes; actions (B, H) ids, where ids >= 6 (the null
"no plan" id) give an all-zero plane from that step on; out (B, H, W, Hg) float 0/1.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from dizco_envs.overcooked.constants import NUM_ACTIONS
from dizco_envs.overcooked.layouts import Layout
from dizco_envs.overcooked.lossless import CHANNELS

EGO_LOC = CHANNELS.index("player_i_loc")


def ego_moves(layout: Layout) -> Tensor:
    """(cells, NUM_ACTIONS + 1) the ego's cell after each action id from each cell, the partner
    ignored: ``layout.move_table`` for NORTH..STAY; INTERACT and the null id stay put."""
    stay = np.arange(layout.num_cells)[:, None]
    return torch.from_numpy(np.concatenate([layout.move_table, stay, stay], axis=1))


def plan_path_planes(state: Tensor, actions: Tensor, moves: Tensor) -> Tensor:
    """(B, H, W, Hg) one-hot dead-reckoned ego positions after each planned step (see module doc);
    ``moves`` from ``ego_moves`` of the state's layout."""
    b, h = actions.shape
    w, hg = state.shape[-3:-1]
    cell = state[..., EGO_LOC].reshape(b, -1).argmax(-1)       # cell index x * Hg + y, as the layout's
    known = actions <= NUM_ACTIONS - 1
    out = torch.zeros(b, h, w * hg, dtype=torch.float32, device=actions.device)
    rows = torch.arange(b, device=actions.device)
    for k in range(h):
        cell = moves[cell, actions[:, k].clamp(0, NUM_ACTIONS)]
        out[rows, k, cell] = known[:, k].float()
        known[:, k + 1:] &= known[:, k:k + 1]     # nothing is known after a null step
    return out.view(b, h, w, hg)
