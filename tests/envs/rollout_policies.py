"""Action sources for differential rollouts: uniform random, and goal-directed with noise.

The goal-directed player fetches what the kitchen needs next (an ingredient for a pot that is
not full, a dish for a cooking or ready soup, the soup to the window) and sometimes drops
things on counters or acts at random, so that every rule gets exercised: pots fill, soups
cook, dishes and soups travel across counters, and players collide.
"""
from __future__ import annotations

import numpy as np

from dizco_envs.overcooked import Action, EngineState, Layout, Obj, Terrain
from dizco_envs.overcooked.navigation import approach_table


def goal_directed_actions(layout: Layout, s: EngineState, rng: np.random.Generator, noise: float = 0.15) -> np.ndarray:
    """(B, 2) actions: each player heads for a useful target; ``noise`` of the time acts at random."""
    action_table, cost = approach_table(layout)
    out = np.empty((s.num_envs, 2), np.int64)
    for b in range(s.num_envs):
        for p in range(2):
            if rng.random() < noise:
                out[b, p] = rng.integers(6)
                continue
            targets = _targets(layout, s, b, p, rng)
            cell, face = s.pos[b, p], s.facing[b, p]
            reachable = [t for t in targets if cost[cell, t] < 10**6]
            if not reachable:
                out[b, p] = rng.integers(6)
                continue
            t = min(reachable, key=lambda t: (cost[cell, t], rng.random()))
            a = Action.INTERACT if layout.facing_cell[cell, face] == t else action_table[cell, t]
            if a < Action.STAY and layout.move_table[cell, a] == s.pos[b, 1 - p]:
                a = rng.integers(6)   # the partner is in the way: step aside at random
            out[b, p] = a
    return out


def _targets(layout: Layout, s: EngineState, b: int, p: int, rng: np.random.Generator) -> list[int]:
    held = s.held[b, p]
    pots = layout.pot_cells
    counters = layout.counter_cells
    if held in (Obj.ONION, Obj.TOMATO):
        open_pots = [c for c in pots if s.tick[b, c] < 0 and s.ings[b, c, 2] == 0]
        if open_pots and rng.random() > 0.1:
            return open_pots
        return [c for c in counters if s.obj[b, c] == Obj.NONE]
    if held == Obj.DISH:
        ready = [c for c in pots if s.obj[b, c] == Obj.SOUP and s.tick[b, c] >= 0]
        return ready or [c for c in counters if s.obj[b, c] == Obj.NONE]
    if held == Obj.SOUP:
        if rng.random() < 0.1:
            return [c for c in counters if s.obj[b, c] == Obj.NONE]
        return list(np.flatnonzero(layout.terrain == Terrain.SERVING))
    # Empty hands: items on counters, dispensers.
    loose = [c for c in counters if s.obj[b, c] != Obj.NONE]
    cooking = any(s.tick[b, c] >= 0 for c in pots)
    wanted = [Terrain.ONION_DISPENSER, Terrain.TOMATO_DISPENSER] + ([Terrain.DISH_DISPENSER] if cooking else [])
    disp = [int(c) for c in np.flatnonzero(np.isin(layout.terrain, wanted))]
    if loose and rng.random() < 0.3:
        return loose
    return disp
