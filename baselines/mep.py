"""Maximum-Entropy Population (Zhao et al. 2023), the two pieces PPO needs.

Stage 1 trains population members by self-play with a population-entropy bonus: at each step
the learner's reward gains ``alpha * -log pi_bar(a|s)``, where ``pi_bar`` averages the action
distributions of the learner and of the members trained before it (members are trained one
after another, each pushed away from the conventions already in the population). With ``ramp``
the weight is ``alpha * (1 - shaped_coef)`` instead: 0 while the shaped reward teaches the game,
``alpha`` once shaping has annealed out. Trained from the start, the bonus is against earlier
members that already cook, and a newcomer is paid for every action they do not take before it
has found a soup (MEP proper trains its members together, so early on the bonus is level). On
counter circuit the ramp did not save a member whose seed finds soups only after the shaping has
gone (docs/agent_results.md has the figures). ``baselines.mep_joint`` trains the members together instead,
each round against the others' policies of the round before.
Stage 2 trains the best response against all members' init / mid / final checkpoints with
prioritized sampling: a partner is drawn with probability proportional to
``rank(1 / return) ** beta``, so the partners it scores worst with come up most.
"""
from __future__ import annotations

from collections import defaultdict, deque
from typing import Sequence

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnvWrapper

from .neural import NeuralPolicy
from .populations import PopulationPartner


class PopulationEntropyBonus(VecEnvWrapper):
    """Adds the MEP population-entropy bonus to a self-play VecEnv's rewards."""

    def __init__(self, venv, members: Sequence[NeuralPolicy], alpha: float, ramp: bool = False):
        super().__init__(venv)
        self.members = list(members)
        self.alpha = float(alpha)
        self.ramp = bool(ramp)
        self.learner = None          # the SB3 policy being trained; set by the training script
        self._obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self.last_bonus = 0.0

    def set_learner(self, policy) -> None:
        self.learner = policy

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions):
        self._actions = np.asarray(actions).reshape(-1)
        self.venv.step_async(actions)

    @torch.no_grad()
    def _mean_probs(self, obs: np.ndarray) -> np.ndarray:
        probs = [m.probs(obs) for m in self.members]
        if self.learner is not None:
            t = torch.as_tensor(obs, dtype=torch.float32, device=self.learner.device)
            probs.append(self.learner.get_distribution(t).distribution.probs.cpu().numpy())
        return np.mean(probs, axis=0)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        pbar = self._mean_probs(self._obs)
        taken = pbar[np.arange(len(self._actions)), self._actions]
        bonus = -np.log(np.clip(taken, 1e-8, 1.0))
        self.last_bonus = float(bonus.mean())
        self._obs = obs
        return obs, rewards + self.weight() * bonus.astype(np.float32), dones, infos

    def weight(self) -> float:
        """The bonus coefficient now: ``alpha``, or with ``ramp`` ``alpha * (1 - shaped_coef)``."""
        if not self.ramp:
            return self.alpha
        return self.alpha * (1.0 - float(self.venv.get_attr("shaped_coef")[0]))


class PrioritizedPartner(PopulationPartner):
    """A population whose sampling weights follow the learner's recent return with each member."""

    def __init__(self, members, num_kitchens: int, seed: int = 0, beta: float = 3.0, window: int = 20):
        super().__init__(members, num_kitchens, seed=seed)
        self.beta = float(beta)
        self.recent: dict[int, deque] = defaultdict(lambda: deque(maxlen=window))
        self._score = np.zeros(num_kitchens)

    def record(self, kitchen_returns: np.ndarray, done: np.ndarray) -> None:
        for k in np.flatnonzero(done):
            self.recent[int(self.assignment[k])].append(float(kitchen_returns[k]))

    def update_weights(self) -> np.ndarray:
        n = len(self.members)
        # Members never met yet count as hardest, so everyone gets tried.
        means = np.array([np.mean(self.recent[i]) if self.recent[i] else -1.0 for i in range(n)])
        order = np.argsort(-means)              # highest return first -> lowest rank
        ranks = np.empty(n)
        ranks[order] = np.arange(1, n + 1)      # rank n = lowest return = highest priority
        weights = ranks ** self.beta
        self.set_weights(weights)
        return self.weights
