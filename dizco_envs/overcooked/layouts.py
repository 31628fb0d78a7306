"""Kitchen layouts, defined as data (``layout_data/*.json``) and compiled to lookup tables.

A layout file holds the grid text (``1``/``2`` are the players' start cells), the orders,
the recipe value and the cook time. Adding a layout is adding a file.

Cells are indexed x-major, ``cell = x * height + y``, so a per-cell array of length
``width * height`` reshapes straight into the reference ``(width, height, ...)`` order.
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from .constants import (
    CHAR_TO_TERRAIN, DIRECTION_DELTAS, MAX_INGREDIENTS, NAME_TO_OBJ, NUM_PLAYERS, Obj, Terrain,
)

_LAYOUT_PACKAGE = "dizco_envs.overcooked.layout_data"


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Layout:
    """A compiled kitchen: terrain, start cells, orders and precomputed move/facing tables."""

    name: str
    grid: tuple[str, ...]            # grid text with the start digits, as in the file
    width: int
    height: int
    terrain: np.ndarray              # (N,) Terrain code per cell
    start_positions: tuple[tuple[int, int], ...]   # (x, y) of players 1 and 2
    orders: tuple[tuple[int, int], ...]            # (n_onions, n_tomatoes) per order, sorted
    recipe_value: int
    cook_time: int
    move_table: np.ndarray           # (N, 5) destination cell of NORTH..STAY ignoring the partner
    facing_cell: np.ndarray          # (N, 4) cell in front of a player facing each Direction
    order_value: np.ndarray          # (4, 4) reward of a soup with (onions, tomatoes) delivered
    best_value: np.ndarray           # (4, 4) best order value still reachable from a pot's contents
    source: str = ""

    @property
    def num_cells(self) -> int:
        return self.width * self.height

    def cell(self, x: int, y: int) -> int:
        return x * self.height + y

    def xy(self, cell: int) -> tuple[int, int]:
        return divmod(int(cell), self.height)

    def cells_of(self, terrain: Terrain) -> np.ndarray:
        """Cells of one terrain type, in the reference order (row by row, y then x)."""
        cells = np.flatnonzero(self.terrain == terrain)
        xs, ys = np.divmod(cells, self.height)
        return cells[np.lexsort((xs, ys))]

    def positions_of(self, terrain: Terrain) -> list[tuple[int, int]]:
        return [self.xy(c) for c in self.cells_of(terrain)]

    @functools.cached_property
    def pot_cells(self) -> np.ndarray:
        return _frozen(self.cells_of(Terrain.POT))

    @functools.cached_property
    def counter_cells(self) -> np.ndarray:
        return _frozen(self.cells_of(Terrain.COUNTER))


def _compile(spec: dict) -> Layout:
    name = spec["name"]
    rows = [str(r) for r in spec["grid"]]
    height, width = len(rows), len(rows[0]) if rows else 0
    if height == 0 or any(len(r) != width for r in rows):
        raise ValueError(f"layout {name!r}: grid rows must be non-empty and of equal length")
    terrain = np.zeros((width, height), dtype=np.int8)
    starts: dict[int, tuple[int, int]] = {}
    for y, row in enumerate(rows):
        for x, ch in enumerate(row):
            if ch.isdigit():
                starts[int(ch)] = (x, y)
                ch = " "
            if ch not in CHAR_TO_TERRAIN:
                raise ValueError(f"layout {name!r}: unknown grid character {ch!r} at (x={x}, y={y})")
            terrain[x, y] = CHAR_TO_TERRAIN[ch]
    if sorted(starts) != list(range(1, NUM_PLAYERS + 1)):
        raise ValueError(f"layout {name!r}: the grid must mark start cells 1 and 2, found {sorted(starts)}")
    # Players can only ever stand on floor; a floor cell on the border would let them walk off.
    border = np.ones_like(terrain, dtype=bool)
    border[1:-1, 1:-1] = False
    if np.any((terrain == Terrain.FLOOR) & border):
        raise ValueError(f"layout {name!r}: floor cells on the grid border are not supported")

    flat = terrain.reshape(-1)
    n = flat.size
    move = np.empty((n, 5), dtype=np.int64)
    facing = np.empty((n, 4), dtype=np.int64)
    for c in range(n):
        x, y = divmod(c, height)
        for d, (dx, dy) in enumerate(DIRECTION_DELTAS):
            nx, ny = min(max(x + dx, 0), width - 1), min(max(y + dy, 0), height - 1)
            nc = nx * height + ny
            facing[c, d] = nc
            move[c, d] = nc if flat[nc] == Terrain.FLOOR else c
        move[c, 4] = c

    orders = []
    for order in spec["orders"]:
        if len(order) != MAX_INGREDIENTS:
            raise ValueError(f"layout {name!r}: old dynamics accept only 3-ingredient orders, got {order}")
        codes = [NAME_TO_OBJ.get(i) for i in order]
        if any(c not in (Obj.ONION, Obj.TOMATO) for c in codes):
            raise ValueError(f"layout {name!r}: unknown ingredient in order {order}")
        orders.append((codes.count(Obj.ONION), codes.count(Obj.TOMATO)))
    orders = sorted(set(orders))
    value = int(spec.get("recipe_value", 20))
    order_value = np.zeros((4, 4), dtype=np.int64)
    best = np.zeros((4, 4), dtype=np.int64)
    for no, nt in orders:
        order_value[no, nt] = value
        for a in range(no + 1):
            for b in range(nt + 1):
                best[a, b] = max(best[a, b], value)
    return Layout(
        name=name, grid=tuple(spec["grid"]), width=width, height=height, terrain=_frozen(flat.copy()),
        start_positions=tuple(starts[i + 1] for i in range(NUM_PLAYERS)), orders=tuple(orders),
        recipe_value=value, cook_time=int(spec.get("cook_time", 20)),
        move_table=_frozen(move), facing_cell=_frozen(facing),
        order_value=_frozen(order_value), best_value=_frozen(best), source=spec.get("source", ""),
    )


def available_layouts() -> list[str]:
    """Names of the layouts shipped with the package."""
    files = resources.files(_LAYOUT_PACKAGE).iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".json"))


@functools.lru_cache(maxsize=None)
def load_layout(name: str) -> Layout:
    """The compiled layout called ``name``; an unknown name raises with the valid choices."""
    names = available_layouts()
    if name not in names:
        raise ValueError(f"unknown layout {name!r}; valid layouts: {', '.join(names)}")
    text = resources.files(_LAYOUT_PACKAGE).joinpath(f"{name}.json").read_text()
    return _compile(json.loads(text))


def layout_from_grid(name: str, grid: list[str], orders: list[list[str]], recipe_value: int = 20,
                     cook_time: int = 20) -> Layout:
    """Compile a layout given in code (tests, custom kitchens)."""
    return _compile({"name": name, "grid": grid, "orders": orders, "recipe_value": recipe_value,
                     "cook_time": cook_time})
