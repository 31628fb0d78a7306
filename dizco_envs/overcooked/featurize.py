"""The reference "featurized" observation: overcooked_ai 1.1.0 ``featurize_state(state, mlam, num_pots=2)``.

Behaviour-cloning and PPO baselines trained on human data read this 96-number vector per
player, so it must match the reference exactly. Per player the reference builds 46 numbers
(``PLAYER_FEATURES`` below gives the columns); row ``i`` of the result is
``[own 46, partner 46, partner_xy - own_xy, own_xy]``.

Everything that depends only on where a player stands and faces (closest dispensers, pots,
walls) is precomputed per layout over the (cell, facing) motion states, so featurizing a
batch is a handful of gathers.

Reference conventions replicated here (each is pinned by the reference data in the tests):

- Distances are the reference ``MotionPlanner``'s: unit-cost actions over (position, facing)
  states, a blocked move turning in place, to any floor cell next to the target and facing
  it. The reference adds 1 for the final interact to every candidate alike, so it changes no
  choice and is left out. Ties go to the first target in the reference's list order
  (dispensers and pots row by row). The partner is ignored. Unreachable targets count as
  absent: deltas (0, 0) and the pot's "exists" flag 0.
- The planner comes from ``NO_COUNTERS_PARAMS`` (``counter_goals=[]``, what
  ``OvercookedEnv`` uses by default), so a counter is never a motion goal: items lying on
  counters never count as the closest onion/tomato/dish/soup, "closest soup" is always
  (0, 0) and "closest empty counter" always (0, 0). The closest-soup ingredient counts are
  therefore non-zero only for a soup the player holds.
- Holding the object kind itself gives deltas (0, 0) for that kind.
- Deltas are ``target - player`` as (dx, dy); a "wall" is any non-floor neighbour.
- A pot is "empty" only when nothing is in it; "full" means cooking, ready, or idle with 3
  ingredients; cook time left is 0 for an idle soup, else ``max(0, cook_time - tick)``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .constants import MAX_INGREDIENTS, NUM_PLAYERS, Obj, Terrain
from .layouts import Layout
from .state import EngineState

NUM_POTS = 2                       # pots encoded per player, closest first
POT_FEATURES = 10
PLAYER_FEATURES = 26 + NUM_POTS * POT_FEATURES   # 46 with two pots
FEATURES = NUM_PLAYERS * PLAYER_FEATURES + 4     # 96: + partner delta + own position
UNREACHABLE = np.iinfo(np.int64).max // 4

# Columns of one player's 46 features, in the reference's dict insertion order.
ORIENTATION = slice(0, 4)          # one-hot Direction
HELD = slice(4, 8)                 # one-hot in the reference order: onion, soup, dish, tomato
CLOSEST_ONION = slice(8, 10)
CLOSEST_TOMATO = slice(10, 12)
CLOSEST_DISH = slice(12, 14)
CLOSEST_SOUP = slice(14, 16)       # always (0, 0): soups lie on counters, never motion goals
SOUP_ONIONS, SOUP_TOMATOES = 16, 17
CLOSEST_SERVING = slice(18, 20)
CLOSEST_EMPTY_COUNTER = slice(20, 22)   # always (0, 0), for the same reason
POTS_START = 22                    # per pot: exists, is_empty, is_full, is_cooking, is_ready,
POT_STATE = slice(1, 8)            #   num_onions, num_tomatoes, cook_time_left, dx, dy
POT_DELTA = slice(8, 10)
WALLS = slice(POTS_START + NUM_POTS * POT_FEATURES, PLAYER_FEATURES)   # one per Direction

# Column of the held-object one-hot per Obj code (reference IDX_TO_OBJ = onion, soup, dish, tomato).
_HELD_COLUMN = np.full(len(Obj), -1, np.int64)
_HELD_COLUMN[[Obj.ONION, Obj.SOUP, Obj.DISH, Obj.TOMATO]] = np.arange(4) + HELD.start


@dataclass(frozen=True)
class FeatureTables:
    """Per-layout lookups indexed by motion state ``node = cell * 4 + facing``.

    ``goal_dist`` keeps counters too (a scripted player may want to reach them); the
    featurizer itself never uses them, as the reference's planner cannot.
    """

    goal_dist: np.ndarray   # (N*4, N) actions until facing cell from a floor neighbour; UNREACHABLE if never
    static: np.ndarray      # (N*4, 46) float32 features that depend only on the motion state
    pot_index: np.ndarray   # (N*4, NUM_POTS) index into layout.pot_cells of the closest pots, -1 if none


def motion_distances(layout: Layout) -> np.ndarray:
    """(N*4, N*4) fewest actions between (cell, facing) states, by breadth-first layers.

    A move action goes to the neighbour if it is floor and always turns the player; STAY and
    INTERACT change nothing, so they never shorten a path.
    """
    n = layout.num_cells
    m = 4 * n
    step = np.zeros((m, m), dtype=np.float32)   # 0/1 adjacency; float so the products use BLAS
    nodes = np.arange(m)
    for d in range(4):
        step[nodes, layout.move_table[nodes // 4, d] * 4 + d] = 1
    dist = np.full((m, m), UNREACHABLE, dtype=np.int64)
    reached = np.eye(m, dtype=bool)
    dist[reached] = 0
    for k in range(1, m):
        grown = reached | (reached.astype(np.float32) @ step > 0)
        new = grown & ~reached
        if not new.any():
            break
        dist[new] = k
        reached = grown
    return dist


def _goal_distances(layout: Layout, dist: np.ndarray) -> np.ndarray:
    """(N*4, N) distance from each motion state to stand next to and face each non-floor cell."""
    n = layout.num_cells
    goal = np.full((4 * n, n), UNREACHABLE, dtype=np.int64)
    for cell in np.flatnonzero(layout.terrain == Terrain.FLOOR):
        for d in range(4):
            target = layout.facing_cell[cell, d]
            if layout.terrain[target] != Terrain.FLOOR:
                goal[:, target] = np.minimum(goal[:, target], dist[:, cell * 4 + d])
    return goal


def _closest(goal_dist: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N*4,) the first of ``targets`` (in their order) at least distance, -1 if none is reachable."""
    if targets.size == 0:
        return np.full(goal_dist.shape[0], -1, np.int64)
    d = goal_dist[:, targets]
    best = targets[np.argmin(d, axis=1)]   # argmin keeps the first of equals, like the reference loop
    return np.where(d.min(axis=1) < UNREACHABLE, best, -1)


