"""The transition and the lossless encoding as compiled loops over kitchens (numba).

This is the one implementation of the rules: ``engine.step`` and ``lossless.encode_lossless``
call these kernels for a batch of any size, a single PettingZoo env being a batch of one.
Compiled loops beat vectorized masks both for one kitchen (no per-op numpy overhead) and
for thousands (one pass, no temporaries). Without numba the same functions run as plain
Python: correct, slow. Compiled code is cached on disk, so only the first import compiles.

The rules, per kitchen, in the reference order: pot states are snapshotted; player 0's
INTERACT, then player 1's (each sees the other's result); movement with collisions (a
same-cell or swap collision keeps both players in place, turns still happen); time passes,
a pot holding its third ingredient starts cooking and every cooking soup advances one tick.
"""
from __future__ import annotations

try:
    from numba import njit
except ImportError:   # pragma: no cover - numba is a dependency; this keeps the rules runnable
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda f: f)

from .constants import (
    DISH_PICKUP_REWARD, EVENT_INDEX, MAX_INGREDIENTS, PLACEMENT_IN_POT_REW, SOUP_PICKUP_REWARD,
    URGENCY_STEPS, Action, Obj, Terrain,
)

# Module-level ints are compile-time constants for numba.
NONE, ONION, TOMATO, DISH, SOUP = (int(o) for o in Obj)
FLOOR, COUNTER, POT, ONION_DISP, TOMATO_DISP, DISH_DISP, SERVING = (int(t) for t in Terrain)
STAY, INTERACT = int(Action.STAY), int(Action.INTERACT)
IDLE = -1
EV = {k: int(v) for k, v in EVENT_INDEX.items()}
EV_ONION_PICKUP, EV_USEFUL_ONION_PICKUP = EV["onion_pickup"], EV["useful_onion_pickup"]
EV_TOMATO_PICKUP, EV_USEFUL_TOMATO_PICKUP = EV["tomato_pickup"], EV["useful_tomato_pickup"]
EV_DISH_PICKUP, EV_USEFUL_DISH_PICKUP = EV["dish_pickup"], EV["useful_dish_pickup"]
EV_SOUP_PICKUP, EV_SOUP_DELIVERY = EV["soup_pickup"], EV["soup_delivery"]
EV_ONION_DROP, EV_USEFUL_ONION_DROP = EV["onion_drop"], EV["useful_onion_drop"]
EV_TOMATO_DROP, EV_USEFUL_TOMATO_DROP = EV["tomato_drop"], EV["useful_tomato_drop"]
EV_DISH_DROP, EV_USEFUL_DISH_DROP, EV_SOUP_DROP = EV["dish_drop"], EV["useful_dish_drop"], EV["soup_drop"]
EV_POTTING_ONION, EV_POTTING_TOMATO = EV["potting_onion"], EV["potting_tomato"]
EV_OPTIMAL_ONION, EV_OPTIMAL_TOMATO = EV["optimal_onion_potting"], EV["optimal_tomato_potting"]
EV_VIABLE_ONION, EV_VIABLE_TOMATO = EV["viable_onion_potting"], EV["viable_tomato_potting"]
EV_CATASTROPHIC_ONION, EV_CATASTROPHIC_TOMATO = EV["catastrophic_onion_potting"], EV["catastrophic_tomato_potting"]
EV_USELESS_ONION, EV_USELESS_TOMATO = EV["useless_onion_potting"], EV["useless_tomato_potting"]
N_SLOTS = MAX_INGREDIENTS
R_POT, R_DISH, R_SOUP = PLACEMENT_IN_POT_REW, DISH_PICKUP_REWARD, SOUP_PICKUP_REWARD
URGENCY = URGENCY_STEPS


@njit(cache=True)
def _count(slots, what):
    n = 0
    for k in range(N_SLOTS):
        if slots[k] == what:
            n += 1
    return n


@njit(cache=True)
def _filled(slots):
    n = 0
    for k in range(N_SLOTS):
        if slots[k] != NONE:
            n += 1
    return n


@njit(cache=True)
def _dish_pickup_useful(b, obj, held, counter_cells, nonempty_for_dish):
    for c in counter_cells:
        if obj[b, c] == DISH:
            return False
    dishes = 0
    for p in range(2):
        if held[b, p] == DISH:
            dishes += 1
    return dishes < nonempty_for_dish


@njit(cache=True)
def _log_pickup(ev, track, b, p, what, obj, held, counter_cells, all_full, nonempty_for_dish):
    """Reference log_object_pickup: the pickup event, and 'useful' judged before the pickup."""
    if not track:
        return
    other = held[b, 1 - p]
    if what == ONION or what == TOMATO:
        ev[b, p, EV_ONION_PICKUP if what == ONION else EV_TOMATO_PICKUP] = True
        if not (all_full and other != DISH):
            ev[b, p, EV_USEFUL_ONION_PICKUP if what == ONION else EV_USEFUL_TOMATO_PICKUP] = True
    elif what == DISH:
        ev[b, p, EV_DISH_PICKUP] = True
        if _dish_pickup_useful(b, obj, held, counter_cells, nonempty_for_dish):
            ev[b, p, EV_USEFUL_DISH_PICKUP] = True
    elif what == SOUP:
        ev[b, p, EV_SOUP_PICKUP] = True


