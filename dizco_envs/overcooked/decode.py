"""Decode lossless observations (B, W, H, 26) back into symbolic kitchen states.

Why: a diffusion world model generates lossless grids, and scripted partners and planners
reason about kitchens symbolically. This module is the bridge, and also the judge of whether a
generated grid describes a kitchen at all.

Conventions of the decoded ``EngineState``:

- **Seats.** The ego (channels 0, 2-5) becomes player 0 and the partner (channels 1, 6-9)
  player 1, whichever seat the ego had when the observation was made. Decoding the seat-1 view
  of a state gives that state with its two players swapped.
- **Held objects.** Players stand on floor and nothing else lies on floor, so an object plane lit
  at a player's cell is what that player holds (a soup there is a held soup).
- **Soups.** An idle pot is read from ``onions_in_pot`` / ``tomatoes_in_pot``; a cooking or
  ready pot from ``onions_in_soup`` / ``tomatoes_in_soup`` and ``soup_cook_time_remaining``
  (tick = cook_time - remaining). A soup outside a pot is ready, so its tick is the cook time.
- **Ingredient order** inside a soup is not in the planes (they only count onions and
  tomatoes); decoded slots hold the onions first, then the tomatoes.
- **Timestep** is not in the planes (the urgency plane only says whether fewer than
  ``URGENCY_STEPS`` steps remain); it is taken from the ``timestep`` argument, else 0.
  ``DecodedBatch.urgent`` reports the urgency plane.

Real-valued (noisy) planes are read robustly: player cells by argmax, binary planes by a 0.5
threshold, counts by rounding and clamping to the valid range. Rows that describe no valid
kitchen are flagged in ``DecodedBatch.valid`` with a reason; their state is a best effort.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .constants import IDLE_TICK, MAX_INGREDIENTS, NUM_PLAYERS, Obj, Terrain
from .layouts import Layout
from .lossless import CHANNELS, NUM_CHANNELS, STATIC, base_planes
from .state import EngineState

BINARY_THRESHOLD = 0.5     # a binary plane is "lit" above this value
_CH = {name: i for i, name in enumerate(CHANNELS)}
_LOC = (_CH["player_i_loc"], _CH["player_j_loc"])
_ORIENT = (slice(_CH["player_i_orientation_0"], _CH["player_i_orientation_3"] + 1),
           slice(_CH["player_j_orientation_0"], _CH["player_j_orientation_3"] + 1))
_COUNTS = slice(_CH["onions_in_pot"], _CH["tomatoes_in_soup"] + 1)   # the four count planes
_COOK_LEFT, _DONE, _URGENCY = _CH["soup_cook_time_remaining"], _CH["soup_done"], _CH["urgency"]
_ITEM_PLANES = [_CH["dishes"], _CH["onions"], _CH["tomatoes"]]
_ITEM_CODES = np.array([Obj.DISH, Obj.ONION, Obj.TOMATO], np.int8)
_SEAT_NAMES = ("ego", "partner")


class DecodeError(ValueError):
    """Planes that describe no valid kitchen of the layout (raised by strict decoding)."""


@dataclass(frozen=True)
class DecodedBatch:
    state: EngineState          # ego = player 0; best effort for invalid rows
    valid: np.ndarray           # (B,) bool: the row is a consistent kitchen
    reasons: tuple[str, ...]    # why each row is invalid ("" for valid rows)
    urgent: np.ndarray          # (B,) bool: the urgency plane is lit


class _Problems:
    """Collects, per row, the reasons a row is invalid (with the first offending cell)."""

    def __init__(self, layout: Layout, num_rows: int):
        self.layout = layout
        self.found: list[list[str]] = [[] for _ in range(num_rows)]

    def rows(self, mask: np.ndarray, message: str | Callable[[int], str]) -> None:
        for b in np.flatnonzero(mask):
            self.found[b].append(message(int(b)) if callable(message) else message)

    def cells(self, mask: np.ndarray, message: str) -> None:
        """``mask`` (B, N); ``message`` may name ``{xy}``, the first offending cell of the row."""
        hit = mask.any(axis=1)
        first = mask.argmax(axis=1)
        more = mask.sum(axis=1) - 1
        for b in np.flatnonzero(hit):
            extra = f" (and {more[b]} more cells)" if more[b] else ""
            self.found[b].append(message.format(xy=list(self.layout.xy(first[b]))) + extra)

    def result(self) -> tuple[np.ndarray, tuple[str, ...]]:
        valid = np.array([not f for f in self.found], dtype=bool)
        return valid, tuple("; ".join(f) for f in self.found)


def _ingredient_slots(onions: np.ndarray, tomatoes: np.ndarray) -> np.ndarray:
    """(..., 3) slots holding ``onions`` onions then ``tomatoes`` tomatoes (the canonical order)."""
    k = np.arange(MAX_INGREDIENTS)
    o, t = onions[..., None], tomatoes[..., None]
    return np.where(k < o, Obj.ONION, np.where(k < o + t, Obj.TOMATO, Obj.NONE)).astype(np.int8)


def _read_players(layout: Layout, x: np.ndarray, lit: np.ndarray, probs: _Problems):
    """(pos, facing) of both seats, each (B, 2), with location/orientation checks."""
    bsz = x.shape[0]
    rows = np.arange(bsz)
    pos = np.empty((bsz, NUM_PLAYERS), np.int64)
    facing = np.empty((bsz, NUM_PLAYERS), np.int64)
    for k, who in enumerate(_SEAT_NAMES):
        n_lit = lit[:, :, _LOC[k]].sum(axis=1)
        probs.rows(n_lit != 1, lambda b, n=n_lit, w=who: f"{w} location plane lights {n[b]} cells, want 1")
        pos[:, k] = x[:, :, _LOC[k]].argmax(axis=1)
        orient = x[rows, pos[:, k], _ORIENT[k]]
        facing[:, k] = orient.argmax(axis=1)
        n_orient = (orient > BINARY_THRESHOLD).sum(axis=1)
        probs.rows(n_orient != 1, lambda b, n=n_orient, w=who: f"{w} lights {n[b]} orientation planes at "
                                                                f"its cell, want 1")
        stray = lit[:, :, _ORIENT[k]].any(axis=2)
        stray[rows, pos[:, k]] = False
        probs.cells(stray, f"{who} orientation planes lit away from the {who}, at {{xy}}")
        off = layout.terrain[pos[:, k]] != Terrain.FLOOR
        probs.rows(off, lambda b, w=who, c=pos[:, k]: f"{w} is off the floor, on the "
                   f"{Terrain(layout.terrain[c[b]]).name.lower()} at {list(layout.xy(c[b]))}")
    same = pos[:, 0] == pos[:, 1]
    probs.rows(same, lambda b: f"both players on cell {list(layout.xy(pos[b, 0]))}")
    return pos, facing


def decode_lossless_checked(layout: Layout, planes: np.ndarray,
                            timestep: int | np.ndarray | None = None) -> DecodedBatch:
    """Decode (B, W, H, 26) planes (exact or noisy) into states, flagging invalid rows."""
    x = np.asarray(planes, dtype=np.float64)
    want = (layout.width, layout.height, NUM_CHANNELS)
    if x.ndim != 4 or x.shape[1:] != want:
        raise ValueError(f"planes must have shape (B, {', '.join(map(str, want))}) for layout "
                         f"{layout.name!r}, got {x.shape}")
    bsz, n = x.shape[0], layout.num_cells
    probs = _Problems(layout, bsz)
    x = x.reshape(bsz, n, NUM_CHANNELS)
    probs.rows(~np.isfinite(x).all(axis=(1, 2)), "non-finite values in the planes")
    x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    lit = x > BINARY_THRESHOLD

    map_wrong = (lit[:, :, STATIC] != (base_planes(layout)[None, :, STATIC] > BINARY_THRESHOLD)).any(axis=2)
    probs.cells(map_wrong, f"map planes differ from layout {layout.name!r} at {{xy}}")
    pos, facing = _read_players(layout, x, lit, probs)

    terrain = layout.terrain[None, :]
    is_pot, is_counter, is_floor = terrain == Terrain.POT, terrain == Terrain.COUNTER, terrain == Terrain.FLOOR
    counts = np.maximum(np.rint(x[:, :, _COUNTS]), 0).astype(np.int64)    # (B, N, 4)
    idle_n = counts[..., 0] + counts[..., 1]
    soup_n = counts[..., 2] + counts[..., 3]
    cook_left = np.maximum(np.rint(x[:, :, _COOK_LEFT]), 0).astype(np.int64)
    done = lit[:, :, _DONE]
    items = lit[:, :, _ITEM_PLANES]                                       # (B, N, 3)
    idle_soup = idle_n > 0
    soup = (soup_n > 0) | done | (cook_left > 0)                          # a non-idle soup
    n_objects = items.sum(axis=2) + idle_soup + soup
    occupied = np.zeros((bsz, n), bool)
    occupied[np.arange(bsz)[:, None], pos] = True

    probs.cells(n_objects > 1, "more than one object at {xy}")
    probs.cells((n_objects > 0) & ~(is_pot | is_counter | is_floor), "an object off counters and pots, at {xy}")
    probs.cells((n_objects > 0) & is_floor & ~occupied, "an object on the floor with nobody holding it, at {xy}")
    probs.cells(items.any(axis=2) & is_pot, "a loose item inside the pot at {xy}")
    probs.cells(idle_soup & ~is_pot, "pot ingredient counts off a pot, at {xy}")
    probs.cells((cook_left > 0) & ~is_pot, "cook time remaining off a pot, at {xy}")
    probs.cells((idle_n > MAX_INGREDIENTS) | (soup_n > MAX_INGREDIENTS),
                f"more than {MAX_INGREDIENTS} ingredients at {{xy}}")
    probs.cells(soup & (soup_n == 0), "soup planes lit without ingredients, at {xy}")
    probs.cells(soup & ~is_pot & ~done, "a soup outside a pot that is not done, at {xy}")
    cooking = soup & is_pot
    probs.cells(cooking & (cook_left > layout.cook_time),
                f"cook time remaining above the cook time {layout.cook_time}, at {{xy}}")
    probs.cells(cooking & (done != (cook_left == 0)), "soup_done disagrees with the cook time remaining, at {xy}")
    probs.cells(cooking & (soup_n < MAX_INGREDIENTS),
                f"a cooking soup with fewer than {MAX_INGREDIENTS} ingredients, at {{xy}}")
    urgency = lit[:, :, _URGENCY]
    urgent = urgency.all(axis=1)
    probs.rows(~urgent & urgency.any(axis=1), "urgency plane partly lit")

    # Best-effort objects per cell (a soup wins over a loose item in an invalid row).
    obj = np.where(items.any(axis=2), _ITEM_CODES[items.argmax(axis=2)], Obj.NONE).astype(np.int8)
    obj[idle_soup | soup] = Obj.SOUP
    onions = np.minimum(np.where(idle_soup, counts[..., 0], counts[..., 2]), MAX_INGREDIENTS)
    tomatoes = np.minimum(np.where(idle_soup, counts[..., 1], counts[..., 3]), MAX_INGREDIENTS - onions)
    ings = np.where((obj == Obj.SOUP)[..., None], _ingredient_slots(onions, tomatoes), Obj.NONE).astype(np.int8)
    tick = np.full((bsz, n), IDLE_TICK, np.int64)
    tick[soup & ~idle_soup] = layout.cook_time                            # soups outside pots are ready
    in_pot = soup & ~idle_soup & is_pot
    tick[in_pot] = layout.cook_time - np.minimum(cook_left[in_pot], layout.cook_time)

    s = EngineState.empty(bsz, n)
    s.pos[:], s.facing[:] = pos, facing
    for k in range(NUM_PLAYERS):   # what lies on a player's (floor) cell is in that player's hands
        held = np.flatnonzero(is_floor[0, pos[:, k]])
        c = pos[held, k]
        s.held[held, k], s.held_ings[held, k], s.held_tick[held, k] = obj[held, c], ings[held, c], tick[held, c]
    floor = np.broadcast_to(is_floor, obj.shape)
    obj[floor], ings[floor], tick[floor] = Obj.NONE, Obj.NONE, IDLE_TICK
    s.obj, s.ings, s.tick = obj, ings, tick
    s.timestep[:] = 0 if timestep is None else np.broadcast_to(np.asarray(timestep, np.int64), (bsz,))
    valid, reasons = probs.result()
    return DecodedBatch(state=s, valid=valid, reasons=reasons, urgent=urgent)


def decode_lossless(layout: Layout, planes: np.ndarray, timestep: int | np.ndarray | None = None,
                    strict: bool = True) -> EngineState:
    """Decode (B, W, H, 26) planes into an ``EngineState`` (ego = player 0).

    ``strict`` raises ``DecodeError`` naming the first invalid row; otherwise invalid rows
    come back as a best effort (use ``decode_lossless_checked`` to see which).
    """
    out = decode_lossless_checked(layout, planes, timestep)
    if strict and not out.valid.all():
        bad = int(np.flatnonzero(~out.valid)[0])
        raise DecodeError(f"row {bad} of {len(out.valid)} is no valid {layout.name!r} kitchen: {out.reasons[bad]}")
    return out.state
