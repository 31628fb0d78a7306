"""The reference 26-channel lossless state encoding, batched.

Output shape (B, 2, W, H, 26), row [b, i] is the encoding for player i (ego first), equal
to the reference ``lossless_state_encoding(state)[i]``. Channels (``CHANNELS``):

 0-1  player_i_loc, player_j_loc                 (ego, partner)
 2-9  ego's 4 orientation planes, partner's 4    (NORTH, SOUTH, EAST, WEST)
10-15 pot, counter, onion / tomato / dish dispensers, serving   (static map)
16-24 onions_in_pot, tomatoes_in_pot, onions_in_soup, tomatoes_in_soup,
      soup_cook_time_remaining, soup_done, dishes, onions, tomatoes
25    urgency (all ones when fewer than 40 steps remain before the horizon)

Channels 10-25 are the same for both players, so they are built once per kitchen.
"""
from __future__ import annotations

import functools

import numpy as np

from .constants import NUM_PLAYERS, URGENCY_STEPS, Obj, Terrain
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
_LOOSE_ITEM_CHANNEL = {Obj.DISH: _CH["dishes"], Obj.ONION: _CH["onions"], Obj.TOMATO: _CH["tomatoes"]}


@functools.lru_cache(maxsize=None)
def static_planes(layout: Layout) -> np.ndarray:
    """(N, 6) the map channels 10-15, fixed for a layout."""
    planes = np.zeros((layout.num_cells, 6), np.float32)
    for k, terrain in enumerate((Terrain.POT, Terrain.COUNTER, Terrain.ONION_DISPENSER,
                                 Terrain.TOMATO_DISPENSER, Terrain.DISH_DISPENSER, Terrain.SERVING)):
        planes[layout.terrain == terrain, k] = 1
    planes.setflags(write=False)
    return planes


def _soup_planes(out: np.ndarray, b: np.ndarray, cells: np.ndarray, slots: np.ndarray,
                 tick: np.ndarray | None, layout: Layout) -> None:
    """Write soup channels for soups at (b, cells); ``tick`` None means a soup outside a pot."""
    onions = (slots == Obj.ONION).sum(axis=-1)
    tomatoes = (slots == Obj.TOMATO).sum(axis=-1)
    if tick is None:
        out[b, cells, _CH["onions_in_soup"]] = onions
        out[b, cells, _CH["tomatoes_in_soup"]] = tomatoes
        out[b, cells, _CH["soup_done"]] = 1
        return
    idle = tick < 0
    out[b[idle], cells[idle], _CH["onions_in_pot"]] = onions[idle]
    out[b[idle], cells[idle], _CH["tomatoes_in_pot"]] = tomatoes[idle]
    on = ~idle
    b, cells, tick = b[on], cells[on], tick[on]
    out[b, cells, _CH["onions_in_soup"]] = onions[on]
    out[b, cells, _CH["tomatoes_in_soup"]] = tomatoes[on]
    out[b, cells, _CH["soup_cook_time_remaining"]] = layout.cook_time - tick
    out[b, cells, _CH["soup_done"]] = tick >= layout.cook_time


def encode_lossless(layout: Layout, s: EngineState, horizon: int, out: np.ndarray | None = None) -> np.ndarray:
    """(B, 2, W, H, 26) float32 lossless encodings of every kitchen, ego player first."""
    bsz, n = s.num_envs, layout.num_cells
    common = np.zeros((bsz, n, NUM_CHANNELS), np.float32)   # channels 10-25, players' planes left 0
    common[:, :, STATIC] = static_planes(layout)

    # Objects lying on cells: pot soups, counter soups, loose items.
    b, cells = np.nonzero(s.obj)
    if b.size:
        codes = s.obj[b, cells]
        soup = codes == Obj.SOUP
        if soup.any():
            sb, sc = b[soup], cells[soup]
            in_pot = layout.terrain[sc] == Terrain.POT
            _soup_planes(common, sb[in_pot], sc[in_pot], s.ings[sb[in_pot], sc[in_pot]],
                         s.tick[sb[in_pot], sc[in_pot]], layout)
            _soup_planes(common, sb[~in_pot], sc[~in_pot], s.ings[sb[~in_pot], sc[~in_pot]], None, layout)
        for code, ch in _LOOSE_ITEM_CHANNEL.items():
            m = codes == code
            common[b[m], cells[m], ch] = 1
    # Held objects sit on their holder's cell.
    hb, hp = np.nonzero(s.held)
    if hb.size:
        codes = s.held[hb, hp]
        hcell = s.pos[hb, hp]
        soup = codes == Obj.SOUP
        if soup.any():
            _soup_planes(common, hb[soup], hcell[soup], s.held_ings[hb[soup], hp[soup]], None, layout)
        for code, ch in _LOOSE_ITEM_CHANNEL.items():
            m = codes == code
            common[hb[m], hcell[m], ch] = 1
    common[:, :, _CH["urgency"]] = (horizon - s.timestep < URGENCY_STEPS)[:, None]

    if out is None:
        out = np.empty((bsz, NUM_PLAYERS, n, NUM_CHANNELS), np.float32)
    else:
        out = out.reshape(bsz, NUM_PLAYERS, n, NUM_CHANNELS)
    out[:] = common[:, None]
    rows = np.arange(bsz)
    for ego in range(NUM_PLAYERS):
        for k, who in enumerate((ego, 1 - ego)):
            cell = s.pos[:, who]
            out[rows, ego, cell, k] = 1
            out[rows, ego, cell, 2 + 4 * k + s.facing[:, who]] = 1
    return out.reshape(bsz, NUM_PLAYERS, layout.width, layout.height, NUM_CHANNELS)
