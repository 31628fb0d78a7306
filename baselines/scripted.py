"""Scripted partners with distinct, recognisable styles, written against the kitchen state.

Why: zero-shot coordination is measured against partners the agent never trained with; a few
hand-written styles (onion cook, tomato cook, dish runner, counter passer, lazy, noisy) are
cheap, reproducible and clearly different partners.

A policy decodes its lossless observation (``dizco_envs.overcooked.decode``: the ego is player 0
of the decoded state) and, per kitchen, picks a cell to use. Holding something: a soup goes to
the serving window, a dish to the soup nearest to done, an ingredient to the fullest pot that
still leads to an order (a pot of onions gets onions where orders are pure), else onto the
nearest free counter; a counter passer drops items on a central counter when that is much
shorter than walking round. Empty hands: the style's task priorities, each counting what the
partner already carries, taking items left on counters before new ones from dispensers.

Steering uses ``navigation.approach_table`` (per-layout tables: ``scripted_kitchen``). A partner
in the way is walked round when that is short; otherwise the player waits a random few steps (a
steady style: always ``STEADY_WAIT``), then goes round the long way. After a collision it steps
aside at random, so two players never lock each other in. A yielding style with nothing to do
also steps out of the way of a partner stuck beside it.

A ``ScriptedPolicy`` keeps memory per row (kitchen k is row k until ``reset()``), so each seat
needs its own instance; ``seed(seed)`` makes its random choices reproducible.
"""
from __future__ import annotations

import functools

import numpy as np

from dizco_envs.overcooked.constants import MAX_INGREDIENTS, MOVES, NUM_ACTIONS, Action, Obj, Terrain
from dizco_envs.overcooked.decode import decode_lossless
from dizco_envs.overcooked.layouts import Layout, load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS
from dizco_envs.overcooked.navigation import UNREACHABLE, moves_away
from dizco_envs.overcooked.observations import ObsType
from dizco_envs.overcooked.state import EngineState

from .policy import PolicyBase
from .scripted_kitchen import kitchen_tables
from .scripted_styles import SCRIPTED_STYLES, ScriptedStyle, Task

PASS_MARGIN = 4           # pass an item when the counter is at least this many steps closer than its use
PASS_PATIENCE = 15        # steps a passer leaves its passed item to the partner before using it itself
DETOUR_SLACK = 2          # go round a partner in the way when that costs at most this many extra steps
MAX_WAIT = 3              # otherwise wait up to this many steps (drawn at random) for it to move...
STEADY_WAIT = 2           # ...or exactly this many, for a steady style (no random draws)
DETOUR_COMMIT = 3         # ...then go round the long way, until this many steps after it moved
PARKED_STEPS = 5          # a partner this long on one cell is parked: use other dispensers and pots
YIELD_STEPS = 3           # an idle yielding player steps away from a partner this long beside it
EGO, PARTNER = 0, 1
STAY, INTERACT = int(Action.STAY), int(Action.INTERACT)
_INGREDIENT_DELTA = {Obj.ONION: (1, 0), Obj.TOMATO: (0, 1)}


class _Memory:
    """What a policy remembers per kitchen (row) between steps."""

    def __init__(self, rows: int, cells: int):
        z = functools.partial(np.zeros, rows, np.int64)
        self.step, self.idle_left = z(), z()            # steps since reset; steps left idle
        self.passed_at = np.full((rows, cells), -PASS_PATIENCE - 1, np.int64)   # when it passed onto a cell
        self.from_counter = np.zeros(rows, bool)         # the held item came off a counter: don't pass it back
        self.last_pos, self.last_moved = z(), np.zeros(rows, bool)   # to notice collisions
        self.blocked_steps, self.patience = z(), z()    # steps waited / to wait for the partner to move
        self.detour_cell, self.detour_left = z(), z()   # a long detour round the partner, and its steps left
        self.partner_pos, self.partner_still = z(), z()  # the partner's cell, and steps it has stayed there


