"""Stable-Baselines3 ``VecEnv`` adapters over the batched Overcooked engine.

- ``SelfPlayVecEnv``: B kitchens give 2B vector slots (slot 2b is player_0 of kitchen b, slot
  2b+1 its player_1), so one SB3 policy plays both seats (parameter-shared self-play).
- ``PartnerVecEnv``: B kitchens give B slots for one learning seat; a fixed partner policy plays
  the other seat. The seat is fixed or, with ``ego_seat="alternate"``, switches every episode.

Reward per slot: team (delivery) reward + ``shaped_coef`` x the slot's own shaped reward.
Anneal shaping by setting ``env.shaped_coef`` (or ``set_attr("shaped_coef", x)``).
Episodes end by truncation at the horizon: the slot's info then carries SB3's
``terminal_observation``, ``TimeLimit.truncated`` and an ``episode`` record (sparse return and
length) that SB3's logger and ``evaluate_policy`` read.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .overcooked.constants import DEFAULT_HORIZON, NUM_ACTIONS
from .overcooked.observations import ObsType, encode, observation_space
from .overcooked.vector import OvercookedVectorEnv

class PartnerViews:
    """The partner seat's observations for this step, encoded lazily once per observation type."""

    def __init__(self, kitchens: OvercookedVectorEnv, seats: np.ndarray, obs: np.ndarray | None):
        self.kitchens, self.seats = kitchens, seats
        self._rows = np.arange(kitchens.num_envs)
        self._cache: dict[ObsType, np.ndarray] = {}
        if obs is not None:
            self._cache[kitchens.obs_type] = obs[self._rows, seats]

    def __call__(self, obs_type: "ObsType | str") -> np.ndarray:
        t = ObsType.parse(obs_type)
        if t not in self._cache:
            full = encode(self.kitchens.layout, self.kitchens.state, t, self.kitchens.horizon)
            self._cache[t] = full[self._rows, self.seats]
        return self._cache[t]


# A partner maps the partner seat's views to (B,) actions; it may also define
# ``episode_end(mask)`` to be told which kitchens finished (a population resamples there).
PartnerFn = Callable[[PartnerViews], np.ndarray]


class _OvercookedSB3Base(VecEnv):
    """Shared bookkeeping of the adapters; subclasses map kitchens to slots."""

    def __init__(self, num_kitchens: int, num_slots: int, layout: str, horizon: int, obs_type: str,
                 shaped_coef: float):
        self.kitchens = OvercookedVectorEnv(num_kitchens, layout=layout, horizon=horizon, obs_type=obs_type)
        self.shaped_coef = float(shaped_coef)
        self.render_mode = None
        super().__init__(num_slots, observation_space(self.kitchens.layout, self.kitchens.obs_type),
                         spaces.Discrete(NUM_ACTIONS))
        self._actions: np.ndarray | None = None

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions).reshape(-1)
        if a.shape != (self.num_envs,):
            raise ValueError(f"expected {self.num_envs} actions, got shape {np.shape(actions)}")
        return a.astype(np.int64)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._check_actions(actions)

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seeds = [seed] * self.num_envs
        return self._seeds


class SelfPlayVecEnv(_OvercookedSB3Base):
    def __init__(self, num_kitchens: int, layout: str = "counter_circuit", horizon: int = DEFAULT_HORIZON,
                 obs_type: str = "lossless", shaped_coef: float = 1.0):
        super().__init__(num_kitchens, 2 * num_kitchens, layout, horizon, obs_type, shaped_coef)

    def reset(self) -> np.ndarray:
        obs = self.kitchens.reset(seed=getattr(self, "_seeds", [None])[0])
        return obs.reshape(self.num_envs, *obs.shape[2:])

    def step_wait(self):
        joint = self._actions.reshape(-1, 2)
        obs, team, _, done, info = self.kitchens.step(joint)
        rewards = (team[:, None] + self.shaped_coef * info["shaped"]).reshape(-1).astype(np.float32)
        dones = np.repeat(done, 2)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if done.any():
            final = info["final_obs"]
            for k in np.flatnonzero(done):
                for p in range(2):
                    infos[2 * k + p] = {"terminal_observation": final[k, p], "TimeLimit.truncated": True,
                                        "episode": {"r": float(info["final_score"][k]), "l": self.kitchens.horizon}}
        return obs.reshape(self.num_envs, *obs.shape[2:]), rewards, dones, infos


class PartnerVecEnv(_OvercookedSB3Base):
    """One learning seat per kitchen against ``partner``; ``ego_seat`` 0, 1 or "alternate"."""

    def __init__(self, num_kitchens: int, partner: PartnerFn, layout: str = "counter_circuit",
                 horizon: int = DEFAULT_HORIZON, obs_type: str = "lossless",
                 ego_seat: int | str = "alternate", shaped_coef: float = 1.0):
        super().__init__(num_kitchens, num_kitchens, layout, horizon, obs_type, shaped_coef)
        if ego_seat not in (0, 1, "alternate"):
            raise ValueError(f"ego_seat must be 0, 1 or 'alternate', got {ego_seat!r}")
        self.partner = partner
        self.ego_seat = ego_seat
        # Alternating seats start half the kitchens on each side, so both seats are always trained.
        self.seats = (np.arange(num_kitchens) % 2) if ego_seat == "alternate" else np.full(num_kitchens, ego_seat)
        self._rows = np.arange(num_kitchens)
        self._obs: np.ndarray | None = None

    def _ego_view(self, obs: np.ndarray) -> np.ndarray:
        return obs[self._rows, self.seats]

    def _partner_actions(self, obs: np.ndarray) -> np.ndarray:
        views = PartnerViews(self.kitchens, 1 - self.seats, obs)
        return np.asarray(self.partner(views), dtype=np.int64).reshape(-1)

    def reset(self) -> np.ndarray:
        self._obs = self.kitchens.reset(seed=getattr(self, "_seeds", [None])[0])
        return self._ego_view(self._obs)

    def step_wait(self):
        joint = np.empty((self.num_envs, 2), np.int64)
        joint[self._rows, self.seats] = self._actions
        joint[self._rows, 1 - self.seats] = self._partner_actions(self._obs)
        obs, team, _, done, info = self.kitchens.step(joint)
        rewards = (team + self.shaped_coef * info["shaped"][self._rows, self.seats]).astype(np.float32)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if done.any():
            final = info["final_obs"]
            for k in np.flatnonzero(done):
                infos[k] = {"terminal_observation": final[k, self.seats[k]], "TimeLimit.truncated": True,
                            "episode": {"r": float(info["final_score"][k]), "l": self.kitchens.horizon},
                            "ego_seat": int(self.seats[k])}
            if self.ego_seat == "alternate":
                self.seats = np.where(done, 1 - self.seats, self.seats)
            if hasattr(self.partner, "episode_end"):
                self.partner.episode_end(done)
        self._obs = obs
        return self._ego_view(obs), rewards, done.copy(), infos
