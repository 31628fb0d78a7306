"""CoMeDi-style diverse conventions (Sarkar et al. 2023): cross-play minimisation with mixed play.

Member k is trained against the members before it in three kinds of kitchen at once:

- self-play kitchens (both seats are learner slots): reward = team + shaping, as usual;
- cross-play kitchens (one learner slot, an earlier member in the other seat): reward =
  ``-xp_coef`` x team reward, so the new member's convention scores badly with the old ones;
- mixed-play kitchens (one learner slot; the other seat is played by an earlier member until a
  random switch step, then by the learner itself): reward = team + shaping after the switch.
  Mixed play makes the learner competent from states the old conventions lead to, which stops
  it from winning cross-play by sabotage rather than by a different convention.

With no earlier member the first one is plain self-play. The learner's policy (for the
post-switch seat) is handed in by the training script with ``set_learner``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from dizco_envs.overcooked.constants import DEFAULT_HORIZON
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.sb3_vec import _OvercookedSB3Base

from .policy import Policy
from .populations import PopulationPartner


class CrossPlayMinVecEnv(_OvercookedSB3Base):
    def __init__(self, num_kitchens: int, earlier: Sequence[Policy], layout: str = "counter_circuit",
                 horizon: int = DEFAULT_HORIZON, obs_type: str = "lossless", xp_frac: float = 0.25,
                 mp_frac: float = 0.25, xp_coef: float = 0.5, shaped_coef: float = 1.0, seed: int = 0):
        n_xp = int(round(num_kitchens * xp_frac)) if earlier else 0
        n_mp = int(round(num_kitchens * mp_frac)) if earlier else 0
        n_sp = num_kitchens - n_xp - n_mp
        if n_sp < 1:
            raise ValueError("cross-play and mixed-play fractions leave no self-play kitchen")
        super().__init__(num_kitchens, 2 * n_sp + n_xp + n_mp, layout, horizon, obs_type, shaped_coef)
        self.n_sp, self.n_xp, self.n_mp = n_sp, n_xp, n_mp
        self.xp_coef = float(xp_coef)
        self.rng = np.random.default_rng(seed)
        self.others = np.arange(n_sp, num_kitchens)                 # kitchens with one learner seat
        self.seats = np.arange(len(self.others)) % 2                # learner seat in those kitchens
        self.partner = PopulationPartner(list(earlier), len(self.others), seed=seed) if earlier else None
        self.switch = self._draw_switch(n_mp)
        self.learner = None

    def set_learner(self, policy) -> None:
        self.learner = policy

    def _draw_switch(self, n: int) -> np.ndarray:
        return self.rng.integers(0, self.kitchens.horizon, size=n)

    def _split(self, per_kitchen_views: np.ndarray) -> np.ndarray:
        """Slot observations: both seats of SP kitchens, then the learner seat of the others."""
        sp = per_kitchen_views[: self.n_sp].reshape(2 * self.n_sp, *per_kitchen_views.shape[2:])
        rest = per_kitchen_views[self.others, self.seats]
        return np.concatenate([sp, rest])

    def reset(self) -> np.ndarray:
        self._obs = self.kitchens.reset(seed=getattr(self, "_seeds", [None])[0])
        return self._split(self._obs)

    @torch.no_grad()
    def _learner_actions(self, obs: np.ndarray) -> np.ndarray:
        t = torch.as_tensor(obs, dtype=torch.float32, device=self.learner.device)
        return self.learner.get_distribution(t).sample().cpu().numpy()

    def step_wait(self):
        a = self._actions
        joint = np.empty((self.kitchens.num_envs, 2), np.int64)
        joint[: self.n_sp] = a[: 2 * self.n_sp].reshape(-1, 2)
        k = self.others
        if k.size:
            joint[k, self.seats] = a[2 * self.n_sp:]
            # Partner seat: an earlier member, except in mixed-play kitchens after their switch step.
            pview_all = self._obs[k, 1 - self.seats]
            partner_actions = self.partner(_Rows(k, 1 - self.seats, self.kitchens))
            t = self.kitchens.state.timestep[k[self.n_xp:]]
            switched = t >= self.switch
            if switched.any() and self.learner is not None:
                rows = self.n_xp + np.flatnonzero(switched)
                partner_actions[rows] = self._learner_actions(pview_all[rows])
            joint[k, 1 - self.seats] = partner_actions
        obs, team, _, done, info = self.kitchens.step(joint)
        shaped = info["shaped"]
        sp_rew = (team[: self.n_sp, None] + self.shaped_coef * shaped[: self.n_sp]).reshape(-1)
        own_shaped = shaped[k, self.seats] if k.size else np.zeros(0)
        xp_rew = -self.xp_coef * team[k[: self.n_xp]]
        mp_t = self.kitchens.state.timestep[k[self.n_xp:]] - 1
        after = (mp_t >= self.switch) | done[k[self.n_xp:]]
        mp_rew = np.where(after, team[k[self.n_xp:]] + self.shaped_coef * own_shaped[self.n_xp:], 0.0)
        rewards = np.concatenate([sp_rew, xp_rew, mp_rew]).astype(np.float32)
        dones = np.concatenate([np.repeat(done[: self.n_sp], 2), done[k]])
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if done.any():
            final = info["final_obs"]
            slot_views = self._split(final)
            for slot in np.flatnonzero(dones):
                kitchen = slot // 2 if slot < 2 * self.n_sp else k[slot - 2 * self.n_sp]
                infos[slot] = {"terminal_observation": slot_views[slot], "TimeLimit.truncated": True,
                               "episode": {"r": float(info["final_score"][kitchen]), "l": self.kitchens.horizon}}
            if k.size:
                ended = done[k]
                self.seats = np.where(ended, 1 - self.seats, self.seats)
                self.partner.episode_end(ended)
                mp_done = ended[self.n_xp:]
                self.switch[mp_done] = self._draw_switch(int(mp_done.sum()))
        self._obs = obs
        return self._split(obs), rewards, dones, infos


class _Rows:
    """Partner views restricted to the kitchens that have a partner seat."""

    def __init__(self, kitchens_idx: np.ndarray, seats: np.ndarray, vec):
        self.idx, self.seats, self.vec = kitchens_idx, seats, vec
        self._cache: dict = {}

    def __call__(self, obs_type):
        t = ObsType.parse(obs_type)
        if t not in self._cache:
            full = encode(self.vec.layout, self.vec.state, t, self.vec.horizon)
            self._cache[t] = full[self.idx, self.seats]
        return self._cache[t]
