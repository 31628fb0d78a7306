"""The reference 26-channel lossless state encoding, batched.

Output shape (B, 2, W, H, 26), row [b, i] is the encoding for player i (ego first), equal
to the reference ``lossless_state_encoding(state)[i]``. Channels (``CHANNELS``):

 0-1  player_i_loc, player_j_loc                 (ego, partner)
 2-9  ego's 4 orientation planes, partner's 4    (NORTH, SOUTH, EAST, WEST)
10-15 pot, counter, onion / tomato / dish dispensers, serving   (static map)
16-24 onions_in_pot, tomatoes_in_pot, onions_in_soup, tomatoes_in_soup,
      soup_cook_time_remaining, soup_done, dishes, onions, tomatoes
25    urgency (all ones when fewer than 40 steps remain before the horizon)

Channels 10-25 are the same for both players, so they are built once per kitchen; the
loop itself is ``kernel.encode_kernel``.
"""
from __future__ import annotations

import functools

import numpy as np

from .constants import NUM_PLAYERS, Obj, Terrain
from .kernel import encode_kernel
from .layouts import Layout
from .state import EngineState

CHANNELS = (
    "player_i_loc", "player_j_loc",
    "player_i_orientation_0", "player_i_orientation_1", "player_i_orientation_2", "player_i_orientation_3",
    "player_j_orientation_0", "player_j_orientation_1", "player_j_orientation_2", "player_j_orientation_3",
    "pot_loc", "counter_loc", "onion_disp_loc", "tomato_disp_loc", "dish_disp_loc", "serve_loc",
    "onions_in_pot", "tomatoes_in_pot", "onions_in_soup", "tomatoes_in_soup",
    "soup_cook_time_remaining", "soup_done", "dishes", "onions", "tomatoes", "urgency",
)
NUM_CHANNELS = len(CHANNELS)
STATIC = slice(10, 16)
_CH = {name: i for i, name in enumerate(CHANNELS)}
# Channel of a loose item by Obj code (soups are written by ``_soup_planes``).
ITEM_CHANNEL = _ITEM_CHANNEL = np.zeros(len(Obj), np.int64)
_ITEM_CHANNEL[[Obj.DISH, Obj.ONION, Obj.TOMATO]] = [_CH["dishes"], _CH["onions"], _CH["tomatoes"]]
# The kernel writes soup planes at fixed channel numbers; pin them to the names here.
assert (_CH["onions_in_pot"], _CH["tomatoes_in_pot"], _CH["onions_in_soup"], _CH["tomatoes_in_soup"],
        _CH["soup_cook_time_remaining"], _CH["soup_done"], _CH["urgency"]) == (16, 17, 18, 19, 20, 21, 25)


@functools.lru_cache(maxsize=None)
def base_planes(layout: Layout) -> np.ndarray:
    """(N, 26) the planes with only the static map channels 10-15 set, fixed for a layout."""
    planes = np.zeros((layout.num_cells, NUM_CHANNELS), np.float32)
    for k, terrain in enumerate((Terrain.POT, Terrain.COUNTER, Terrain.ONION_DISPENSER,
                                 Terrain.TOMATO_DISPENSER, Terrain.DISH_DISPENSER, Terrain.SERVING)):
        planes[layout.terrain == terrain, STATIC.start + k] = 1
    planes.setflags(write=False)
    return planes


def encode_lossless(layout: Layout, s: EngineState, horizon: int) -> np.ndarray:
    """(B, 2, W, H, 26) float32 lossless encodings of every kitchen, ego player first."""
    bsz, n = s.num_envs, layout.num_cells
    out = np.empty((bsz, NUM_PLAYERS, n, NUM_CHANNELS), np.float32)
    encode_kernel(layout.terrain, base_planes(layout), layout.cook_time, horizon, s.pos, s.facing, s.held,
                  s.held_ings, s.obj, s.ings, s.tick, s.timestep, _ITEM_CHANNEL, out)
    return out.reshape(bsz, NUM_PLAYERS, layout.width, layout.height, NUM_CHANNELS)
