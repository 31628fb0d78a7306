"""Online partner inference: which training partner does the real partner play like?

Why: the world model is conditioned on a partner id (``PlannerConfig.partner_mode = "infer"``);
at test time the partner is new, so we condition on the training partners that best explain
its recent behaviour, or compose several (paper eq. 3) with the ``mix`` weights.

Each real step, ``update`` scores the partner's action under every training partner's policy
and keeps the last K per-partner log-likelihoods (a rolling cache, so ``posterior`` costs
O(K x P) and no policy is re-run on old states). The posterior is a softmax of the summed
log-likelihoods divided by ``temperature`` (uniform prior).

Action probabilities per partner kind:

- neural (PPO, BC): the network's softmax (``probs``; BC's unstuck rule is ignored);
- scripted: a deterministic *intent* copy of the style (random actions and idle spells turned
  off) predicts the action; its own noise is put back analytically:
  ``p = (1 - r - i - eps) [a = intent] + i [a = STAY] + (r + eps) / 6`` with r the style's random
  action rate and i its stationary idle fraction ``qL / (qL + 1 - q)`` (q the chance per step of
  starting a spell, L its mean length). The intent copy is fed every real state in order, so its
  memory (collisions, waiting, detours) follows the real game;
- anything else: an epsilon-smoothed indicator of ``act_batch``.

Every probability is mixed with ``epsilon`` of uniform so no action is impossible. When the
partner's action is not given, it is recovered from two consecutive real states by trying the
36 joint actions; several partner actions may explain a transition (a move into a wall and STAY),
and the likelihood is then the probability of that set. A transition nothing explains (an
episode restart) is skipped.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from dizco_envs.overcooked.constants import DEFAULT_HORIZON, NUM_ACTIONS, Action
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.overcooked.state import EngineState

from .inverse_dynamics import InverseDynamics

STAY = int(Action.STAY)


@dataclass(frozen=True)
class InferenceConfig:
    window: int = 32           # K: real steps of evidence kept
    temperature: float = 1.0   # > 1 flattens the posterior (several partners stay plausible)
    epsilon: float = 0.05      # uniform mixture of every action distribution
    top_k: int = 3             # partners returned by ``mix``
    horizon: int = DEFAULT_HORIZON   # sets the urgency plane of the partners' observations
    seed: int = 0


class _ActionModel:
    """One training partner's action distribution, one real kitchen at a time (stateful)."""

    def __init__(self, policy, epsilon: float, layout: str, seed: int):
        from baselines.neural import NeuralPolicy
        from baselines.scripted import ScriptedPolicy
        self.obs_type = policy.obs_type
        self.eps = epsilon
        self._noise, self._idle = 0.0, 0.0
        if isinstance(policy, NeuralPolicy):
            self.kind, self.policy = "neural", policy
        elif isinstance(policy, ScriptedPolicy):
            st = policy.style
            self._noise = st.random_action_prob
            q, length = st.idle_start_prob, float(np.mean(st.idle_steps))
            self._idle = q * length / (q * length + 1 - q) if q else 0.0
            intent = replace(st, random_action_prob=0.0, idle_start_prob=0.0)
            self.kind, self.policy = "scripted", ScriptedPolicy(intent, layout, seed=seed)
        else:
            self.kind, self.policy = "indicator", policy

    def reset(self) -> None:
        self.policy.reset()

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """(6,) probabilities of the partner's next action given its observation ``obs``."""
        uniform = np.full(NUM_ACTIONS, 1.0 / NUM_ACTIONS)
        if self.kind == "neural":
            p = self.policy.probs(obs[None])[0].astype(np.float64)
            return (1 - self.eps) * p + self.eps * uniform
        a = int(self.policy.act_batch(obs[None])[0])
        p = (self._noise + self.eps) * uniform
        p[a] += 1 - self._noise - self._idle - self.eps
        p[STAY] += self._idle
        return p


class PartnerInference:
    """Posterior over training partner ids from the last K real (state, partner action) pairs."""

    def __init__(self, layout: str, partners: Sequence | None = None, cfg: InferenceConfig = InferenceConfig()):
        from baselines import registry
        self.layout_name, self.cfg = layout, cfg
        self.layout = load_layout(layout)
        entries = registry.training_population(layout) if partners is None else list(partners)
        if any(e.name in registry.HELD_OUT for e in entries):
            raise ValueError("a held-out policy cannot be a partner hypothesis")
        self.names = [e.name for e in entries]
        self.partner_ids = np.array([e.partner_id for e in entries], np.int64)
        self._models = [_ActionModel(registry.load(e.name, layout=layout, seed=cfg.seed + k),
                                     cfg.epsilon, layout, cfg.seed + k) for k, e in enumerate(entries)]
        self._inverse = InverseDynamics(self.layout, cfg.horizon)
        self._loglik: deque[np.ndarray] = deque(maxlen=cfg.window)
        self.reset()

    def reset(self) -> None:
        """A new episode: forget the evidence and every model's memory."""
        self._loglik.clear()
        for m in self._models:
            m.reset()

    @property
    def num_observations(self) -> int:
        return len(self._loglik)

    def action_probs(self, state: EngineState, ego_seat: int) -> np.ndarray:
        """(P, 6) each partner's action distribution in ``state`` (advances stateful models)."""
        views: dict[ObsType, np.ndarray] = {}
        out = np.empty((len(self._models), NUM_ACTIONS))
        for k, m in enumerate(self._models):
            if m.obs_type not in views:
                views[m.obs_type] = encode(self.layout, state, m.obs_type, self.cfg.horizon)[0, 1 - ego_seat]
            out[k] = m.probs(views[m.obs_type])
        return out

    def update(self, state: EngineState, partner_action: int | Sequence[int], ego_seat: int) -> None:
        """Add one real step: the partner took ``partner_action`` (or any of a set of them) in ``state``."""
        actions = np.atleast_1d(np.asarray(partner_action, np.int64))
        probs = self.action_probs(state, ego_seat)
        if actions.size:
            self._loglik.append(np.log(probs[:, actions].sum(axis=1)))

    def update_transition(self, state: EngineState, next_state: EngineState, ego_seat: int,
                          ego_action: int | None = None) -> np.ndarray:
        """Add one real step, recovering the partner's action from ``state -> next_state``.

        Returns the partner actions that explain the transition (empty: the step was skipped,
        though the stateful models still saw ``state``).
        """
        actions = self._inverse.consistent_partner_actions(state, next_state, ego_seat, ego_action)
        self.update(state, actions, ego_seat)
        return actions

    def log_likelihood(self) -> np.ndarray:
        """(P,) summed log-likelihood of the kept evidence under each partner."""
        if not self._loglik:
            return np.zeros(len(self._models))
        return np.sum(self._loglik, axis=0)

    def posterior(self) -> np.ndarray:
        """(P,) posterior over the partners (in manifest order; ids in ``partner_ids``)."""
        z = self.log_likelihood() / self.cfg.temperature
        z = np.exp(z - z.max())
        return z / z.sum()

    def map_partner(self) -> int:
        """The partner id of the most probable partner."""
        return int(self.partner_ids[int(np.argmax(self.posterior()))])

    def mix(self, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(ids (k,), weights (k,) summing to 1): the top-k partners, for composed guidance."""
        k = min(self.cfg.top_k if k is None else k, len(self._models))
        post = self.posterior()
        top = np.argsort(-post, kind="stable")[:k]
        return self.partner_ids[top], post[top] / post[top].sum()
