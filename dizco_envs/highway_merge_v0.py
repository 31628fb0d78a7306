"""highway-env's merge scenario with N vehicles as a PettingZoo parallel env.

>>> from dizco_envs import highway_merge_v0
>>> env = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles="others")   # the paper's setting
>>> obs, infos = env.reset(seed=0)
>>> obs, rewards, terms, truncs, infos = env.step({"vehicle_0": 3})            # FASTER

Agents are the vehicles not driven by IDM traffic (``vehicle_0`` ... in index order), each with
``Discrete(5)`` meta-actions (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER) and the Kinematics
observation (V, 7): presence, x, y, vx, vy, cos_h, sin_h, highway-env's normalisation. With
``idm_vehicles="none"`` (the default) all traffic is learned; ``"others"`` is one planned ego among
N - 1 IDM/MOBIL drivers. See ``dizco_envs.highway.scenario`` for the scene layout.

Rules, per agent: the reward is highway-env's merge reward with that vehicle as the ego; an
agent terminates when its vehicle crashes (a crashed car stays on the road as a stopped
obstacle, as in highway-env) or passes the end of the access ramp at x = 370 m (it then leaves
the road); every agent left is truncated after ``horizon`` decisions. ``infos[agent]`` holds
``speed``, ``crashed``, ``x``, ``distance`` (metres driven along x since reset), ``action`` (the
one executed, None for an IDM agent) and the reward components ``rewards``. ``state()`` is the
raw (N, 7) features of every vehicle, absolute, what planners and the dataset read.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .highway.scenario import ACTIONS, FEATURES, MergeConfig, MergeScenario
from .shared_spaces import SharedSpaces

RENDER_MODES = ("rgb_array",)


def agent_name(i: int) -> str:
    return f"vehicle_{i}"


def agent_index(agent: str) -> int:
    """``"vehicle_3"`` -> 3 (the vehicle's index in ``state()``)."""
    try:
        prefix, idx = agent.rsplit("_", 1)
        if prefix == "vehicle":
            return int(idx)
    except (AttributeError, ValueError):
        pass
    raise KeyError(f"{agent!r} is not an agent name (expected 'vehicle_<index>')")


class HighwayMergeParallelEnv(SharedSpaces, ParallelEnv):
    metadata = {"render_modes": list(RENDER_MODES), "name": "highway_merge_v0", "render_fps": 1,
                "is_parallelizable": True}

    def __init__(self, cfg: MergeConfig, render_mode: str | None = None):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {', '.join(RENDER_MODES)} or None")
        self.cfg = cfg
        self.render_mode = render_mode
        self.scenario = MergeScenario(cfg, render_mode=render_mode)
        self.possible_agents = [agent_name(i) for i in cfg.agent_ids]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-1.0, 1.0, (cfg.observed_vehicles, len(FEATURES)), np.float32)
        self._act_space = spaces.Discrete(len(ACTIONS))
        self.state_space = spaces.Box(-np.inf, np.inf, (cfg.n_vehicles, len(FEATURES)), np.float32)
        self._start_x = np.zeros(cfg.n_vehicles)

    # -- episode ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed_spaces(seed)
        self.scenario.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._start_x = np.array([v.position[0] for v in self.scenario.fleet])
        obs = {a: self.scenario.observe(agent_index(a)) for a in self.agents}
        infos = {a: self._info(agent_index(a), None, {}) for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        unknown = [a for a in actions if a not in self.agents]
        if unknown:
            raise KeyError(f"actions for agent(s) {sorted(unknown)} that are not active; active agents are "
                           f"{', '.join(self.agents)}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"actions missing for agent(s) {missing}; the env needs one action per active agent")
        chosen = {agent_index(a): self._action(a, actions[a]) for a in self.agents}
        sc = self.scenario
        driven = {i: a for i, a in chosen.items() if i not in self.cfg.idm_agents}
        sc.step_joint(driven)
        merging = sc.merging_penalty()
        truncated = sc.time >= self.cfg.horizon
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for a in self.agents:
            i = agent_index(a)
            done = sc.fleet[i].crashed or sc.finished(i)
            rewards[a], parts = sc.merge_reward(i, driven.get(i), merging)
            obs[a] = sc.observe(i)
            terms[a], truncs[a] = bool(done), bool(truncated and not done)
            infos[a] = self._info(i, driven.get(i), parts)
        for a in self.agents:           # after every agent was observed in the same scene
            i = agent_index(a)
            if terms[a] and not sc.fleet[i].crashed:
                sc.retire(i)
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def _info(self, i: int, action: int | None, parts: dict) -> dict[str, Any]:
        v = self.scenario.fleet[i]
        return {"speed": float(v.speed), "crashed": bool(v.crashed), "x": float(v.position[0]),
                "distance": float(v.position[0] - self._start_x[i]), "action": action, "rewards": dict(parts)}

    @staticmethod
    def _action(agent: str, value: Any) -> int:
        try:
            a = int(value)
        except (TypeError, ValueError):
            raise ValueError(f"action for {agent} must be an integer in 0..{len(ACTIONS) - 1}, got {value!r}") from None
        if a != value or not 0 <= a < len(ACTIONS):
            raise ValueError(f"action {value!r} for {agent} out of range; valid actions are 0..{len(ACTIONS) - 1} "
                             f"({', '.join(ACTIONS)})")
        return a

    # -- state access -------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """(N, 7) raw absolute features of every vehicle, vehicle i in row i (zeros once off the road)."""
        return self.scenario.features().astype(np.float32)

    def render(self):
        if self.render_mode is None:
            return None
        if self.scenario.viewer is None:
            from highway_env.envs.common.graphics import EnvViewer
            self.scenario.viewer = EnvViewer(self.scenario)
            # highway-env skips all drawing under SDL_VIDEODRIVER=dummy (black frames), although
            # its rgb_array surfaces are offscreen and need no display: draw anyway.
            self.scenario.viewer.enabled = True
        return self.scenario.render()

    def close(self) -> None:
        self.scenario.close()


def parallel_env(n_vehicles: int = 2, idm_vehicles: tuple[int, ...] | str = "none",
                 idm_agents: tuple[int, ...] | str = "none", ramp_vehicle: float | bool = True,
                 horizon: int = 40, observed_vehicles: int = 5, randomize_ego: bool = False,
                 traffic_speed: tuple[float, float] = MergeConfig.traffic_speed,
                 target_speeds: tuple[float, ...] = MergeConfig.target_speeds,
                 render_mode: str | None = None) -> HighwayMergeParallelEnv:
    """The merge road with ``n_vehicles`` vehicles; bad values raise ``ValueError`` naming the problem.

    ``idm_vehicles``: IDM/MOBIL traffic (not agents) - ``"none"``, ``"others"`` (all but vehicle 0),
    or indices. ``idm_agents``: agents driven by IDM/MOBIL whose actions are ignored (to score
    highway-env's driver). ``ramp_vehicle``: probability (or bool) that vehicle 1 starts on the ramp.
    ``randomize_ego``: vehicle 0 starts on a random lane and speed instead of merge-v0's spot.
    ``traffic_speed``: (low, high) m/s of the highway cars' start and cruise speed.
    ``target_speeds``: the speed grid of FASTER / SLOWER for agent-driven cars (merge-v0: 20, 25, 30).
    """
    cfg = MergeConfig(n_vehicles=n_vehicles, idm_vehicles=idm_vehicles, idm_agents=idm_agents,
                      ramp_vehicle=ramp_vehicle, horizon=horizon, observed_vehicles=observed_vehicles,
                      randomize_ego=randomize_ego, traffic_speed=traffic_speed, target_speeds=target_speeds)
    return HighwayMergeParallelEnv(cfg, render_mode=render_mode)


class SingleAgentMergeEnv(gym.Env):
    """A gymnasium view of a merge env with exactly one agent (e.g. for SB3 PPO): its obs, reward, end."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1}

    def __init__(self, env: HighwayMergeParallelEnv):
        if len(env.possible_agents) != 1:
            raise ValueError(f"SingleAgentMergeEnv needs exactly one agent, the env has {env.possible_agents}; "
                             "make the others IDM traffic (idm_vehicles='others')")
        self.env = env
        self.agent = env.possible_agents[0]
        self.observation_space = env.observation_space(self.agent)
        self.action_space = env.action_space(self.agent)
        self.render_mode = env.render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs[self.agent], infos[self.agent]

    def step(self, action):
        obs, rewards, terms, truncs, infos = self.env.step({self.agent: int(action)})
        a = self.agent
        return obs[a], rewards[a], terms[a], truncs[a], infos[a]

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def single_agent_env(n_vehicles: int = 2, ramp_vehicle: float | bool = True, horizon: int = 40,
                     observed_vehicles: int = 5, randomize_ego: bool = False,
                     traffic_speed: tuple[float, float] = MergeConfig.traffic_speed,
                     target_speeds: tuple[float, ...] = MergeConfig.target_speeds,
                     render_mode: str | None = None) -> SingleAgentMergeEnv:
    """vehicle_0 as a gymnasium env among N - 1 IDM/MOBIL drivers (the setting SB3 PPO trains in)."""
    return SingleAgentMergeEnv(parallel_env(n_vehicles, idm_vehicles="others", ramp_vehicle=ramp_vehicle,
                                            horizon=horizon, observed_vehicles=observed_vehicles,
                                            randomize_ego=randomize_ego, traffic_speed=traffic_speed,
                                            target_speeds=target_speeds, render_mode=render_mode))
