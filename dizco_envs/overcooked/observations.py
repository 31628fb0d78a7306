"""Observation types of the Overcooked envs: a small enum, each with its space and encoder.

Kept apart from the env classes so that the PettingZoo env, the vector env and the SB3
adapters share one definition (shape, bounds, encoder) per observation type.
"""
from __future__ import annotations

from enum import Enum

import numpy as np
from gymnasium import spaces

from .layouts import Layout
from .lossless import NUM_CHANNELS, encode_lossless
from .state import EngineState

FEATURIZED_SIZE = 96


class ObsType(str, Enum):
    LOSSLESS = "lossless"       # (W, H, 26) reference lossless planes, ego first
    FEATURIZED = "featurized"   # (96,) reference featurize_state, used by BC human proxies

    @classmethod
    def parse(cls, value: "str | ObsType") -> "ObsType":
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"unknown obs_type {value!r}; valid: {', '.join(o.value for o in cls)}") from None


def observation_space(layout: Layout, obs_type: ObsType) -> spaces.Box:
    if obs_type is ObsType.LOSSLESS:
        high = float(max(layout.cook_time, 3))
        return spaces.Box(0.0, high, (layout.width, layout.height, NUM_CHANNELS), np.float32)
    return spaces.Box(-np.inf, np.inf, (FEATURIZED_SIZE,), np.float32)


def encode(layout: Layout, s: EngineState, obs_type: ObsType, horizon: int) -> np.ndarray:
    """(B, 2, *obs_shape) observations of every kitchen, for both seats (ego first)."""
    if obs_type is ObsType.LOSSLESS:
        return encode_lossless(layout, s, horizon)
    from .featurize import featurize   # imported lazily: it builds per-layout path tables
    return featurize(layout, s)