@njit(cache=True)
def _log_drop(ev, track, b, p, what, held, all_full, num_full):
    if not track:
        return
    other = held[b, 1 - p]
    if what == ONION or what == TOMATO:
        ev[b, p, EV_ONION_DROP if what == ONION else EV_TOMATO_DROP] = True
        if all_full and other != DISH:
            ev[b, p, EV_USEFUL_ONION_DROP if what == ONION else EV_USEFUL_TOMATO_DROP] = True
    elif what == DISH:
        ev[b, p, EV_DISH_DROP] = True
        if num_full == 0 and other != ONION:
            ev[b, p, EV_USEFUL_DISH_DROP] = True
    elif what == SOUP:
        ev[b, p, EV_SOUP_DROP] = True


@njit(cache=True)
def step_kernel(terrain, facing_cell, move_table, order_value, best_value, pot_cells, counter_cells,
                cook_time, pos, facing, held, held_ings, held_tick, obj, ings, tick, timestep,
                actions, sparse, shaped, ev, track):
    """Advance every kitchen in place; rewards and events are written into the given arrays."""
    nb = pos.shape[0]
    for b in range(nb):
        a0, a1 = actions[b, 0], actions[b, 1]
        if a0 == INTERACT or a1 == INTERACT:
            # Pot states before any interact (the reference computes them once per step).
            nonempty_for_dish = 0
            num_full = 0
            for c in pot_cells:
                if obj[b, c] == SOUP:
                    t, n = tick[b, c], _filled(ings[b, c])
                    idle = t < 0
                    if not idle or n == N_SLOTS:
                        num_full += 1
                    if not idle or (n >= 1 and n < N_SLOTS):
                        nonempty_for_dish += 1
            all_full = num_full == pot_cells.shape[0]
            for p in range(2):
                if actions[b, p] != INTERACT:
                    continue
                c = facing_cell[pos[b, p], facing[b, p]]
                kind = terrain[c]
                hand = held[b, p]
                if kind == COUNTER:
                    if hand != NONE and obj[b, c] == NONE:
                        _log_drop(ev, track, b, p, hand, held, all_full, num_full)
                        obj[b, c], tick[b, c] = hand, held_tick[b, p]
                        ings[b, c, :] = held_ings[b, p, :]
                        held[b, p], held_tick[b, p] = NONE, IDLE
                        held_ings[b, p, :] = 0
                    elif hand == NONE and obj[b, c] != NONE:
                        _log_pickup(ev, track, b, p, obj[b, c], obj, held, counter_cells, all_full,
                                    nonempty_for_dish)
                        held[b, p], held_tick[b, p] = obj[b, c], tick[b, c]
                        held_ings[b, p, :] = ings[b, c, :]
                        obj[b, c], tick[b, c] = NONE, IDLE
                        ings[b, c, :] = 0
                elif kind == ONION_DISP or kind == TOMATO_DISP or kind == DISH_DISP:
                    if hand == NONE:
                        item = ONION if kind == ONION_DISP else (TOMATO if kind == TOMATO_DISP else DISH)
                        if item != TOMATO:   # the reference logs no event for a dispensed tomato
                            _log_pickup(ev, track, b, p, item, obj, held, counter_cells, all_full,
                                        nonempty_for_dish)
                        if item == DISH and _dish_pickup_useful(b, obj, held, counter_cells, nonempty_for_dish):
                            shaped[b, p] += R_DISH
                        held[b, p] = item
                elif kind == POT:
                    here = obj[b, c]
                    if hand == DISH and here == SOUP and tick[b, c] >= cook_time:
                        _log_pickup(ev, track, b, p, SOUP, obj, held, counter_cells, all_full, nonempty_for_dish)
                        held[b, p], held_tick[b, p] = SOUP, tick[b, c]
                        held_ings[b, p, :] = ings[b, c, :]
                        obj[b, c], tick[b, c] = NONE, IDLE
                        ings[b, c, :] = 0
                        shaped[b, p] += R_SOUP
                    elif hand == ONION or hand == TOMATO:
                        n = _filled(ings[b, c])
                        if here == NONE or (here == SOUP and tick[b, c] < 0 and n < N_SLOTS):
                            if track:
                                no, nt = _count(ings[b, c], ONION), _count(ings[b, c], TOMATO)
                                old = best_value[no, nt]
                                new = best_value[no + (hand == ONION), nt + (hand == TOMATO)]
                                onion = hand == ONION
                                ev[b, p, EV_POTTING_ONION if onion else EV_POTTING_TOMATO] = True
                                if old == new:
                                    ev[b, p, EV_OPTIMAL_ONION if onion else EV_OPTIMAL_TOMATO] = True
                                if new > 0:
                                    ev[b, p, EV_VIABLE_ONION if onion else EV_VIABLE_TOMATO] = True
                                if old > 0 and new == 0:
                                    ev[b, p, EV_CATASTROPHIC_ONION if onion else EV_CATASTROPHIC_TOMATO] = True
                                if old == 0:
                                    ev[b, p, EV_USELESS_ONION if onion else EV_USELESS_TOMATO] = True
                            ings[b, c, n] = hand
                            obj[b, c] = SOUP
                            held[b, p] = NONE
                            shaped[b, p] += R_POT
                elif kind == SERVING and hand == SOUP:
                    slots = held_ings[b, p]
                    sparse[b, p] += order_value[_count(slots, ONION), _count(slots, TOMATO)]
                    if track:
                        ev[b, p, EV_SOUP_DELIVERY] = True
                    held[b, p], held_tick[b, p] = NONE, IDLE
                    held_ings[b, p, :] = 0
        # Movement: onto floor if possible; a same-cell or swap collision keeps both in place.
        if a0 < INTERACT or a1 < INTERACT:
            p0, p1 = pos[b, 0], pos[b, 1]
            d0 = move_table[p0, a0] if a0 < INTERACT else p0
            d1 = move_table[p1, a1] if a1 < INTERACT else p1
            if not (d0 == d1 or (d0 == p1 and d1 == p0)):
                pos[b, 0], pos[b, 1] = d0, d1
            if a0 < STAY:
                facing[b, 0] = a0
            if a1 < STAY:
                facing[b, 1] = a1
        # Environment: time passes; a full idle pot starts cooking; cooking advances.
        timestep[b] += 1
        for c in pot_cells:
            if obj[b, c] == SOUP:
                t = tick[b, c]
                if t < 0 and ings[b, c, N_SLOTS - 1] != NONE:
                    t = 0
                if t >= 0 and t < cook_time:
                    t += 1
                tick[b, c] = t


