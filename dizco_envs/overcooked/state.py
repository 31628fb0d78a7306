"""The batched kitchen state: plain numpy arrays, one row per environment.

Shape glossary (B = number of kitchens, N = width * height cells, x-major: ``cell = x * H + y``):

- ``pos``        (B, 2)    int64  cell of each player
- ``facing``     (B, 2)    int64  Direction of each player
- ``held``       (B, 2)    int8   Obj in each player's hands
- ``held_ings``  (B, 2, 3) int8   soup ingredient slots of a held soup (Obj.ONION/TOMATO, 0 = empty)
- ``held_tick``  (B, 2)    int64  cooking tick of a held soup
- ``obj``        (B, N)    int8   Obj lying on each cell (a pot's soup lies on the pot cell)
- ``ings``       (B, N, 3) int8   soup ingredient slots per cell, in the order they went in
- ``tick``       (B, N)    int64  soup cooking tick per cell (-1 = idle, not cooking)
- ``timestep``   (B,)      int64  steps taken since the episode start

Ingredient slots keep insertion order because the reference state dict does.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .constants import IDLE_TICK, MAX_INGREDIENTS, NUM_PLAYERS, Direction
from .layouts import Layout


@dataclass
class EngineState:
    pos: np.ndarray
    facing: np.ndarray
    held: np.ndarray
    held_ings: np.ndarray
    held_tick: np.ndarray
    obj: np.ndarray
    ings: np.ndarray
    tick: np.ndarray
    timestep: np.ndarray

    @property
    def num_envs(self) -> int:
        return self.pos.shape[0]

    @classmethod
    def empty(cls, num_envs: int, num_cells: int) -> "EngineState":
        b, n = num_envs, num_cells
        return cls(
            pos=np.zeros((b, NUM_PLAYERS), np.int64),
            facing=np.full((b, NUM_PLAYERS), Direction.NORTH, np.int64),
            held=np.zeros((b, NUM_PLAYERS), np.int8),
            held_ings=np.zeros((b, NUM_PLAYERS, MAX_INGREDIENTS), np.int8),
            held_tick=np.full((b, NUM_PLAYERS), IDLE_TICK, np.int64),
            obj=np.zeros((b, n), np.int8),
            ings=np.zeros((b, n, MAX_INGREDIENTS), np.int8),
            tick=np.full((b, n), IDLE_TICK, np.int64),
            timestep=np.zeros(b, np.int64),
        )

    @classmethod
    def initial(cls, layout: Layout, num_envs: int = 1) -> "EngineState":
        """The reference standard start state: players on cells 1 and 2 facing north, nothing out."""
        s = cls.empty(num_envs, layout.num_cells)
        s.pos[:] = [layout.cell(x, y) for x, y in layout.start_positions]
        return s

    def copy(self) -> "EngineState":
        return EngineState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def select(self, index) -> "EngineState":
        """A new state holding the kitchens at ``index`` (an int, slice or index array)."""
        idx = np.atleast_1d(np.arange(self.num_envs)[index])
        return EngineState(**{f.name: getattr(self, f.name)[idx].copy() for f in fields(self)})

    def assign(self, index, other: "EngineState") -> None:
        """Overwrite the kitchens at ``index`` with those of ``other`` (in place)."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(other, f.name)

    def equal(self, other: "EngineState") -> np.ndarray:
        """(B,) bool: which kitchens are identical to ``other``'s."""
        eq = np.ones(self.num_envs, dtype=bool)
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            eq &= (a == b).reshape(self.num_envs, -1).all(axis=1)
        return eq

    @staticmethod
    def stack(states: list["EngineState"]) -> "EngineState":
        return EngineState(**{f.name: np.concatenate([getattr(s, f.name) for s in states])
                              for f in fields(EngineState)})