@functools.lru_cache(maxsize=None)
def feature_tables(layout: Layout) -> FeatureTables:
    """The per-layout tables, computed once per Layout object (layouts are immutable)."""
    n, h = layout.num_cells, layout.height
    goal = _goal_distances(layout, motion_distances(layout))
    nodes = np.arange(4 * n)
    cell, facing = nodes // 4, nodes % 4
    xy = np.stack(np.divmod(cell, h), axis=1)
    static = np.zeros((4 * n, PLAYER_FEATURES), np.float32)
    static[nodes, ORIENTATION.start + facing] = 1

    def put_delta(cols: slice, target: np.ndarray) -> None:
        ok = target >= 0
        static[ok, cols] = np.stack(np.divmod(target[ok], h), axis=1) - xy[ok]

    put_delta(CLOSEST_ONION, _closest(goal, layout.cells_of(Terrain.ONION_DISPENSER)))
    put_delta(CLOSEST_TOMATO, _closest(goal, layout.cells_of(Terrain.TOMATO_DISPENSER)))
    put_delta(CLOSEST_DISH, _closest(goal, layout.cells_of(Terrain.DISH_DISPENSER)))
    put_delta(CLOSEST_SERVING, _closest(goal, layout.cells_of(Terrain.SERVING)))

    # Closest pots: the reference takes the closest, removes it from the list, repeats.
    pots = layout.pot_cells
    pot_index = np.full((4 * n, NUM_POTS), -1, np.int64)
    if pots.size:
        d = goal[:, pots]
        order = np.argsort(d, axis=1, kind="stable")[:, :NUM_POTS]
        reachable = np.take_along_axis(d, order, axis=1) < UNREACHABLE
        pot_index[:, :order.shape[1]] = np.where(reachable, order, -1)
    for j in range(NUM_POTS if pots.size else 0):
        base = POTS_START + j * POT_FEATURES
        ok = pot_index[:, j] >= 0
        static[ok, base] = 1
        put_delta(slice(base + POT_DELTA.start, base + POT_DELTA.stop),
                  np.where(ok, pots[np.maximum(pot_index[:, j], 0)], -1))

    for d in range(4):
        static[nodes, WALLS.start + d] = layout.terrain[layout.facing_cell[cell, d]] != Terrain.FLOOR
    for a in (goal, static, pot_index):
        a.setflags(write=False)
    return FeatureTables(goal_dist=goal, static=static, pot_index=pot_index)