@njit(cache=True)
def _soup_planes(out, b, c, slots, t, in_pot, cook_time, ch_onion_pot, ch_onion_soup, ch_left, ch_done):
    no, nt = _count(slots, ONION), _count(slots, TOMATO)
    if in_pot and t < 0:
        out[b, c, ch_onion_pot] = no
        out[b, c, ch_onion_pot + 1] = nt
        return
    out[b, c, ch_onion_soup] = no
    out[b, c, ch_onion_soup + 1] = nt
    if in_pot:
        out[b, c, ch_left] = cook_time - t
        if t >= cook_time:
            out[b, c, ch_done] = 1
    else:
        out[b, c, ch_done] = 1


@njit(cache=True)
def encode_kernel(terrain, base, cook_time, horizon, pos, facing, held, held_ings, obj, ings, tick,
                  timestep, item_channel, out):
    """Fill ``out`` (B, 2, N, 26) with both seats' lossless planes (ego first)."""
    nb, n, nch = pos.shape[0], base.shape[0], base.shape[1]
    for b in range(nb):
        common = out[b, 0]
        common[:, :] = base
        for c in range(n):
            o = obj[b, c]
            if o == SOUP:
                _soup_planes(out[:, 0], b, c, ings[b, c], tick[b, c], terrain[c] == POT, cook_time, 16, 18, 20, 21)
            elif o != NONE:
                common[c, item_channel[o]] = 1
        for p in range(2):
            h = held[b, p]
            if h == SOUP:
                _soup_planes(out[:, 0], b, pos[b, p], held_ings[b, p], cook_time, False, cook_time, 16, 18, 20, 21)
            elif h != NONE:
                common[pos[b, p], item_channel[h]] = 1
        if horizon - timestep[b] < URGENCY:
            common[:, nch - 1] = 1
        out[b, 1] = common
        for ego in range(2):
            for k in range(2):
                who = ego if k == 0 else 1 - ego
                out[b, ego, pos[b, who], k] = 1
                out[b, ego, pos[b, who], 2 + 4 * k + facing[b, who]] = 1


@njit(cache=True)
def step_encode_kernel(terrain, facing_cell, move_table, order_value, best_value, pot_cells, counter_cells,
                       cook_time, pos, facing, held, held_ings, held_tick, obj, ings, tick, timestep,
                       actions, sparse, shaped, ev, track, base, horizon, item_channel, out):
    """``step_kernel`` then ``encode_kernel`` in one call: a single env pays one dispatch per step.

    Returns whether any event fired (so the caller skips building event names when none did).
    """
    sparse[:] = 0
    shaped[:] = 0
    if track:
        ev[:] = False
    step_kernel(terrain, facing_cell, move_table, order_value, best_value, pot_cells, counter_cells,
                cook_time, pos, facing, held, held_ings, held_tick, obj, ings, tick, timestep,
                actions, sparse, shaped, ev, track)
    encode_kernel(terrain, base, cook_time, horizon, pos, facing, held, held_ings, obj, ings, tick,
                  timestep, item_channel, out)
    if track:
        for b in range(ev.shape[0]):
            for p in range(2):
                for e in range(ev.shape[2]):
                    if ev[b, p, e]:
                        return True
    return False
