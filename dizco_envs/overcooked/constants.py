"""Named constants for the Overcooked game rules (reference "old dynamics").

Every number the engine uses lives here, so a rule is changed in one place and
read by name everywhere else.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np


class Action(IntEnum):
    """Player actions, in the reference order (overcooked_ai ``Action.ALL_ACTIONS``)."""

    NORTH = 0
    SOUTH = 1
    EAST = 2
    WEST = 3
    STAY = 4
    INTERACT = 5


NUM_ACTIONS = len(Action)
MOVES = (Action.NORTH, Action.SOUTH, Action.EAST, Action.WEST)   # the actions that walk, in their order


class Direction(IntEnum):
    """Facing directions, in the reference order (``Direction.ALL_DIRECTIONS``)."""

    NORTH = 0
    SOUTH = 1
    EAST = 2
    WEST = 3


# (dx, dy) per direction; y grows downwards as in the reference.
DIRECTION_DELTAS = np.array([(0, -1), (0, 1), (1, 0), (-1, 0)], dtype=np.int64)
DELTA_TO_DIRECTION = {tuple(int(v) for v in d): Direction(i) for i, d in enumerate(DIRECTION_DELTAS)}


class Terrain(IntEnum):
    """Cell types of a kitchen grid; the values index ``TERRAIN_CHARS``."""

    FLOOR = 0
    COUNTER = 1
    POT = 2
    ONION_DISPENSER = 3
    TOMATO_DISPENSER = 4
    DISH_DISPENSER = 5
    SERVING = 6


TERRAIN_CHARS = " XPOTDS"
CHAR_TO_TERRAIN = {c: Terrain(i) for i, c in enumerate(TERRAIN_CHARS)}


class Obj(IntEnum):
    """What can lie on a cell or sit in a hand. Ingredient codes double as soup slot codes."""

    NONE = 0
    ONION = 1
    TOMATO = 2
    DISH = 3
    SOUP = 4


OBJ_NAMES = {Obj.ONION: "onion", Obj.TOMATO: "tomato", Obj.DISH: "dish", Obj.SOUP: "soup"}
NAME_TO_OBJ = {v: k for k, v in OBJ_NAMES.items()}
INGREDIENTS = (Obj.ONION, Obj.TOMATO)

# What a dispenser hands out, indexed by Terrain (NONE where the cell is no dispenser).
DISPENSED = np.array([Obj.NONE, Obj.NONE, Obj.NONE, Obj.ONION, Obj.TOMATO, Obj.DISH, Obj.NONE], dtype=np.int8)

MAX_INGREDIENTS = 3          # a pot holds at most three ingredients
IDLE_TICK = -1               # cooking tick of a soup that has not started cooking
URGENCY_STEPS = 40           # the lossless "urgency" plane lights up this many steps before the horizon
DEFAULT_HORIZON = 400        # every human-proxy evaluation uses 400-step episodes
NUM_PLAYERS = 2

# Standard shaped rewards (reference BASE_REW_SHAPING_PARAMS); annealed to 0 during PPO training.
PLACEMENT_IN_POT_REW = 3
DISH_PICKUP_REWARD = 3
SOUP_PICKUP_REWARD = 5

# Event names in the reference order (overcooked_ai EVENT_TYPES).
EVENT_TYPES = (
    "tomato_pickup", "useful_tomato_pickup", "tomato_drop", "useful_tomato_drop", "potting_tomato",
    "onion_pickup", "useful_onion_pickup", "onion_drop", "useful_onion_drop", "potting_onion",
    "dish_pickup", "useful_dish_pickup", "dish_drop", "useful_dish_drop",
    "soup_pickup", "soup_delivery", "soup_drop",
    "optimal_onion_potting", "optimal_tomato_potting", "viable_onion_potting", "viable_tomato_potting",
    "catastrophic_onion_potting", "catastrophic_tomato_potting",
    "useless_onion_potting", "useless_tomato_potting",
)
EVENT_INDEX = {name: i for i, name in enumerate(EVENT_TYPES)}