def _pot_states(layout: Layout, s: EngineState) -> np.ndarray:
    """(B, P, 7) per pot: is_empty, is_full, is_cooking, is_ready, onions, tomatoes, cook time left."""
    cells = layout.pot_cells
    soup = s.obj[:, cells] == Obj.SOUP
    tick = s.tick[:, cells]
    ings = s.ings[:, cells]
    started = soup & (tick >= 0)
    ready = started & (tick >= layout.cook_time)
    cooking = started & ~ready
    count = (ings != 0).sum(axis=2)
    full = cooking | ready | (soup & (tick < 0) & (count == MAX_INGREDIENTS))
    left = np.where(started, np.maximum(layout.cook_time - tick, 0), 0)
    return np.stack([~soup, full, cooking, ready, (ings == Obj.ONION).sum(axis=2),
                     (ings == Obj.TOMATO).sum(axis=2), left], axis=2).astype(np.float32)


def featurize(layout: Layout, s: EngineState) -> np.ndarray:
    """(B, 2, 96) float32: row [b, i] is the reference ``featurize_state(state_b, mlam)[i]``."""
    tables = feature_tables(layout)
    b = s.num_envs
    node = s.pos * 4 + s.facing                                     # (B, 2)
    own = tables.static[node]                                       # (B, 2, 46), a fresh copy
    held = s.held.astype(np.int64)
    has = held != Obj.NONE
    bi, pi = np.nonzero(has)
    own[bi, pi, _HELD_COLUMN[held[bi, pi]]] = 1
    for code, cols in ((Obj.ONION, CLOSEST_ONION), (Obj.TOMATO, CLOSEST_TOMATO), (Obj.DISH, CLOSEST_DISH)):
        own[..., cols] *= (held != code)[..., None]
    soup = held == Obj.SOUP
    own[..., SOUP_ONIONS] = soup * (s.held_ings == Obj.ONION).sum(axis=2)
    own[..., SOUP_TOMATOES] = soup * (s.held_ings == Obj.TOMATO).sum(axis=2)

    if layout.pot_cells.size:
        pots = _pot_states(layout, s)                               # (B, P, 7)
        idx = tables.pot_index[node]                                # (B, 2, NUM_POTS)
        gathered = pots[np.arange(b)[:, None, None], np.maximum(idx, 0)] * (idx >= 0)[..., None]
        for j in range(NUM_POTS):
            base = POTS_START + j * POT_FEATURES
            own[..., base + POT_STATE.start:base + POT_STATE.stop] = gathered[:, :, j]

    xy = np.stack(np.divmod(s.pos, layout.height), axis=2).astype(np.float32)   # (B, 2, 2)
    out = np.empty((b, NUM_PLAYERS, FEATURES), np.float32)
    out[..., :PLAYER_FEATURES] = own
    out[..., PLAYER_FEATURES:2 * PLAYER_FEATURES] = own[:, ::-1]
    out[..., 2 * PLAYER_FEATURES:2 * PLAYER_FEATURES + 2] = xy[:, ::-1] - xy
    out[..., 2 * PLAYER_FEATURES + 2:] = xy
    return out
