"""GAMMA's partners: a trained VAE (``baselines.gamma``) playing one seat.

A policy holds one latent z per kitchen for a whole episode: GAMMA draws z ~ N(0, I), GAMMA-HA a
sample from a stored human-chunk posterior (the model's ``bank``). ``load_gamma_partner`` is the
pool hook PPO trains the GAMMA / GAMMA-HA cooperators against.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dizco_envs.overcooked.observations import ObsType

from . import gamma
from .gamma import KIND, NAMES, GammaVAE, load_vae
from .policy import PolicyBase


class VAEPolicy(PolicyBase):
    """Plays one seat by sampling pi(a | obs, z), with one z per kitchen (row) held for an episode."""

    obs_type = ObsType.LOSSLESS

    def __init__(self, model: GammaVAE, meta: dict[str, Any], bank: tuple[np.ndarray, np.ndarray] | None = None,
                 seed: int = 0):
        self.model, self.meta, self.bank = model, meta, bank
        self.name = meta.get("name", KIND)
        self.obs_shape = tuple(model.obs_shape)
        self.z: torch.Tensor | None = None
        self.seed(seed)

    def seed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.generator = torch.Generator().manual_seed(seed)

    def sample_z(self, n: int) -> torch.Tensor:
        """GAMMA: z ~ N(0, I). HA: a random stored chunk posterior, then a sample from it."""
        eps = torch.randn((n, self.model.latent_dim), generator=self.generator)
        if self.bank is None:
            return eps
        k = self.rng.integers(len(self.bank[0]), size=n)
        return torch.from_numpy(self.bank[0][k]) + torch.from_numpy(self.bank[1][k]) * eps

    def reset(self) -> None:
        self.z = None

    def reset_rows(self, rows: np.ndarray) -> None:
        """New z for the given kitchens (an index array or a boolean mask), e.g. at their episode end."""
        if self.z is None:
            return
        idx = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows, np.int64)
        if idx.size:
            self.z[idx] = self.sample_z(idx.size)

    @torch.no_grad()
    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        obs = self._check(observations, batched=True)
        if self.z is None or len(self.z) != len(obs):
            self.z = self.sample_z(len(obs))
        probs = torch.softmax(self.model.logits(torch.from_numpy(obs), self.z), -1)
        return torch.multinomial(probs, 1, generator=self.generator)[:, 0].numpy()


class VAEPartner:
    """Partner function for ``PartnerVecEnv``: the VAE policy on the partner seat's lossless view."""

    def __init__(self, policy: VAEPolicy, num_kitchens: int):
        self.policy = policy
        self.policy.z = policy.sample_z(num_kitchens)

    def __call__(self, views) -> np.ndarray:
        return self.policy.act_batch(views(ObsType.LOSSLESS))

    def episode_end(self, done: np.ndarray) -> None:
        self.policy.reset_rows(np.asarray(done, bool))


def load_gamma_policy(name: str, layout: str, seed: int = 0) -> VAEPolicy:
    if name not in NAMES:
        raise ValueError(f"unknown GAMMA model {name!r}; valid: {', '.join(NAMES)}")
    # gamma.CHECKPOINTS is read at call time, so one setting (a test's tmp dir) serves both modules.
    return VAEPolicy(*load_vae(gamma.CHECKPOINTS / layout / name, layout=layout), seed=seed)


def load_gamma_partner(name: str, layout: str, num_kitchens: int, seed: int = 0) -> VAEPartner:
    """The pool hook for ``ppo.make_env``: ``partners="gamma_vae"`` or ``"gamma_vae_ha"``."""
    return VAEPartner(load_gamma_policy(name, layout, seed), num_kitchens)
