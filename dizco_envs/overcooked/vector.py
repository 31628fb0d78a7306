"""Many kitchens stepped together: the batched face of the engine.

Shapes (B = num_envs): ``step(actions)`` takes (B, 2) ints and returns
``obs`` (B, 2, *obs_shape) (row [b, i] is player i's view, ego first), ``rewards`` (B,) team
reward, ``terminated`` / ``truncated`` (B,) bool, and ``infos`` with ``shaped`` (B, 2),
``sparse`` (B, 2), ``events`` (B, 2, E) when tracked, and, for kitchens that reached the
horizon this step, ``final_obs`` (B, 2, *obs_shape) (rows of other kitchens are zero),
``final_score`` (B,) and ``done_mask`` (B,). Finished kitchens restart at once (auto-reset),
so the returned ``obs`` is already the new episode's first observation.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from . import engine
from .constants import DEFAULT_HORIZON, NUM_PLAYERS
from .layouts import Layout, load_layout
from .observations import ObsType, encode, observation_space
from .state import EngineState
from .state_dict import from_state_dict, to_state_dict


class OvercookedVectorEnv:
    def __init__(self, num_envs: int, layout: str = "counter_circuit", horizon: int = DEFAULT_HORIZON,
                 obs_type: str = "lossless", track_events: bool = False, encode_obs: bool = True):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.num_envs = int(num_envs)
        self.layout: Layout = load_layout(layout)
        self.horizon = int(horizon)
        self.obs_type = ObsType.parse(obs_type)
        self.track_events = track_events
        self.encode_obs = encode_obs   # False: step dynamics only (benchmarks, planners)
        self.observation_space = observation_space(self.layout, self.obs_type)
        self.num_players = NUM_PLAYERS
        self._start = EngineState.initial(self.layout)
        self.state = EngineState.initial(self.layout, self.num_envs)
        self.scores = np.zeros(self.num_envs, np.int64)
        self.np_random = np.random.default_rng()

    def reset(self, seed: int | None = None, states: list[dict] | None = None) -> np.ndarray:
        """Restart every kitchen (from the standard start, or from the given reference state dicts)."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        if states is not None:
            if len(states) != self.num_envs:
                raise ValueError(f"reset got {len(states)} states for {self.num_envs} envs")
            self.state = EngineState.stack([from_state_dict(self.layout, d) for d in states])
        else:
            self.state = EngineState.initial(self.layout, self.num_envs)
        self.scores[:] = 0
        return self.observe()

    def observe(self) -> np.ndarray | None:
        if not self.encode_obs:
            return None
        return encode(self.layout, self.state, self.obs_type, self.horizon)

    def step(self, actions: np.ndarray):
        result = engine.step(self.layout, self.state, actions, track_events=self.track_events)
        rewards = result.team_reward
        self.scores += rewards
        done = self.state.timestep >= self.horizon
        infos: dict[str, Any] = {"shaped": result.shaped, "sparse": result.sparse}
        if self.track_events:
            infos["events"] = result.events
        if done.any():
            infos["done_mask"] = done
            infos["final_score"] = np.where(done, self.scores, 0)
            if self.encode_obs:
                infos["final_obs"] = self.observe()
            idx = np.flatnonzero(done)
            for field_name in vars(self.state):
                getattr(self.state, field_name)[idx] = getattr(self._start, field_name)[0]
            self.scores[idx] = 0
        return self.observe(), rewards, np.zeros(self.num_envs, bool), done, infos

    def state_dict(self, index: int) -> dict:
        return to_state_dict(self.layout, self.state, index)
