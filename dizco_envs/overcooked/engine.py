"""The batched Overcooked transition (reference "old dynamics"), in vectorized numpy.

One call advances every kitchen of an ``EngineState`` by one joint action, in the reference
order: interacts (player 0's, then player 1's, each seeing the other's result), then movement
with collisions, then environment effects (timestep, auto-cook on the third ingredient,
cooking). Work is done only on the kitchens a rule applies to, so a batch of one is cheap too.

Shapes: ``actions`` (B, 2) int; rewards (B, 2) per player (the team reward is their sum);
events (B, 2, len(EVENT_TYPES)) bool, in the reference event order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import (
    DISH_PICKUP_REWARD, DISPENSED, EVENT_INDEX, EVENT_TYPES, IDLE_TICK, MAX_INGREDIENTS, NUM_ACTIONS,
    NUM_PLAYERS, OBJ_NAMES, PLACEMENT_IN_POT_REW, SOUP_PICKUP_REWARD, Action, Obj, Terrain,
)
from .layouts import Layout
from .state import EngineState

# Plain ints for the hot path: reading an IntEnum member costs about a microsecond on CPython 3.11.
NONE, ONION, TOMATO, DISH, SOUP = (int(o) for o in Obj)
COUNTER, POT, SERVING = int(Terrain.COUNTER), int(Terrain.POT), int(Terrain.SERVING)
STAY, INTERACT = int(Action.STAY), int(Action.INTERACT)


@dataclass
class StepResult:
    sparse: np.ndarray                 # (B, 2) delivery reward earned by each player
    shaped: np.ndarray                 # (B, 2) standard shaped reward earned by each player
    events: np.ndarray | None = None   # (B, 2, E) bool, only when asked for

    @property
    def team_reward(self) -> np.ndarray:
        return self.sparse.sum(axis=1)


def _event_ids(prefix_by_obj: dict[int, str], suffix: str) -> np.ndarray:
    """Lookup Obj code -> event index for events named like 'onion_pickup' (-1 where none)."""
    table = np.full(len(Obj), -1, dtype=np.int64)
    for code, name in prefix_by_obj.items():
        key = suffix.format(name)
        if key in EVENT_INDEX:
            table[code] = EVENT_INDEX[key]
    return table


_PICKUP_EV = _event_ids(OBJ_NAMES, "{}_pickup")
_USEFUL_PICKUP_EV = _event_ids(OBJ_NAMES, "useful_{}_pickup")
_DROP_EV = _event_ids(OBJ_NAMES, "{}_drop")
_USEFUL_DROP_EV = _event_ids(OBJ_NAMES, "useful_{}_drop")
_POTTING_EV = {kind: _event_ids(OBJ_NAMES, kind + "_{}_potting")
               for kind in ("optimal", "viable", "catastrophic", "useless")}
_POTTING_EV["potting"] = _event_ids(OBJ_NAMES, "potting_{}")


class _PotSnapshot:
    """Pot states at the start of the step (the reference computes them once, before interacts)."""

    def __init__(self, layout: Layout, s: EngineState):
        cells = layout.pot_cells
        obj = s.obj[:, cells]
        tick = s.tick[:, cells]
        n = (s.ings[:, cells] != 0).sum(axis=2)
        soup = obj == SOUP
        idle = soup & (tick < 0)
        ready = soup & (tick >= layout.cook_time)
        cooking = soup & (tick >= 0) & ~ready
        partial = idle & (n >= 1) & (n < MAX_INGREDIENTS)
        full = cooking | ready | (idle & (n == MAX_INGREDIENTS))
        self.num_pots = len(cells)
        self.nonempty_for_dish = (ready | cooking | partial).sum(axis=1)   # (B,)
        self.num_full = full.sum(axis=1)                                   # (B,)


def _dish_pickup_useful(layout: Layout, s: EngineState, envs: np.ndarray, pots: _PotSnapshot) -> np.ndarray:
    """Reference ``is_dish_pickup_useful``: no dish on a counter and fewer held dishes than pots in use."""
    dishes_on_counters = (s.obj[envs][:, layout.counter_cells] == DISH).any(axis=1)
    held_dishes = (s.held[envs] == DISH).sum(axis=1)
    return ~dishes_on_counters & (held_dishes < pots.nonempty_for_dish[envs])


def _mark(events: np.ndarray | None, envs: np.ndarray, player: int, ids: np.ndarray, mask=None) -> None:
    if events is None:
        return
    if mask is not None:
        envs, ids = envs[mask], ids[mask]
    ok = ids >= 0
    events[envs[ok], player, ids[ok]] = True


def _log_useful(events, layout, s, envs, player, objs, pots, pickup: bool) -> None:
    """The reference's 'useful pickup/drop' events, judged on the state before the move."""
    if events is None or envs.size == 0:
        return
    other = s.held[envs, 1 - player]
    all_full = pots.num_full[envs] == pots.num_pots
    ingredient = (objs == ONION) | (objs == TOMATO)
    if pickup:
        useful = np.where(ingredient, ~(all_full & (other != DISH)), False)
        dish = objs == DISH
        if dish.any():
            useful[dish] = _dish_pickup_useful(layout, s, envs[dish], pots)
        _mark(events, envs, player, _USEFUL_PICKUP_EV[objs], useful)
    else:
        useful = np.where(ingredient, all_full & (other != DISH),
                          (objs == DISH) & (pots.num_full[envs] == 0) & (other != ONION))
        _mark(events, envs, player, _USEFUL_DROP_EV[objs], useful)


