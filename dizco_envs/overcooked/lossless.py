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
# Channel of a loose item by Obj code (soups are written by ``_soup_planes``).
_ITEM_CHANNEL = np.zeros(len(Obj), np.int64)
_ITEM_CHANNEL[[Obj.DISH, Obj.ONION, Obj.TOMATO]] = [_CH["dishes"], _CH["onions"], _CH["tomatoes"]]
_SOUP, _ONION, _TOMATO, _POT = int(Obj.SOUP), int(Obj.ONION), int(Obj.TOMATO), int(Terrain.POT)
(_ONIONS_IN_POT, _TOMATOES_IN_POT, _ONIONS_IN_SOUP, _TOMATOES_IN_SOUP, _COOK_LEFT, _SOUP_DONE,
 _URGENCY) = (_CH[k] for k in ("onions_in_pot", "tomatoes_in_pot", "onions_in_soup", "tomatoes_in_soup",
                               "soup_cook_time_remaining", "soup_done", "urgency"))


@functools.lru_cache(maxsize=None)
def base_planes(layout: Layout) -> np.ndarray:
    """(N, 26) the planes with only the static map channels 10-15 set, fixed for a layout."""
    planes = np.zeros((layout.num_cells, NUM_CHANNELS), np.float32)
    for k, terrain in enumerate((Terrain.POT, Terrain.COUNTER, Terrain.ONION_DISPENSER,
                                 Terrain.TOMATO_DISPENSER, Terrain.DISH_DISPENSER, Terrain.SERVING)):
        planes[layout.terrain == terrain, STATIC.start + k] = 1
    planes.setflags(write=False)
    return planes


def _soup_planes(out: np.ndarray, b: np.ndarray, cells: np.ndarray, slots: np.ndarray,
                 tick: np.ndarray | None, cook_time: int) -> None:
    """Write soup channels for soups at (b, cells); ``tick`` None means a soup outside a pot."""
    onions = (slots == _ONION).sum(axis=-1)
    tomatoes = (slots == _TOMATO).sum(axis=-1)
    if tick is None:
        out[b, cells, _ONIONS_IN_SOUP] = onions
        out[b, cells, _TOMATOES_IN_SOUP] = tomatoes
        out[b, cells, _SOUP_DONE] = 1
        return
    idle = tick < 0
    if idle.any():
        out[b[idle], cells[idle], _ONIONS_IN_POT] = onions[idle]
        out[b[idle], cells[idle], _TOMATOES_IN_POT] = tomatoes[idle]
    on = ~idle
    if on.any():
        b, cells, tick = b[on], cells[on], tick[on]
        out[b, cells, _ONIONS_IN_SOUP] = onions[on]
        out[b, cells, _TOMATOES_IN_SOUP] = tomatoes[on]
        out[b, cells, _COOK_LEFT] = cook_time - tick
        out[b, cells, _SOUP_DONE] = tick >= cook_time


def encode_lossless(layout: Layout, s: EngineState, horizon: int) -> np.ndarray:
    """(B, 2, W, H, 26) float32 lossless encodings of every kitchen, ego player first."""
    bsz, n = s.num_envs, layout.num_cells
    # Channels 10-25 are shared by both seats: build them once, players' planes stay 0 here.
    common = np.repeat(base_planes(layout)[None], bsz, axis=0)

    b, cells = np.nonzero(s.obj)          # objects lying on cells: pot soups, counter soups, items
    if b.size:
        codes = s.obj[b, cells]
        soup = codes == _SOUP
        if soup.any():
            sb, sc = b[soup], cells[soup]
            in_pot = layout.terrain[sc] == _POT
            if in_pot.any():
                pb, pc = sb[in_pot], sc[in_pot]
                _soup_planes(common, pb, pc, s.ings[pb, pc], s.tick[pb, pc], layout.cook_time)
            if not in_pot.all():
                cb, cc = sb[~in_pot], sc[~in_pot]
                _soup_planes(common, cb, cc, s.ings[cb, cc], None, layout.cook_time)
            item = ~soup
            b, cells, codes = b[item], cells[item], codes[item]
        common[b, cells, _ITEM_CHANNEL[codes]] = 1
    hb, hp = np.nonzero(s.held)           # held objects sit on their holder's cell
    if hb.size:
        codes = s.held[hb, hp]
        hcell = s.pos[hb, hp]
        soup = codes == _SOUP
        if soup.any():
            _soup_planes(common, hb[soup], hcell[soup], s.held_ings[hb[soup], hp[soup]], None, layout.cook_time)
            item = ~soup
            hb, hcell, codes = hb[item], hcell[item], codes[item]
        common[hb, hcell, _ITEM_CHANNEL[codes]] = 1
    urgent = horizon - s.timestep < URGENCY_STEPS
    if urgent.any():
        common[urgent, :, _URGENCY] = 1

    out = np.repeat(common[:, None], NUM_PLAYERS, axis=1)    # (B, 2, N, 26)
    rows = np.arange(bsz)
    pos, facing = s.pos, s.facing
    for ego in range(NUM_PLAYERS):
        for k, who in enumerate((ego, 1 - ego)):
            out[rows, ego, pos[:, who], k] = 1
            out[rows, ego, pos[:, who], 2 + 4 * k + facing[:, who]] = 1
    return out.reshape(bsz, NUM_PLAYERS, layout.width, layout.height, NUM_CHANNELS)
