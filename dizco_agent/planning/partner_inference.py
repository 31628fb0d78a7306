"""Online partner inference: which training partner does the real partner play like?

Why: the world model is conditioned on a partner id (``PlannerConfig.partner_mode = PartnerMode.INFER``);
at test time the partner is new, so we condition on the training partners that best explain
its recent behaviour, or compose several (paper eq. 3) with the ``mix`` weights.

Each real step, ``update`` scores the partner's action under every training partner's policy
and keeps the last K per-partner log-likelihoods (a rolling cache, so ``posterior`` costs
O(K x P) and no policy is re-run on old states). The posterior is a softmax of the summed
log-likelihoods divided by ``temperature`` (uniform prior).

Action probabilities per partner kind:

- neural (PPO, BC): the network's softmax (``probs``; BC's unstuck rule is ignored);
- scripted and other policies without ``probs``: a small particle filter (with one particle it
  is the epsilon-smoothed indicator of the action the policy would take). ``particles`` copies of the
  policy run as rows of one batch (one decode per step), each with its own memory and random
  draws, so the share of particles choosing an action estimates its probability, idle spells,
  random actions, waiting and stepping aside included. After each real step the particles
  whose action explains it survive and the others take over a survivor's memory (for
  policies with per-row memory arrays), so the hidden state (idle timers, detours, collision
  notes) follows the real game instead of drifting away from it.

Every probability is mixed with ``epsilon`` of uniform so no action is impossible. When the
partner's action is not given, it is recovered from two consecutive real states by trying the
36 joint actions; several partner actions may explain a transition (a move into a wall and STAY),
and the likelihood is then the probability of that set. A transition nothing explains (an
episode restart) is skipped.
"""
from __future__ import annotations

import queue
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from dizco_envs.overcooked.constants import DEFAULT_HORIZON, NUM_ACTIONS
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.overcooked.state import EngineState

from .inverse_dynamics import InverseDynamics


@dataclass(frozen=True)
class InferenceConfig:
    window: int = 32           # K: real steps of evidence kept
    temperature: float = 1.0   # > 1 flattens the posterior (several partners stay plausible)
    epsilon: float = 0.05      # uniform mixture of every action distribution
    particles: int = 16        # rows per stateful (scripted) partner model
    top_k: int = 3             # partners returned by ``mix``
    horizon: int = DEFAULT_HORIZON   # sets the urgency plane of the partners' observations
    seed: int = 0


class ScoredStep(NamedTuple):
    """One real step as partner inference saw it."""

    actions: np.ndarray   # (k,) the partner actions that explain the transition (k = 0: skipped)
    probs: np.ndarray     # (P, 6) every hypothesis's action distribution in the step's state