class ScriptedPolicy(PolicyBase):
    """A scripted player of one ``ScriptedStyle`` on one layout (lossless observations)."""

    obs_type = ObsType.LOSSLESS

    def __init__(self, style: ScriptedStyle, layout: str | Layout, seed: int = 0):
        self.style = style
        self.layout = load_layout(layout) if isinstance(layout, str) else layout
        self.name = f"scripted_{style.name}"   # the name the policy registry lists it under
        self.obs_shape = (self.layout.width, self.layout.height, NUM_CHANNELS)
        self._kitchen = kitchen_tables(self.layout)
        self._destination = {Obj.SOUP: lambda s, b: self._nearest(s, b, self._kitchen.serving),
                             Obj.DISH: self._pot_for_dish, Obj.ONION: self._pot_for_ingredient,
                             Obj.TOMATO: self._pot_for_ingredient}
        self._task = {Task.FETCH_SOUP: lambda s, b: self._nearest(s, b, self._counter_items(s, b, Obj.SOUP)),
                      Task.FILL: self._ingredient_source, Task.PLATE: self._dish_source}
        self._memory: _Memory | None = None
        self.seed(seed)

    def seed(self, seed: int) -> None:
        """Restart the random stream: the same seed and observations give the same actions."""
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self._memory = None

    def act_batch(self, observations: np.ndarray, only: np.ndarray | None = None) -> np.ndarray:
        """Actions for every row; with ``only``, just those kitchens are planned (others get STAY).

        ``only`` lets a population give this player a few of many kitchens while row k stays
        kitchen k for the per-row memory (planning is a Python loop, so skipping rows matters).
        """
        obs = self._check(observations, batched=True)
        rows = np.arange(len(obs)) if only is None else np.asarray(only, np.int64)
        s = decode_lossless(self.layout, obs[rows])
        if self._memory is None or len(self._memory.step) != len(obs):
            self._memory = _Memory(len(obs), self.layout.num_cells)
        out = np.full(len(obs), STAY, np.int64)
        full = EngineState.empty(len(obs), self.layout.num_cells)
        full.assign(rows, s)
        for b in rows:
            out[b] = self._act_row(full, int(b))
        self._memory.step[rows] += 1
        return out

    def overridden(self, actions: np.ndarray, rows: np.ndarray) -> None:
        """In ``rows`` another controller played ``actions`` instead of this policy's last ones.

        Why: an expert that labels the states a learner visits (DAgger) plans every kitchen but
        acts in few; its collision check must judge the move that was made, or each overridden
        step would look like a collision and the next label would be a random step aside.
        """
        if self._memory is None:
            return
        mem, lay = self._memory, self.layout
        for b, a in zip(np.asarray(rows, np.int64), np.asarray(actions, np.int64)):
            cell = int(mem.last_pos[b])
            mem.last_moved[b] = a < STAY and lay.move_table[cell, a] != cell

    # -- one kitchen ---------------------------------------------------------------------------

    def _act_row(self, s: EngineState, b: int) -> int:
        style, rng, mem = self.style, self._rng, self._memory
        cell = int(s.pos[b, EGO])
        collided = mem.last_moved[b] and mem.last_pos[b] == cell
        mem.last_pos[b], mem.last_moved[b] = cell, False
        still = mem.partner_pos[b] == s.pos[b, PARTNER]
        mem.partner_pos[b], mem.partner_still[b] = s.pos[b, PARTNER], mem.partner_still[b] + 1 if still else 0
        if s.held[b, EGO] == Obj.NONE:
            mem.from_counter[b] = False
        if mem.idle_left[b] > 0:
            mem.idle_left[b] -= 1
            return STAY
        if style.idle_start_prob and rng.random() < style.idle_start_prob:
            lo, hi = style.idle_steps
            mem.idle_left[b] = rng.integers(lo, hi + 1) - 1
            return STAY
        if style.random_action_prob and rng.random() < style.random_action_prob:
            return int(rng.integers(NUM_ACTIONS))
        if collided:
            return self._step_aside(s, b)
        plan = self._target(s, b)
        if plan is None:
            return self._make_way(s, b) if style.yields else STAY
        return self._steer(s, b, *plan)

    def _target(self, s: EngineState, b: int) -> tuple[int, bool] | None:
        """(cell to use, whether that is a pass onto a counter), or None when nothing is worth doing."""
        held = Obj(int(s.held[b, EGO]))
        if held == Obj.NONE:
            sources = (self._task[task](s, b) for task in self.style.priorities)
            return next(((src, False) for src in sources if src is not None), None)
        dest = self._destination[held](s, b)
        if self.style.passes_items and held != Obj.SOUP and not self._memory.from_counter[b]:
            counter = self._pass_counter(s, b, dest)
            if counter is not None:
                return counter, True
        return None if dest is None else (dest, False)

    def _steer(self, s: EngineState, b: int, target: int, passing: bool) -> int:
        lay, k, mem = self.layout, self._kitchen, self._memory
        cell, other = int(s.pos[b, EGO]), int(s.pos[b, PARTNER])
        if lay.facing_cell[cell, s.facing[b, EGO]] == target:
            held = s.held[b, EGO]
            if held == Obj.DISH and lay.terrain[target] == Terrain.POT and s.tick[b, target] < lay.cook_time:
                return STAY                     # wait at the pot for the soup to be done
            if passing:
                mem.passed_at[b, target] = mem.step[b]
            if held == Obj.NONE and lay.terrain[target] == Terrain.COUNTER:
                mem.from_counter[b] = True
            return INTERACT
        if k.cost[cell, target] >= UNREACHABLE:
            return STAY
        a = int(k.action[cell, target])
        if mem.detour_left[b] > 0:              # keep to a detour while the partner is still there
            mem.detour_left[b] -= int(other != mem.detour_cell[b])
            a = self._detour(s, b, target, int(mem.detour_cell[b]), default=a)
        if a < STAY and lay.move_table[cell, a] == other:
            a = self._blocked(s, b, target)
        else:
            mem.blocked_steps[b] = 0
        mem.last_moved[b] = a < STAY and lay.move_table[cell, a] != cell
        return a

    def _blocked(self, s: EngineState, b: int, target: int) -> int:
        """The partner stands on the next cell: go round if that is short, else wait, then go round."""
        k, mem, rng = self._kitchen, self._memory, self._rng
        cell, other = int(s.pos[b, EGO]), int(s.pos[b, PARTNER])
        around = k.detour_distances(target, other)[cell]
        if around < UNREACHABLE and around + 1 <= k.cost[cell, target] + DETOUR_SLACK:
            return self._detour(s, b, target, other, default=STAY)
        if mem.blocked_steps[b] == 0:
            mem.patience[b] = STEADY_WAIT if self.style.steady else rng.integers(1, MAX_WAIT + 1)
        if mem.blocked_steps[b] < mem.patience[b]:
            mem.blocked_steps[b] += 1
            return STAY
        mem.blocked_steps[b] = 0
        if around >= UNREACHABLE:
            return self._step_aside(s, b)
        mem.detour_cell[b], mem.detour_left[b] = other, DETOUR_COMMIT
        return self._detour(s, b, target, other, default=STAY)

    def _detour(self, s: EngineState, b: int, target: int, blocked: int, default: int) -> int:
        """The first move of a shortest path to ``target`` that avoids ``blocked`` (else ``default``)."""
        lay = self.layout
        cell = int(s.pos[b, EGO])
        dist = self._kitchen.detour_distances(target, blocked)
        if dist[cell] >= UNREACHABLE or dist[cell] == 0:
            return default
        for a in MOVES:
            nxt = lay.move_table[cell, a]
            if nxt != cell and dist[nxt] == dist[cell] - 1:
                return int(a)
        return default

    def _make_way(self, s: EngineState, b: int) -> int:
        """Idle: STAY, unless the partner has stood beside it YIELD_STEPS: then a free move away from it."""
        lay = self.layout
        cell, other = int(s.pos[b, EGO]), int(s.pos[b, PARTNER])
        if self._memory.partner_still[b] < YIELD_STEPS or other not in lay.move_table[cell, list(MOVES)]:
            return STAY
        away = moves_away(lay, cell, other)
        return int(self._rng.choice(away)) if away else STAY

    def _step_aside(self, s: EngineState, b: int) -> int:
        """A random free move, or waiting: breaks collisions and blocked corridors."""
        cell, other = int(s.pos[b, EGO]), int(s.pos[b, PARTNER])
        free = [int(a) for a in MOVES if self.layout.move_table[cell, a] not in (cell, other)]
        return int(self._rng.choice(free + [STAY]))

    # -- where to bring what is held -----------------------------------------------------------

    def _nearest(self, s: EngineState, b: int, cells) -> int | None:
        """The cheapest of ``cells`` to use, leaving out those only usable from a parked partner's cell."""
        cells = np.asarray(cells, np.int64)
        if self._memory.partner_still[b] >= PARKED_STEPS:
            cells = cells[self._kitchen.only_spot[cells] != s.pos[b, PARTNER]]
        if cells.size == 0:
            return None
        cost = self._kitchen.cost[s.pos[b, EGO], cells]
        best = int(np.argmin(cost))
        return int(cells[best]) if cost[best] < UNREACHABLE else None

    def _free_counter(self, s: EngineState, b: int) -> int | None:
        counters = self.layout.counter_cells
        return self._nearest(s, b, counters[s.obj[b, counters] == Obj.NONE])

    def _pot_for_dish(self, s: EngineState, b: int) -> int | None:
        """The cooking or ready soup nearest to done (then nearest); no soup: put the dish down."""
        cooking = self._cooking_pots(s, b)
        if not cooking:
            return self._free_counter(s, b)
        cost = self._kitchen.cost[s.pos[b, EGO]]
        return min(cooking, key=lambda p: (self.layout.cook_time - s.tick[b, p], cost[p]))

    def _pot_for_ingredient(self, s: EngineState, b: int) -> int | None:
        """The fullest pot the held ingredient is good for (then nearest); none: put it down."""
        kind = Obj(int(s.held[b, EGO]))
        pots = [p for p in self._open_pots(s, b) if self._accepts(s, b, p, kind)]
        if not pots:
            return self._free_counter(s, b)
        cost = self._kitchen.cost[s.pos[b, EGO]]
        return min(pots, key=lambda p: (-self._count(s, b, p), cost[p]))

    def _pass_counter(self, s: EngineState, b: int, dest: int | None) -> int | None:
        """A free central counter the partner can reach, when it is much closer than ``dest``."""
        if dest is None:
            return None
        k = self._kitchen
        free = k.pass_counters[s.obj[b, k.pass_counters] == Obj.NONE]
        free = free[k.cost[s.pos[b, PARTNER], free] < UNREACHABLE]
        counter = self._nearest(s, b, free)
        cost = k.cost[s.pos[b, EGO]]
        if counter is not None and cost[counter] + PASS_MARGIN <= cost[dest]:
            return counter
        return None

    # -- what to fetch with empty hands --------------------------------------------------------

    def _counter_items(self, s: EngineState, b: int, kind: Obj) -> np.ndarray:
        """Counters holding ``kind`` that this player may take (not its own fresh passes)."""
        counters = self.layout.counter_cells
        fresh = self._memory.passed_at[b, counters] > self._memory.step[b] - PASS_PATIENCE
        return counters[(s.obj[b, counters] == kind) & ~fresh]

    def _fetch(self, s: EngineState, b: int, kind: Obj, need: int) -> int | None:
        """The nearest ``kind`` on a counter, or from a dispenser when counters hold fewer than ``need``."""
        sources = list(self._counter_items(s, b, kind))
        if need > int((s.obj[b, self.layout.counter_cells] == kind).sum()):
            sources += list(self._kitchen.dispensers.get(kind, ()))
        return self._nearest(s, b, sources)

    def _ingredient_source(self, s: EngineState, b: int) -> int | None:
        """An ingredient for the pots, in the style's preference, if the partner is not bringing enough."""
        pots = self._open_pots(s, b)
        useful = {kind: [p for p in pots if self._accepts(s, b, p, kind)] for kind in _INGREDIENT_DELTA}
        room = sum(MAX_INGREDIENTS - self._count(s, b, p) for p in pots if any(p in v for v in useful.values()))
        partner_hand = Obj(int(s.held[b, PARTNER]))
        need = room - int(bool(useful.get(partner_hand)))
        if need <= 0:
            return None
        for kind in self.style.ingredients:
            source = self._fetch(s, b, kind, need) if useful.get(kind) else None
            if source is not None:
                return source
        return None

    def _dish_source(self, s: EngineState, b: int) -> int | None:
        """A dish, if more soups cook than the partner carries dishes for."""
        need = len(self._cooking_pots(s, b)) - int(s.held[b, PARTNER] == Obj.DISH)
        return self._fetch(s, b, Obj.DISH, need) if need > 0 else None

    # -- pots ------------------------------------------------------------------------------------

    def _count(self, s: EngineState, b: int, pot: int) -> int:
        return int((s.ings[b, pot] != Obj.NONE).sum())

    def _open_pots(self, s: EngineState, b: int) -> list[int]:
        """Pots not cooking and not full."""
        return [int(p) for p in self.layout.pot_cells
                if s.tick[b, p] < 0 and self._count(s, b, p) < MAX_INGREDIENTS]

    def _cooking_pots(self, s: EngineState, b: int) -> list[int]:
        return [int(p) for p in self.layout.pot_cells if s.obj[b, p] == Obj.SOUP and s.tick[b, p] >= 0]

    def _accepts(self, s: EngineState, b: int, pot: int, kind: Obj) -> bool:
        """Adding ``kind`` keeps an order reachable (and the layout has a dispenser for it)."""
        if kind not in _INGREDIENT_DELTA or self._kitchen.dispensers[kind].size == 0:
            return False
        slots = s.ings[b, pot]
        dn, dt = _INGREDIENT_DELTA[kind]
        onions, tomatoes = int((slots == Obj.ONION).sum()), int((slots == Obj.TOMATO).sum())
        return bool(self.layout.best_value[onions + dn, tomatoes + dt] > 0)


def scripted_policy(name: str, layout: str | Layout, seed: int = 0) -> ScriptedPolicy:
    """The scripted partner called ``name`` (a key of ``SCRIPTED_STYLES``) for ``layout``."""
    if name not in SCRIPTED_STYLES:
        raise ValueError(f"unknown scripted style {name!r}; valid styles: {', '.join(SCRIPTED_STYLES)}")
    return ScriptedPolicy(SCRIPTED_STYLES[name], layout, seed)
