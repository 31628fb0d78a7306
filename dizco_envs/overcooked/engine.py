"""The batched Overcooked transition (reference "old dynamics").

``step(layout, state, actions)`` advances every kitchen of an ``EngineState`` in place by one
joint action; the rules themselves live in ``kernel.step_kernel`` (one compiled loop for a
batch of any size). This module validates input and packages the rewards and events.

Shapes: ``actions`` (B, 2) int; rewards (B, 2) per player (the team reward is their sum);
events (B, 2, len(EVENT_TYPES)) bool, in the reference event order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import EVENT_TYPES, NUM_ACTIONS, NUM_PLAYERS, Action
from .kernel import step_kernel
from .layouts import Layout
from .state import EngineState

_NO_EVENTS = np.zeros((1, NUM_PLAYERS, len(EVENT_TYPES)), bool)


@dataclass
class StepResult:
    sparse: np.ndarray                 # (B, 2) delivery reward earned by each player
    shaped: np.ndarray                 # (B, 2) standard shaped reward earned by each player
    events: np.ndarray | None = None   # (B, 2, E) bool, only when asked for

    @property
    def team_reward(self) -> np.ndarray:
        return self.sparse.sum(axis=1)


def check_actions(actions: np.ndarray, num_envs: int) -> np.ndarray:
    """Validate a joint-action array; returns it as (B, 2) int64."""
    a = np.asarray(actions)
    if a.shape != (num_envs, NUM_PLAYERS):
        raise ValueError(f"actions must have shape ({num_envs}, {NUM_PLAYERS}), got {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        if a.dtype == bool or not np.all(np.mod(a, 1) == 0):
            raise ValueError(f"actions must be integers in [0, {NUM_ACTIONS - 1}], got {a.dtype} values")
    a = a.astype(np.int64, copy=False)
    if a.min(initial=0) < 0 or a.max(initial=0) >= NUM_ACTIONS:
        bad = a[(a < 0) | (a >= NUM_ACTIONS)][0]
        raise ValueError(f"action {bad} out of range; valid actions are 0..{NUM_ACTIONS - 1} "
                         f"({', '.join(x.name for x in Action)})")
    return a


def step(layout: Layout, s: EngineState, actions: np.ndarray, track_events: bool = False,
         validate: bool = True, out: StepResult | None = None) -> StepResult:
    """Advance every kitchen of ``s`` in place by the joint ``actions`` (B, 2).

    ``out`` (a previous result of the same batch size) is reused instead of allocating new
    reward and event arrays, which matters when stepping one kitchen at a time.
    """
    b = s.num_envs
    a = check_actions(actions, b) if validate else actions
    if out is not None:
        sparse, shaped = out.sparse, out.shaped
        sparse.fill(0)
        shaped.fill(0)
        events = out.events if track_events else _NO_EVENTS
        if track_events:
            events.fill(False)
    else:
        sparse = np.zeros((b, NUM_PLAYERS), np.int64)
        shaped = np.zeros((b, NUM_PLAYERS), np.int64)
        events = np.zeros((b, NUM_PLAYERS, len(EVENT_TYPES)), bool) if track_events else _NO_EVENTS
    step_kernel(layout.terrain, layout.facing_cell, layout.move_table, layout.order_value, layout.best_value,
                layout.pot_cells, layout.counter_cells, layout.cook_time,
                s.pos, s.facing, s.held, s.held_ings, s.held_tick, s.obj, s.ings, s.tick, s.timestep,
                a, sparse, shaped, events, track_events)
    if out is not None:
        return out
    return StepResult(sparse=sparse, shaped=shaped, events=events if track_events else None)