class _ActionModel:
    """One training partner's action distribution in one real kitchen, step after step."""

    def __init__(self, policy, cfg: InferenceConfig, seed: int):
        from baselines.neural import NeuralPolicy
        self.policy, self.obs_type, self.eps = policy, policy.obs_type, cfg.epsilon
        self.neural = isinstance(policy, NeuralPolicy)
        self.rows = 1 if self.neural else cfg.particles
        self._rng = np.random.default_rng(seed)
        self._last: np.ndarray | None = None     # each particle's action in the latest state

    def reset(self) -> None:
        self.policy.reset()
        self._last = None

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """(6,) probabilities of the partner's next action given its observation ``obs``."""
        if self.neural:
            p = self.policy.probs(obs[None])[0].astype(np.float64)
        else:
            self._last = np.asarray(self.policy.act_batch(np.repeat(obs[None], self.rows, axis=0)), np.int64)
            p = np.bincount(self._last, minlength=NUM_ACTIONS) / self.rows
        return (1 - self.eps) * p + self.eps / NUM_ACTIONS

    def observed(self, actions: np.ndarray) -> None:
        """Resample the particles: those that took one of ``actions`` replace the others."""
        if self._last is None:
            return
        keep = np.isin(self._last, actions)
        self._last = None
        if not keep.any() or keep.all():
            return
        src, dead = np.flatnonzero(keep), np.flatnonzero(~keep)
        pick = src[self._rng.integers(src.size, size=dead.size)]
        copy_rows = getattr(self.policy, "copy_rows", None)
        if copy_rows is not None:
            copy_rows(pick, dead)
            return
        # ScriptedPolicy keeps its per-row memory as arrays with the rows first.
        memory = getattr(self.policy, "_memory", None)
        for value in (vars(memory).values() if memory is not None else ()):
            if isinstance(value, np.ndarray) and value.shape[:1] == (self.rows,):
                value[dead] = value[pick]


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
        from baselines.bc import is_evaluation_only
        policies = [registry.load(e.name, layout=layout, seed=cfg.seed + k) for k, e in enumerate(entries)]
        if any(hasattr(p, "meta") and is_evaluation_only(p.meta) for p in policies):
            raise ValueError("an evaluation-only (held-out) checkpoint cannot be a partner hypothesis")
        self._models = [_ActionModel(p, cfg, cfg.seed + k) for k, p in enumerate(policies)]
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

    def update(self, state: EngineState, partner_action: int | Sequence[int], ego_seat: int) -> np.ndarray:
        """Add one real step: the partner took ``partner_action`` (or any of a set of them) in ``state``.

        Returns the (P, 6) action distributions it scored them with (each partner's, in ``state``)."""
        actions = np.atleast_1d(np.asarray(partner_action, np.int64))
        probs = self.action_probs(state, ego_seat)
        if actions.size:
            self._loglik.append(np.log(probs[:, actions].sum(axis=1)))
        for m in self._models:
            m.observed(actions)
        return probs

    def update_transition(self, state: EngineState, next_state: EngineState, ego_seat: int,
                          ego_action: int | None = None) -> ScoredStep:
        """Add one real step, recovering the partner's action from ``state -> next_state``.

        Returns the partner actions that explain the transition (empty: the step was skipped,
        though the stateful models still saw ``state``) and the (P, 6) distributions they were
        scored with.
        """
        actions = self._inverse.consistent_partner_actions(state, next_state, ego_seat, ego_action)
        return ScoredStep(actions, self.update(state, actions, ego_seat))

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


class BackgroundInference:
    """A ``PartnerInference`` fed in a thread of its own (the asynchronous runtime).

    Why: scoring one real step runs every training partner's policy (~35 ms for counter
    circuit's 24), and a real-time plan spans 3-5 steps, so draining them in the planner's
    thread added ~150 ms to every plan. Here each transition is scored as it arrives, on the
    other core, and the planner reads the latest posterior without waiting (a snapshot taken
    after each step). ``reset`` (a new episode) discards whatever of the old episode is still
    queued. One producer (the game loop calling ``submit``), one worker.
    """

    def __init__(self, inference: PartnerInference):
        self.inference = inference
        self._lock = threading.Lock()          # guards ``inference`` and the generation
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._generation = 0
        self._submitted = 0                    # written by the producer only
        self._done = 0                         # written by the worker only
        self._snapshot: tuple[np.ndarray, np.ndarray] | None = None
        self._thread = threading.Thread(target=self._run, name="partner-inference", daemon=True)
        self._thread.start()

    def submit(self, state: EngineState, next_state: EngineState, ego_seat: int) -> None:
        """Queue one real transition for scoring; returns at once."""
        self._submitted += 1
        self._queue.put((self._generation, state, next_state, ego_seat))

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            generation, state, next_state, ego_seat = item
            with self._lock:
                if generation == self._generation:   # else: queued before a reset
                    self.inference.update_transition(state, next_state, ego_seat)
                    if self.inference.num_observations:
                        self._snapshot = self.inference.mix()
            self._done += 1

    def mix(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``PartnerInference.mix()`` after the latest step scored; None before the first one."""
        return self._snapshot

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until everything submitted so far is scored (tests, diagnostics); False on timeout."""
        deadline = time.monotonic() + timeout
        while self._done < self._submitted:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.001)
        return True

    def reset(self) -> None:
        with self._lock:
            self._generation += 1
            self._snapshot = None
            self.inference.reset()

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(5)
