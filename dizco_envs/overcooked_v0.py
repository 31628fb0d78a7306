"""Overcooked (reference old dynamics) as a PettingZoo parallel env and as a batched vector env.

>>> from dizco_envs import overcooked_v0
>>> env = overcooked_v0.parallel_env(layout="counter_circuit")
>>> obs, infos = env.reset(seed=0)
>>> obs, rewards, terms, truncs, infos = env.step({"player_0": 5, "player_1": 4})

Both agents receive the team reward (the sum of delivery rewards). ``infos[agent]`` holds the
agent's own ``shaped_reward`` (the standard shaping: 3 potting, 3 useful dish pickup, 5 soup
pickup), its ``sparse_reward`` and the ``events`` of the step (reference event names). Episodes
end by truncation at ``horizon`` steps; there is no terminal state. The single env is the batched
engine with a batch of one, so both faces share one implementation of the rules.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .overcooked import engine
from .overcooked.constants import DEFAULT_HORIZON, EVENT_TYPES, NUM_ACTIONS, NUM_PLAYERS
from .overcooked.kernel import step_encode_kernel
from .overcooked.layouts import Layout, load_layout
from .overcooked.lossless import ITEM_CHANNEL, NUM_CHANNELS, base_planes
from .overcooked.observations import ObsType, encode, observation_space
from .overcooked.state import EngineState
from .overcooked.state_dict import from_state_dict, to_state_dict
from .shared_spaces import SharedSpaces

AGENTS = ("player_0", "player_1")
RENDER_MODES = ("rgb_array", "ansi")


def _check_horizon(horizon: int) -> int:
    if not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    return int(horizon)


class OvercookedParallelEnv(SharedSpaces, ParallelEnv):
    metadata = {"render_modes": list(RENDER_MODES), "name": "overcooked_v0", "render_fps": 7,
                "is_parallelizable": True}

    def __init__(self, layout: str = "counter_circuit", horizon: int = DEFAULT_HORIZON,
                 obs_type: str = "lossless", render_mode: str | None = None):
        self.layout: Layout = load_layout(layout)
        self.horizon = _check_horizon(horizon)
        self.obs_type = ObsType.parse(obs_type)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {', '.join(RENDER_MODES)} or None")
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._obs_space = observation_space(self.layout, self.obs_type)
        self._act_space = spaces.Discrete(NUM_ACTIONS)
        self._state = EngineState.initial(self.layout)
        self._score = 0
        self.np_random = np.random.default_rng()
        # Reused every step: one kitchen is stepped at a time, so allocation would dominate.
        self._joint = np.zeros((1, NUM_PLAYERS), np.int64)
        self._result = engine.StepResult(np.zeros((1, NUM_PLAYERS), np.int64), np.zeros((1, NUM_PLAYERS), np.int64),
                                         np.zeros((1, NUM_PLAYERS, len(EVENT_TYPES)), bool))

    # -- episode ----------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
            self._seed_spaces(seed)
        options = options or {}   # other keys are ignored, as PettingZoo's API test expects
        if options.get("state") is not None:
            self._state = from_state_dict(self.layout, options["state"])
            if self._state.timestep[0] >= self.horizon:
                raise ValueError(f"the given state's timestep {int(self._state.timestep[0])} is not below "
                                 f"the horizon {self.horizon}")
        else:
            self._state = EngineState.initial(self.layout)
        self._score = 0
        self.agents = list(AGENTS)
        self._bind_kernel()
        infos = {a: {"shaped_reward": 0, "sparse_reward": 0, "events": ()} for a in AGENTS}
        return self._observe(), infos

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        unknown = set(actions) - set(AGENTS)
        if unknown:
            raise KeyError(f"unknown agent(s) {sorted(unknown)} in actions; agents are {', '.join(AGENTS)}")
        missing = [a for a in AGENTS if a not in actions]
        if missing:
            raise KeyError(f"actions missing for agent(s) {missing}; the env needs one action per agent")
        joint = self._joint
        joint[0, 0] = self._action(AGENTS[0], actions[AGENTS[0]])
        joint[0, 1] = self._action(AGENTS[1], actions[AGENTS[1]])
        result = self._result
        if self.obs_type is ObsType.LOSSLESS:
            out = np.empty(self._obs_buffer_shape, np.float32)
            fired_any = step_encode_kernel(*self._kernel_args, out)
            obs_pair = out.reshape(self._obs_pair_shape)
            obs = {AGENTS[0]: obs_pair[0], AGENTS[1]: obs_pair[1]}
        else:
            engine.step(self.layout, self._state, joint, track_events=True, validate=False, out=result)
            obs = self._observe()
            fired_any = result.events.any()
        sparse, shaped = result.sparse[0].tolist(), result.shaped[0].tolist()
        team = sparse[0] + sparse[1]
        self._score += team
        done = bool(self._state.timestep[0] >= self.horizon)
        reward = float(team)
        fired: tuple[list, list] = ([], [])
        if fired_any:
            for p, k in zip(*np.nonzero(result.events[0])):
                fired[p].append(EVENT_TYPES[k])
        a0, a1 = AGENTS
        infos = {a0: {"shaped_reward": shaped[0], "sparse_reward": sparse[0], "events": tuple(fired[0])},
                 a1: {"shaped_reward": shaped[1], "sparse_reward": sparse[1], "events": tuple(fired[1])}}
        if done:
            self.agents = []
        return obs, {a0: reward, a1: reward}, {a0: False, a1: False}, {a0: done, a1: done}, infos

    @staticmethod
    def _action(agent: str, value: Any) -> int:
        if type(value) is int and 0 <= value < NUM_ACTIONS:   # the common case, checked cheaply
            return value
        try:
            a = int(value)
        except (TypeError, ValueError):
            raise ValueError(f"action for {agent} must be an integer in 0..{NUM_ACTIONS - 1}, got {value!r}") from None
        if a != value or not 0 <= a < NUM_ACTIONS:
            raise ValueError(f"action {value!r} for {agent} out of range; valid actions are 0..{NUM_ACTIONS - 1} "
                             "(NORTH, SOUTH, EAST, WEST, STAY, INTERACT)")
        return a

    def _bind_kernel(self) -> None:
        """Collect the compiled step's arguments once per episode (the state arrays change at reset)."""
        lay, s, r = self.layout, self._state, self._result
        self._kernel_args = (lay.terrain, lay.facing_cell, lay.move_table, lay.order_value, lay.best_value,
                             lay.pot_cells, lay.counter_cells, lay.cook_time, s.pos, s.facing, s.held, s.held_ings,
                             s.held_tick, s.obj, s.ings, s.tick, s.timestep, self._joint, r.sparse, r.shaped,
                             r.events, True, base_planes(lay), self.horizon, ITEM_CHANNEL)
        self._obs_buffer_shape = (1, NUM_PLAYERS, lay.num_cells, NUM_CHANNELS)
        self._obs_pair_shape = (NUM_PLAYERS, lay.width, lay.height, NUM_CHANNELS)

    def _observe(self) -> dict[str, np.ndarray]:
        obs = encode(self.layout, self._state, self.obs_type, self.horizon)[0]
        return {AGENTS[0]: obs[0], AGENTS[1]: obs[1]}

    # -- state access -----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """The current state in the reference ``OvercookedState.to_dict()`` format."""
        return to_state_dict(self.layout, self._state)

    @property
    def engine_state(self) -> EngineState:
        """The engine's arrays for this kitchen (a batch of one); a copy, so callers cannot corrupt it."""
        return self._state.copy()

    @property
    def score(self) -> int:
        return self._score

    def state(self) -> np.ndarray:
        """Global state for PettingZoo: player_0's lossless planes."""
        return encode(self.layout, self._state, ObsType.LOSSLESS, self.horizon)[0, 0]

    def render(self):
        if self.render_mode is None:
            return None
        from .overcooked import render
        time_left = self.horizon - int(self._state.timestep[0])
        if self.render_mode == "ansi":
            return render.render_ansi(self.layout, self._state)
        return render.render_rgb(self.layout, self._state, score=self._score, time_left=time_left)

    def close(self) -> None:
        pass


def parallel_env(layout: str = "counter_circuit", horizon: int = DEFAULT_HORIZON, obs_type: str = "lossless",
                 render_mode: str | None = None) -> OvercookedParallelEnv:
    """The Overcooked PettingZoo ParallelEnv (agents ``player_0``, ``player_1``, ``Discrete(6)`` actions)."""
    return OvercookedParallelEnv(layout=layout, horizon=horizon, obs_type=obs_type, render_mode=render_mode)


def vector_env(num_envs: int, layout: str = "counter_circuit", horizon: int = DEFAULT_HORIZON,
               obs_type: str = "lossless", track_events: bool = False):
    """``num_envs`` kitchens stepped together in vectorized numpy; see ``OvercookedVectorEnv``."""
    from .overcooked.vector import OvercookedVectorEnv
    return OvercookedVectorEnv(num_envs, layout=layout, horizon=horizon, obs_type=obs_type,
                               track_events=track_events)


env = parallel_env
__all__ = ["AGENTS", "OvercookedParallelEnv", "parallel_env", "vector_env", "NUM_PLAYERS"]
