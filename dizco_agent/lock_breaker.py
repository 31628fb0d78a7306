"""Breaking corridor locks: step out of the way of a partner stuck beside the ego.

Why: the worst games of the DiZCo agent with partners cloned from human play are locks in the
one-cell-wide corridors of both layouts. The partner stands on the only cell the ego's next
task goes through and keeps walking into the ego; the ego, planning with a world model in
which that partner is about to move, waits for the cell, and neither moves again for tens of
steps (``python -m benchmarks.stall_trace``: 75 steps on multi-strategy's (1, 1) with the
partner on (1, 2) below it; 159 steps on the same cells of counter circuit). The search cannot
see its way out: every imagined future in which the partner moves scores better than stepping
back, so it keeps choosing to wait. The data expert's yielding style (``baselines.scripted``)
steps away from a partner that has stood beside it for a few steps when it has nothing to do,
and that made it the better expert on both layouts.

The rule here is that style's, applied to the agent's own actions: when the ego and the
partner have both stood still (the same cell and hands: a player picking something up or
putting it down is busy, not locked) for ``steps`` consecutive ticks side by side,
the ego takes the free move that ends farthest from the partner (ties drawn from a seeded
generator) instead of the planned action. The planner is not told: it plans from the next
state as from any other. Which steps count as locked is read from the decoded states alone, so
the rule works the same in both runtimes and with any partner.

Facing is not part of standing still. A first version counted it, and it broke no lock in 64
games: a partner cloned from human play keeps turning while it keeps its cell (in that 75-step
lock it faced three ways by turns), so the count never reached ``steps``.

``hold`` ticks (0: none) after a break the ego stays on the cell it stepped to while the partner
keeps its cell. Why: without it the ego, stepping aside, walks straight back on the next tick
(its next plan is the one it had), and the partner never gets through. As soon as the partner
moves, the plans take over again.
"""
from __future__ import annotations

import numpy as np

from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.layouts import Layout
from dizco_envs.overcooked.navigation import moves_away
from dizco_envs.overcooked.state import EngineState

EGO, PARTNER = 0, 1


class LockBreaker:
    """Tracks how long both players have stood still side by side and, past ``steps`` ticks,
    names the move that breaks the lock. One instance per seat and game (``reset`` between)."""

    def __init__(self, layout: Layout, steps: int, seed: int = 0, hold: int = 0):
        if steps < 1:
            raise ValueError(f"a lock must last at least 1 tick, got steps={steps}")
        if hold < 0:
            raise ValueError(f"hold must be >= 0 ticks, got {hold}")
        self.layout, self.steps, self.seed, self.hold = layout, steps, seed, hold
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(self.seed if seed is None else seed)
        self._players: tuple[int, ...] | None = None
        self._still = 0          # consecutive ticks both players kept cell and hands
        self.breaks = 0          # moves made to break a lock in this game
        self._holding = 0        # ticks left to stay aside after a break
        self._held_partner = -1  # the partner's cell when the break was made

    def _adjacent(self, a: int, b: int) -> bool:
        (ax, ay), (bx, by) = self.layout.xy(a), self.layout.xy(b)
        return abs(ax - bx) + abs(ay - by) == 1

    def observe(self, state: EngineState) -> int | None:
        """The action that breaks the lock ``state`` (row 0, ego in seat 0) is in, or None: not
        locked, or no free cell to step to."""
        ego, partner = int(state.pos[0, EGO]), int(state.pos[0, PARTNER])
        if self._holding > 0:
            self._holding -= 1
            if partner == self._held_partner:
                self._players = None          # standing aside is not a lock of its own
                return int(Action.STAY)
            self._holding = 0                 # the partner moved on: back to the plans
        players = (ego, partner, *map(int, state.held[0]))
        self._still = self._still + 1 if players == self._players else 0
        self._players = players
        if self._still < self.steps or not self._adjacent(ego, partner):
            return None
        away = moves_away(self.layout, ego, partner)
        if not away:
            return None           # a dead end with the partner at its mouth: nothing to yield to
        self._still = 0           # the ego moves: a lock starts counting again from here
        self.breaks += 1
        self._holding, self._held_partner = self.hold, partner
        return int(self._rng.choice(away))
