"""Per-layout lookup tables the scripted partners plan with (``baselines.scripted``).

Built once per layout and cached: where each cell can be used from and how to get there
(``navigation.approach_table``), the serving windows, dispensers and pass counters, and detour
distances round a blocked cell, computed on first use.
"""
from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dizco_envs.overcooked.constants import MOVES, Obj, Terrain
from dizco_envs.overcooked.layouts import Layout
from dizco_envs.overcooked.navigation import UNREACHABLE, approach_table, floor_distances

PASS_MIN_DETOUR = 4       # a pass counter joins floor cells at least this far apart by walking
_DISPENSER_OF = {Obj.ONION: Terrain.ONION_DISPENSER, Obj.TOMATO: Terrain.TOMATO_DISPENSER,
                 Obj.DISH: Terrain.DISH_DISPENSER}


@dataclass(eq=False)
class KitchenTables:
    """Per-layout lookup tables for planning (built once per layout)."""

    layout: Layout
    action: np.ndarray                 # (N, N) next action towards using a cell
    cost: np.ndarray                   # (N, N) steps before INTERACT
    spots: tuple[np.ndarray, ...]      # per cell, the floor cells it can be used from
    only_spot: np.ndarray              # (N,) the one floor cell a cell can be used from (-1: several or none)
    serving: np.ndarray
    dispensers: dict[Obj, np.ndarray]
    pass_counters: np.ndarray          # counters joining floor cells far apart by walking
    _detours: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)

    def detour_distances(self, target: int, blocked: int) -> np.ndarray:
        """(N,) steps to a cell from which ``target`` can be used, never through ``blocked``."""
        if (target, blocked) not in self._detours:
            dist = np.full(self.layout.num_cells, UNREACHABLE, np.int64)
            queue = deque(int(c) for c in self.spots[target] if c != blocked)
            dist[list(queue)] = 0
            while queue:
                c = queue.popleft()
                for a in MOVES:
                    nxt = self.layout.move_table[c, a]
                    if nxt not in (c, blocked) and dist[nxt] == UNREACHABLE:
                        dist[nxt] = dist[c] + 1
                        queue.append(nxt)
            self._detours[target, blocked] = dist
        return self._detours[target, blocked]


@functools.lru_cache(maxsize=None)
def kitchen_tables(layout: Layout) -> KitchenTables:
    """The tables of ``layout`` (cached: layouts are immutable and shared)."""
    floor = layout.terrain == Terrain.FLOOR
    spots = tuple(np.flatnonzero((layout.facing_cell == c).any(axis=1) & floor) for c in range(layout.num_cells))
    dist = floor_distances(layout)
    passes = [c for c in layout.counter_cells if dist[np.ix_(spots[c], spots[c])].max(initial=0) >= PASS_MIN_DETOUR]
    return KitchenTables(layout, *approach_table(layout), spots=spots,
                         only_spot=np.array([s[0] if s.size == 1 else -1 for s in spots], np.int64),
                         serving=np.flatnonzero(layout.terrain == Terrain.SERVING),
                         dispensers={o: np.flatnonzero(layout.terrain == t) for o, t in _DISPENSER_OF.items()},
                         pass_counters=np.array(passes, np.int64))
