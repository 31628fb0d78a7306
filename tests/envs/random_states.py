"""Random valid kitchens in the reference dict format: every object in every place it may be."""
from __future__ import annotations

import numpy as np

from dizco_envs.overcooked import Layout, Terrain

_DIRS = [(0, -1), (0, 1), (1, 0), (-1, 0)]


def _soup(rng: np.random.Generator, xy, layout: Layout, in_pot: bool) -> dict:
    n = int(rng.integers(1, 4)) if in_pot else 3
    kinds = ["onion", "tomato"] if any(nt for _, nt in layout.orders) else ["onion"]
    names = [str(rng.choice(kinds)) for _ in range(n)]
    if in_pot and n == 3:
        tick = int(rng.choice([1, 5, 19, 20]))
    elif in_pot:
        tick = -1
    else:
        tick = 20
    return {"name": "soup", "position": xy, "_ingredients": [{"name": k, "position": xy} for k in names],
            "cooking_tick": tick, "cook_time": 20 if tick >= 0 else -1, "_cooking_tick": tick}


def _item(rng, xy, layout):
    kind = str(rng.choice(["onion", "tomato", "dish", "soup"]))
    return _soup(rng, xy, layout, in_pot=False) if kind == "soup" else {"name": kind, "position": xy}


def random_state_dict(layout: Layout, rng: np.random.Generator, timestep: int = 0) -> dict:
    floor = layout.positions_of(Terrain.FLOOR)
    a, b = rng.choice(len(floor), size=2, replace=False)
    players = []
    for idx in (a, b):
        xy = floor[idx]
        held = None if rng.random() < 0.4 else _item(rng, xy, layout)
        players.append({"position": xy, "orientation": _DIRS[rng.integers(4)], "held_object": held})
    objects = []
    for xy in layout.positions_of(Terrain.COUNTER):
        if rng.random() < 0.25:
            objects.append(_item(rng, xy, layout))
    for xy in layout.positions_of(Terrain.POT):
        if rng.random() < 0.7:
            objects.append(_soup(rng, xy, layout, in_pot=True))
    orders = [{"ingredients": ["onion"] * no + ["tomato"] * nt} for no, nt in layout.orders]
    return {"players": players, "objects": objects, "bonus_orders": [], "all_orders": orders, "timestep": timestep}
