"""Shortest paths in a kitchen: which action brings a player closer to using a given cell.

"Using" a cell means standing on a floor cell next to it, facing it, so that INTERACT acts on
it. Distances ignore the partner (it moves), as the reference motion planner does. Scripted
partners and tests steer with these tables.
"""
from __future__ import annotations

import functools
from collections import deque

import numpy as np

from .constants import MOVES, Action, Direction, Terrain
from .layouts import Layout

UNREACHABLE = 10**6


@functools.lru_cache(maxsize=None)
def floor_distances(layout: Layout) -> np.ndarray:
    """(N, N) moves between floor cells (UNREACHABLE where either is not floor or no path)."""
    n = layout.num_cells
    dist = np.full((n, n), UNREACHABLE, np.int64)
    floor = np.flatnonzero(layout.terrain == Terrain.FLOOR)
    for src in floor:
        dist[src, src] = 0
        queue = deque([src])
        while queue:
            c = queue.popleft()
            for d in range(4):
                nxt = layout.move_table[c, d]
                if nxt != c and dist[src, nxt] == UNREACHABLE:
                    dist[src, nxt] = dist[src, c] + 1
                    queue.append(nxt)
    dist.setflags(write=False)
    return dist


@functools.lru_cache(maxsize=None)
def approach_table(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """For every (floor cell, target cell): the next action towards using the target, and the cost.

    Returns ``(action, cost)``, both (N, N): ``action`` is INTERACT when already facing the target
    from an adjacent cell, a turn (a move into the target itself, which only turns) when adjacent
    but facing elsewhere, otherwise the first move of a shortest path; ``cost`` counts the moves
    and turns left before INTERACT (UNREACHABLE if the target cannot be used from there).
    """
    n = layout.num_cells
    dist = floor_distances(layout)
    action = np.full((n, n), Action.STAY, np.int64)
    cost = np.full((n, n), UNREACHABLE, np.int64)
    floor = np.flatnonzero(layout.terrain == Terrain.FLOOR)
    for target in range(n):
        if layout.terrain[target] == Terrain.FLOOR:
            continue
        # Floor cells adjacent to the target, with the direction that faces it.
        spots = [(c, d) for c in floor for d in Direction if layout.facing_cell[c, d] == target]
        if not spots:
            continue
        for c in floor:
            best = (UNREACHABLE, Action.STAY)
            for spot, face in spots:
                if c == spot:
                    best = min(best, (0, Action(face)))   # turn/interact, refined below
                    continue
                d = dist[c, spot]
                if d >= UNREACHABLE:
                    continue
                for a in range(4):
                    nxt = layout.move_table[c, a]
                    if nxt != c and dist[nxt, spot] == d - 1:
                        best = min(best, (int(d) + 1, Action(a)))   # moves, then a turn at most
            cost[c, target], action[c, target] = best
        for spot, face in spots:
            action[spot, target] = Action(face)   # facing elsewhere: turn towards the target
            cost[spot, target] = 1
    action.setflags(write=False)
    cost.setflags(write=False)
    return action, cost


def next_action(layout: Layout, cell: int, facing: int, target: int) -> int:
    """The action that brings a player at ``cell`` facing ``facing`` closer to using ``target``."""
    if layout.facing_cell[cell, facing] == target and layout.terrain[cell] == Terrain.FLOOR:
        return int(Action.INTERACT)
    return int(approach_table(layout)[0][cell, target])


def moves_away(layout: Layout, cell: int, other: int) -> list[int]:
    """The moves from ``cell`` that end on a free cell (not ``cell`` itself, not ``other``'s) farthest,
    in grid steps, from ``other``: how a player steps out of its partner's way. In NORTH, SOUTH,
    EAST, WEST order, so a seeded choice among them is reproducible; empty when no move is free."""
    ox, oy = layout.xy(other)
    gap = {}
    for a in MOVES:
        nxt = int(layout.move_table[cell, a])
        if nxt not in (cell, other):
            x, y = layout.xy(nxt)
            gap[int(a)] = abs(x - ox) + abs(y - oy)
    far = max(gap.values(), default=None)
    return [a for a, g in gap.items() if g == far]