def _interact(layout: Layout, s: EngineState, player: int, envs: np.ndarray, pots: _PotSnapshot,
              sparse: np.ndarray, shaped: np.ndarray, events: np.ndarray | None) -> None:
    """Resolve INTERACT for one player in the kitchens ``envs`` (mutually exclusive cases)."""
    p = player
    cell = layout.facing_cell[s.pos[envs, p], s.facing[envs, p]]
    kind = layout.terrain[cell]
    hand = s.held[envs, p]
    here = s.obj[envs, cell]

    # Counter: put down into an empty cell, or pick up from a full one.
    on_counter = kind == COUNTER
    drop = on_counter & (hand != NONE) & (here == NONE)
    if drop.any():
        e, c = envs[drop], cell[drop]
        _mark(events, e, p, _DROP_EV[hand[drop]])
        _log_useful(events, layout, s, e, p, hand[drop].astype(np.int64), pots, pickup=False)
        s.obj[e, c], s.ings[e, c], s.tick[e, c] = s.held[e, p], s.held_ings[e, p], s.held_tick[e, p]
        s.held[e, p], s.held_ings[e, p], s.held_tick[e, p] = NONE, 0, IDLE_TICK
    take = on_counter & (hand == NONE) & (here != NONE)
    if take.any():
        e, c = envs[take], cell[take]
        _mark(events, e, p, _PICKUP_EV[here[take]])
        _log_useful(events, layout, s, e, p, here[take].astype(np.int64), pots, pickup=True)
        s.held[e, p], s.held_ings[e, p], s.held_tick[e, p] = s.obj[e, c], s.ings[e, c], s.tick[e, c]
        s.obj[e, c], s.ings[e, c], s.tick[e, c] = NONE, 0, IDLE_TICK

    # Dispensers hand out an item to an empty hand. The reference logs no event for tomatoes.
    item = DISPENSED[kind]
    fetch = (item != NONE) & (hand == NONE)
    if fetch.any():
        e, got = envs[fetch], item[fetch].astype(np.int64)
        logged = got != TOMATO
        _mark(events, e[logged], p, _PICKUP_EV[got[logged]])
        _log_useful(events, layout, s, e[logged], p, got[logged], pots, pickup=True)
        dish = got == DISH
        if dish.any():
            useful = _dish_pickup_useful(layout, s, e[dish], pots)
            shaped[e[dish][useful], p] += DISH_PICKUP_REWARD
        s.held[e, p] = got

    # Pot: a dish takes a ready soup; an ingredient goes into an idle pot that is not full.
    at_pot = kind == POT
    if at_pot.any():
        tick = s.tick[envs, cell]
        serve_up = at_pot & (hand == DISH) & (here == SOUP) & (tick >= layout.cook_time)
        if serve_up.any():
            e, c = envs[serve_up], cell[serve_up]
            _mark(events, e, p, _PICKUP_EV[np.full(e.size, SOUP)])
            s.held[e, p], s.held_ings[e, p], s.held_tick[e, p] = SOUP, s.ings[e, c], s.tick[e, c]
            s.obj[e, c], s.ings[e, c], s.tick[e, c] = NONE, 0, IDLE_TICK
            shaped[e, p] += SOUP_PICKUP_REWARD
        count = (s.ings[envs, cell] != 0).sum(axis=1)
        ingredient = (hand == ONION) | (hand == TOMATO)
        room = (here == NONE) | ((here == SOUP) & (tick < 0) & (count < MAX_INGREDIENTS))
        add = at_pot & ingredient & room
        if add.any():
            e, c, slot, what = envs[add], cell[add], count[add], hand[add].astype(np.int64)
            if events is not None:
                before = s.ings[e, c]
                no, nt = (before == ONION).sum(1), (before == TOMATO).sum(1)
                old_best = layout.best_value[no, nt]
                new_best = layout.best_value[no + (what == ONION), nt + (what == TOMATO)]
                _mark(events, e, p, _POTTING_EV["potting"][what])
                _mark(events, e, p, _POTTING_EV["optimal"][what], old_best == new_best)
                _mark(events, e, p, _POTTING_EV["viable"][what], new_best > 0)
                _mark(events, e, p, _POTTING_EV["catastrophic"][what], (old_best > 0) & (new_best == 0))
                _mark(events, e, p, _POTTING_EV["useless"][what], old_best == 0)
            s.ings[e, c, slot] = what
            s.obj[e, c] = SOUP
            s.held[e, p] = NONE
            shaped[e, p] += PLACEMENT_IN_POT_REW

    # Serving window: a soup is delivered, worth its order's value (0 if no order matches).
    deliver = (kind == SERVING) & (hand == SOUP)
    if deliver.any():
        e = envs[deliver]
        slots = s.held_ings[e, p]
        sparse[e, p] += layout.order_value[(slots == ONION).sum(1), (slots == TOMATO).sum(1)]
        _mark(events, e, p, np.full(e.size, EVENT_INDEX["soup_delivery"]))
        s.held[e, p], s.held_ings[e, p], s.held_tick[e, p] = NONE, 0, IDLE_TICK


