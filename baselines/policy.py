"""The one interface every player implements: scripted, BC, PPO and, later, DiZCo.

A policy plays one seat. It declares the observation it reads (``obs_type``), and offers
``reset()`` at an episode start, ``act(obs) -> int`` for one step, ``act_batch(obs) -> (k,)``
for k kitchens at once (evaluation and training against fixed partners), and SB3's
``predict`` so it drops into SB3-style loops.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dizco_envs.overcooked.observations import ObsType


@runtime_checkable
class Policy(Protocol):
    name: str
    obs_type: ObsType

    def reset(self) -> None: ...

    def act(self, observation: np.ndarray) -> int: ...

    def act_batch(self, observations: np.ndarray) -> np.ndarray: ...

    def predict(self, observation: np.ndarray, state=None, episode_start=None,
                deterministic: bool = True) -> tuple[np.ndarray, None]: ...


class PolicyBase:
    """Shared plumbing: subclasses implement ``act_batch`` (and ``reset`` if they keep state)."""

    name: str = "policy"
    obs_type: ObsType = ObsType.LOSSLESS
    obs_shape: tuple[int, ...] | None = None   # checked when set
    stateless: bool = False   # True: act_batch rows may be any subset of kitchens (no per-row memory)

    def reset(self) -> None:
        pass

    def _check(self, observations: np.ndarray, batched: bool) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float32)
        if self.obs_shape is not None:
            want = self.obs_shape
            got = obs.shape[1:] if batched else obs.shape
            if tuple(got) != tuple(want):
                raise ValueError(f"{self.name}: expected a {self.obs_type.value} observation of shape {want}, "
                                 f"got {tuple(got)}")
        return obs

    def act(self, observation: np.ndarray) -> int:
        obs = self._check(observation, batched=False)
        return int(self.act_batch(obs[None])[0])

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        want = len(self.obs_shape) if self.obs_shape is not None else None
        if want is not None and obs.ndim == want:
            return np.asarray(self.act(obs)), state
        return self.act_batch(self._check(obs, batched=True)), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, obs={self.obs_type.value})"
