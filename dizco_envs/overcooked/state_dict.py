"""Conversion between the engine's arrays and the reference ``OvercookedState.to_dict()`` format.

The dict format is how states enter and leave the project (human games, imagined states,
differential tests). ``from_state_dict`` checks every field and says exactly what is wrong.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .constants import (
    DELTA_TO_DIRECTION, DIRECTION_DELTAS, IDLE_TICK, MAX_INGREDIENTS, NAME_TO_OBJ, NUM_PLAYERS,
    OBJ_NAMES, Obj, Terrain,
)
from .layouts import Layout
from .state import EngineState


def _orders_dicts(layout: Layout) -> list[dict]:
    out = []
    for no, nt in layout.orders:   # the reference sorts Recipe objects by their ingredient tuples
        out.append({"ingredients": tuple(sorted(["onion"] * no + ["tomato"] * nt))})
    return sorted(out, key=lambda d: d["ingredients"])


def _soup_dict(layout: Layout, xy: tuple[int, int], slots: np.ndarray, tick: int) -> dict:
    ings = [{"name": OBJ_NAMES[Obj(int(c))], "position": xy} for c in slots if c != 0]
    idle = tick < 0
    ready = (not idle) and tick >= layout.cook_time
    return {
        "name": "soup", "position": xy, "_ingredients": ings, "cooking_tick": int(tick),
        "is_cooking": (not idle) and not ready, "is_ready": ready, "is_idle": idle,
        "cook_time": -1 if idle else layout.cook_time, "_cooking_tick": int(tick),
    }


def _obj_dict(layout: Layout, xy, code: int, slots: np.ndarray, tick: int) -> dict:
    if code == Obj.SOUP:
        return _soup_dict(layout, xy, slots, tick)
    return {"name": OBJ_NAMES[Obj(code)], "position": xy}


def to_state_dict(layout: Layout, s: EngineState, index: int = 0) -> dict[str, Any]:
    """Kitchen ``index`` of ``s`` in the reference dict format (tuples for positions, like to_dict)."""
    players = []
    for p in range(NUM_PLAYERS):
        xy = layout.xy(s.pos[index, p])
        held = int(s.held[index, p])
        players.append({
            "position": xy,
            "orientation": tuple(int(v) for v in DIRECTION_DELTAS[s.facing[index, p]]),
            "held_object": None if held == Obj.NONE else
            _obj_dict(layout, xy, held, s.held_ings[index, p], int(s.held_tick[index, p])),
        })
    objects = []
    for cell in np.flatnonzero(s.obj[index]):
        xy = layout.xy(cell)
        objects.append(_obj_dict(layout, xy, int(s.obj[index, cell]), s.ings[index, cell], int(s.tick[index, cell])))
    # The reference keeps objects in a dict keyed by position; order them row by row for stability.
    objects.sort(key=lambda o: (o["position"][1], o["position"][0]))
    return {"players": players, "objects": objects, "bonus_orders": [], "all_orders": _orders_dicts(layout),
            "timestep": int(s.timestep[index])}


class StateDictError(ValueError):
    """A state dict that does not describe a valid kitchen of the given layout."""


def _xy(value, where: str, layout: Layout) -> tuple[int, int]:
    try:
        x, y = (int(v) for v in value)
    except (TypeError, ValueError):
        raise StateDictError(f"{where}: position must be [x, y], got {value!r}") from None
    if not (0 <= x < layout.width and 0 <= y < layout.height):
        raise StateDictError(f"{where}: position {[x, y]} is outside the {layout.width}x{layout.height} "
                             f"grid of layout {layout.name!r}")
    return x, y


def _read_object(d: Any, where: str, layout: Layout, expect_xy: tuple[int, int]):
    """(code, slots, tick) of an object dict; checks name, position and soup fields."""
    if not isinstance(d, dict) or "name" not in d:
        raise StateDictError(f"{where}: an object must be a dict with a 'name', got {d!r}")
    name = d["name"]
    if name not in NAME_TO_OBJ:
        raise StateDictError(f"{where}: unknown object {name!r}; valid: {', '.join(NAME_TO_OBJ)}")
    if "position" not in d:
        raise StateDictError(f"{where}: missing field 'position'")
    if _xy(d["position"], where, layout) != expect_xy:
        raise StateDictError(f"{where}: object position {list(d['position'])} differs from its holder's "
                             f"{list(expect_xy)}")
    code = NAME_TO_OBJ[name]
    slots = np.zeros(MAX_INGREDIENTS, np.int8)
    tick = IDLE_TICK
    if code == Obj.SOUP:
        for field in ("_ingredients", "cooking_tick"):
            if field not in d:
                raise StateDictError(f"{where}: soup is missing field {field!r}")
        ings = d["_ingredients"]
        if not isinstance(ings, list) or len(ings) > MAX_INGREDIENTS:
            raise StateDictError(f"{where}: soup '_ingredients' must be a list of at most {MAX_INGREDIENTS}")
        for k, ing in enumerate(ings):
            icode, _, _ = _read_object(ing, f"{where} ingredient {k}", layout, expect_xy)
            if icode not in (Obj.ONION, Obj.TOMATO):
                raise StateDictError(f"{where}: soup ingredient {k} must be onion or tomato, got {ing.get('name')!r}")
            slots[k] = icode
        tick = int(d["cooking_tick"])
        if "_cooking_tick" in d and int(d["_cooking_tick"]) != tick:
            raise StateDictError(f"{where}: 'cooking_tick' {tick} and '_cooking_tick' {d['_cooking_tick']} disagree")
        if tick < IDLE_TICK:
            raise StateDictError(f"{where}: cooking_tick must be -1 (idle) or >= 0, got {tick}")
        if tick >= 0 and not ings:
            raise StateDictError(f"{where}: an empty soup cannot be cooking")
        cook_time = d.get("cook_time", -1)
        if tick >= 0 and cook_time not in (-1, None, layout.cook_time):
            raise StateDictError(f"{where}: cook_time {cook_time} differs from layout {layout.name!r}'s "
                                 f"{layout.cook_time}")
        for flag, value in (("is_idle", tick < 0), ("is_ready", tick >= layout.cook_time),
                            ("is_cooking", 0 <= tick < layout.cook_time)):
            if flag in d and bool(d[flag]) != value:
                raise StateDictError(f"{where}: '{flag}'={d[flag]} is inconsistent with cooking_tick {tick}")
    return code, slots, tick


def from_state_dict(layout: Layout, d: dict[str, Any]) -> EngineState:
    """A one-kitchen ``EngineState`` from a reference state dict; raises StateDictError naming the problem."""
    if not isinstance(d, dict):
        raise StateDictError(f"a state must be a dict, got {type(d).__name__}")
    for field in ("players", "objects"):
        if field not in d:
            raise StateDictError(f"state dict is missing field {field!r}")
    s = EngineState.empty(1, layout.num_cells)
    players = d["players"]
    if not isinstance(players, (list, tuple)) or len(players) != NUM_PLAYERS:
        raise StateDictError(f"'players' must list exactly {NUM_PLAYERS} players")
    for p, pd in enumerate(players):
        where = f"players[{p}]"
        if not isinstance(pd, dict):
            raise StateDictError(f"{where}: must be a dict")
        for field in ("position", "orientation"):
            if field not in pd:
                raise StateDictError(f"{where}: missing field {field!r}")
        xy = _xy(pd["position"], where, layout)
        cell = layout.cell(*xy)
        if layout.terrain[cell] != Terrain.FLOOR:
            raise StateDictError(f"{where}: position {list(xy)} is not a floor cell of layout {layout.name!r}")
        try:
            facing = DELTA_TO_DIRECTION[tuple(int(v) for v in pd["orientation"])]
        except (KeyError, TypeError, ValueError):
            raise StateDictError(f"{where}: orientation must be one of [0,-1] [0,1] [1,0] [-1,0], "
                                 f"got {pd['orientation']!r}") from None
        s.pos[0, p], s.facing[0, p] = cell, facing
        if pd.get("held_object") is not None:
            code, slots, tick = _read_object(pd["held_object"], f"{where} held_object", layout, xy)
            s.held[0, p], s.held_ings[0, p], s.held_tick[0, p] = code, slots, tick
            if code == Obj.SOUP and tick < layout.cook_time:
                raise StateDictError(f"{where}: a held soup must be ready (cooking_tick >= {layout.cook_time})")
    if s.pos[0, 0] == s.pos[0, 1]:
        raise StateDictError("both players stand on the same cell")
    for k, od in enumerate(d["objects"]):
        where = f"objects[{k}]"
        if not isinstance(od, dict) or "position" not in od:
            raise StateDictError(f"{where}: missing field 'position'")
        xy = _xy(od["position"], where, layout)
        cell = layout.cell(*xy)
        code, slots, tick = _read_object(od, where, layout, xy)
        kind = layout.terrain[cell]
        if s.obj[0, cell] != Obj.NONE:
            raise StateDictError(f"{where}: two objects at {list(xy)}")
        if kind == Terrain.POT:
            if code != Obj.SOUP:
                raise StateDictError(f"{where}: only a soup can be in the pot at {list(xy)}, got {od['name']!r}")
        elif kind == Terrain.COUNTER:
            if code == Obj.SOUP and tick < layout.cook_time:
                raise StateDictError(f"{where}: a soup on a counter must be ready (cooking_tick >= "
                                     f"{layout.cook_time})")
        else:
            raise StateDictError(f"{where}: objects lie on counters or pots; {list(xy)} is "
                                 f"{Terrain(kind).name.lower()}")
        s.obj[0, cell], s.ings[0, cell], s.tick[0, cell] = code, slots, tick
    orders = d.get("all_orders")
    if orders:
        got = sorted(tuple(sorted(o["ingredients"])) for o in orders)
        want = [o["ingredients"] for o in _orders_dicts(layout)]
        if got != want:
            raise StateDictError(f"all_orders {got} differ from layout {layout.name!r}'s orders {want}")
    if d.get("bonus_orders"):
        raise StateDictError("bonus orders are not part of the old dynamics; 'bonus_orders' must be empty")
    t = d.get("timestep", 0)
    if not isinstance(t, (int, np.integer)) or t < 0:
        raise StateDictError(f"'timestep' must be a non-negative integer, got {t!r}")
    s.timestep[0] = t
    return s