def check_actions(actions: np.ndarray, num_envs: int) -> np.ndarray:
    """Validate a joint-action array; returns it as (B, 2) int64."""
    a = np.asarray(actions)
    if a.shape != (num_envs, NUM_PLAYERS):
        raise ValueError(f"actions must have shape ({num_envs}, {NUM_PLAYERS}), got {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.mod(a, 1) == 0):
            raise ValueError(f"actions must be integers in [0, {NUM_ACTIONS - 1}], got {a.dtype} values")
    a = a.astype(np.int64)
    if a.min(initial=0) < 0 or a.max(initial=0) >= NUM_ACTIONS:
        bad = a[(a < 0) | (a >= NUM_ACTIONS)][0]
        raise ValueError(f"action {bad} out of range; valid actions are 0..{NUM_ACTIONS - 1} "
                         f"({', '.join(x.name for x in Action)})")
    return a


def step(layout: Layout, s: EngineState, actions: np.ndarray, track_events: bool = False,
         validate: bool = True) -> StepResult:
    """Advance every kitchen of ``s`` in place by the joint ``actions`` (B, 2)."""
    b = s.num_envs
    a = check_actions(actions, b) if validate else actions
    sparse = np.zeros((b, NUM_PLAYERS), np.int64)
    shaped = np.zeros((b, NUM_PLAYERS), np.int64)
    events = np.zeros((b, NUM_PLAYERS, len(EVENT_TYPES)), bool) if track_events else None

    interacting = a == INTERACT
    if interacting.any():
        pots = _PotSnapshot(layout, s)
        for p in range(NUM_PLAYERS):
            envs = np.flatnonzero(interacting[:, p])
            if envs.size:
                _interact(layout, s, p, envs, pots, sparse, shaped, events)

    # Movement: each player steps onto floor if it can; a same-cell or swap collision undoes both.
    moves = a < INTERACT
    if moves.any():
        dest = layout.move_table[s.pos, np.minimum(a, STAY)]
        collide = (dest[:, 0] == dest[:, 1]) | ((dest[:, 0] == s.pos[:, 1]) & (dest[:, 1] == s.pos[:, 0]))
        np.copyto(s.pos, dest, where=~collide[:, None])
        np.copyto(s.facing, a, where=a < STAY)

    # Environment: time passes, a pot with its third ingredient starts cooking, cooking advances.
    s.timestep += 1
    cells = layout.pot_cells
    tick = s.tick[:, cells]
    soup = s.obj[:, cells] == SOUP
    full = (s.ings[:, cells, MAX_INGREDIENTS - 1] != 0)
    tick = np.where(soup & (tick < 0) & full, 0, tick)
    tick = np.where(soup & (tick >= 0) & (tick < layout.cook_time), tick + 1, tick)
    s.tick[:, cells] = tick
    return StepResult(sparse=sparse, shaped=shaped, events=events)
