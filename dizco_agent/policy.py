"""``DizcoPolicy``: the DiZCo agent behind the common policy interface.

    from dizco_agent import DizcoPolicy
    agent = DizcoPolicy.from_pretrained("counter_circuit", agent="player_0", num_candidates=10)
    action = agent.act(lossless_observation)          # in any PettingZoo loop, any partner

From observations alone: each lossless observation (ego first) is decoded into the real
symbolic state (the ego becomes seat 0), which inverse dynamics and partner inference need.
The agent keeps a short history for the proposer, counts its own steps (the timestep is not in
the observation), infers the partner's last action from consecutive states, and plans through
``AgentRuntime`` (asynchronous by default, synchronous for offline evaluation).

Partner conditioning (``PlannerConfig.partner_mode``): ``unconditional`` (the dropped id),
``infer`` (a posterior over training partners from recent history; each of the J simulations
is conditioned on an id drawn from the posterior's top-k), ``oracle`` (a given true id).

Shapes: see ``dizco_agent.config``.
"""
from __future__ import annotations

from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from baselines.policy import PolicyBase
from dizco_envs.overcooked.constants import NUM_ACTIONS, Action
from dizco_envs.overcooked.decode import decode_lossless_checked
from dizco_envs.overcooked.engine import step as engine_step
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import encode_lossless
from dizco_envs.overcooked.observations import ObsType
from dizco_envs.overcooked_v0 import AGENTS

from .config import PartnerMode, PlannerConfig, WorldConditioning
from .dataset import dynamic_planes, full_planes
from .lock_breaker import LockBreaker
from .planning.inverse_dynamics import InverseDynamics
from .planning.reward import PlaneReward, planner_reward
from .planning.search import PartnerCondition, search
from .runtime import AgentRuntime
from .runtime_config import RuntimeConfig, planner_and_runtime

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class LearnedValue:
    """The value model V as a search ``Value``: real dynamic frames (N, 20, W, H) -> (N,) values."""

    def __init__(self, model, layout):
        self.model, self.layout = model, layout

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.model(full_planes(self.layout, frames)).float().cpu().numpy()


def _remaining(seq, start: int, t: int):
    """``seq``, whose row k belongs to tick ``start + k``, from tick ``t`` on; None when none of it
    has elapsed yet or all of it has."""
    shift = t - start
    return seq[shift:] if 0 < shift < len(seq) else None


class LearnedProposer:
    """The action proposer A as a search ``Proposer``."""

    def __init__(self, model, cfg: PlannerConfig):
        self.model, self.cfg = model, cfg
        self.last_noise: torch.Tensor | None = None     # (n, H, 6) starting noise of the last call

    def propose(self, history: np.ndarray, reward_to_go: float, n: int, seed: int,
                noise_head: torch.Tensor | np.ndarray | None = None) -> np.ndarray:
        """(n, H) candidate plans; ``noise_head`` (k, 6), k <= H: the first k steps of candidate 0's
        starting noise (the rest of it, and the other candidates', drawn as without it)."""
        g = torch.Generator(device=self.model.device).manual_seed(seed)
        # The same draw the sampler would make itself, so without a head the plans are unchanged.
        noise = torch.randn((n, self.model.cfg.horizon, NUM_ACTIONS), generator=g, device=self.model.device)
        if self.cfg.proposer_temperature != 1.0:
            noise = noise * self.cfg.proposer_temperature
        if noise_head is not None:      # a head from last_noise is already at temperature
            noise_head = torch.as_tensor(noise_head, dtype=noise.dtype, device=noise.device)
            if noise_head.dim() != 2 or noise_head.shape[0] > noise.shape[1] or noise_head.shape[1] != NUM_ACTIONS:
                raise ValueError(f"noise_head of shape {tuple(noise_head.shape)}, expected (k <= "
                                 f"{noise.shape[1]}, {NUM_ACTIONS})")
            noise[0, : noise_head.shape[0]] = noise_head
        self.last_noise = noise
        hist, rtg, per_row = history[None].astype(np.float32), [reward_to_go], n
        scales = self.cfg.candidate_rtg_scales[:n]
        if scales:
            # One history row per candidate, each with its own reward-to-go. The starting noise
            # is the same draw as with one shared target, so candidate k's plan differs from the
            # default's only by its target (scale 1 gives the same plan).
            if len(scales) != n:
                raise ValueError(f"candidate_rtg_scales has {len(scales)} entries for {n} candidates")
            hist, rtg, per_row = np.repeat(hist, n, axis=0), [reward_to_go * s for s in scales], 1
        plans = self.model.sample(hist, rtg=rtg, n_samples=per_row, sampler_cfg=self.cfg.sampler,
                                  guidance=self.cfg.proposer_guidance, generator=g, noise=noise)
        return plans.cpu().numpy()[:, : self.cfg.horizon]


class LearnedImaginer:
    """The world model G as a search ``Imaginer``: all I x J futures in one batched sample."""

    def __init__(self, model, cfg: PlannerConfig):
        self.model, self.cfg = model, cfg
        self.dropped = int(model.cfg.num_partners)

    def partner_ids(self, partner: PartnerCondition, count: int, rng: np.random.Generator) -> np.ndarray:
        if not partner.ids:
            return np.full(count, self.dropped, np.int64)
        w = np.asarray(partner.weights, float)
        return np.asarray(partner.ids, np.int64)[rng.choice(len(w), size=count, p=w / w.sum())]

    def imagine(self, state: np.ndarray, plans: np.ndarray, partner: PartnerCondition, sims: int,
                seed: int) -> np.ndarray:
        i_n = plans.shape[0]
        rng = np.random.default_rng(seed)
        states = np.repeat(state[None].astype(np.float32), i_n * sims, axis=0)
        actions = np.repeat(plans, sims, axis=0)
        guidance = {"actions": self.cfg.world_guidance}
        if partner.ids:
            guidance["partner"] = self.cfg.world_guidance
        g = torch.Generator(device=self.model.device).manual_seed(seed)
        noise = None
        if self.cfg.common_noise:
            # Common random numbers: simulation j of every candidate starts from the same noise and
            # imagines the same partner id, so candidates are ranked under the same imagined luck.
            ids = np.tile(self.partner_ids(partner, sims, rng), i_n)
            base = torch.randn((sims, self.model.cfg.horizon, *self.model.frame_shape), generator=g,
                               device=self.model.device)
            noise = base.repeat(i_n, *([1] * (base.dim() - 1)))
        else:
            ids = self.partner_ids(partner, i_n * sims, rng)
        x = self.model.sample(states, actions, ids, sampler_cfg=self.cfg.world_sampler, guidance=guidance, generator=g,
                              joint=self.cfg.world_conditioning is WorldConditioning.JOINT, noise=noise)
        planes = self.model.decode_planes(x).cpu().numpy()           # (B, H, W, Hg, 26)
        return dynamic_planes(planes).reshape(i_n, sims, *planes.shape[1:2], 20, *planes.shape[2:4])


class DizcoPolicy(PolicyBase):
    """Plans with the diffusion world model and proposer; acts through the action queue."""

    obs_type = ObsType.LOSSLESS
    stateless = False
    name = "dizco"

    def __init__(self, layout: str, world_model, proposer, planner: PlannerConfig = PlannerConfig(),
                 runtime: RuntimeConfig = RuntimeConfig(), agent: str = "player_0", horizon: int = 400,
                 partner_inference=None, oracle_partner: int | None = None, value_model=None):
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; agents are {', '.join(AGENTS)}")
        if planner.plan_steps > planner.horizon:
            raise ValueError(f"plan_steps {planner.plan_steps} exceeds the horizon {planner.horizon}")
        if planner.value_steps is not None and value_model is None:
            raise ValueError("PlannerConfig.value_steps needs a value model (value_model=...)")
        if planner.partner_mode is PartnerMode.ORACLE and oracle_partner is None:
            raise ValueError("partner_mode 'oracle' needs oracle_partner (a training partner id)")
        planner = runtime.planner_for(planner)
        self.layout = load_layout(layout)
        self.obs_shape = (self.layout.width, self.layout.height, 26)
        self.agent, self.horizon = agent, horizon
        self.planner_cfg, self.runtime_cfg = planner, runtime
        self.proposer = LearnedProposer(proposer, planner) if proposer is not None else None
        self.imaginer = LearnedImaginer(world_model, planner) if world_model is not None else None
        self.reward = PlaneReward(self.layout, planner_reward(planner))
        self.value = LearnedValue(value_model, self.layout) if value_model is not None else None
        self.inverse = InverseDynamics(self.layout, horizon, margin=planner.grounding_margin)
        inference_cfg = getattr(partner_inference, "cfg", None)
        if inference_cfg is not None and inference_cfg.temperature != planner.partner_temperature:
            raise ValueError(f"the partner inference's temperature {inference_cfg.temperature} is not the "
                             f"planner's partner_temperature {planner.partner_temperature}; build one with "
                             f"InferenceConfig(temperature={planner.partner_temperature})")
        self.partner_inference = partner_inference
        # Asynchronous: the partner's steps are scored in a thread of their own, off the planner's
        # path; synchronous or on a virtual clock: in the planner's call, so that a game is reproducible.
        self._background = None
        if partner_inference is not None and runtime.threaded:
            from .planning.partner_inference import BackgroundInference
            self._background = BackgroundInference(partner_inference)
        self.oracle_partner = oracle_partner
        self.history_len = getattr(getattr(proposer, "cfg", None), "history", 4) + 1
        self.runtime = AgentRuntime(self._plan, runtime)
        self.lock_breaker = (LockBreaker(self.layout, planner.unlock_steps, hold=planner.unlock_hold)
                             if planner.unlock_steps else None)
        self._plans = 0
        self.reset()

    # -- construction from the shipped models -------------------------------------------------
    @classmethod
    def from_pretrained(cls, layout: str, agent: str = "player_0", root: Path | None = None,
                        **overrides: Any) -> "DizcoPolicy":
        """The shipped world model and proposer for ``layout``; ``overrides`` set PlannerConfig /
        RuntimeConfig fields (e.g. ``num_candidates=10, sims_per_candidate=5, synchronous=True``)."""
        from .train import load_model
        load_layout(layout)         # an unknown layout is named as such, before any model is looked for
        planner, runtime = planner_and_runtime(overrides, extra=("oracle_partner",))
        folder = (root or CHECKPOINTS) / layout
        device = str(pick_device(planner.device))
        if not (folder / "world_model.json").exists():
            raise FileNotFoundError(f"no shipped DiZCo models for layout {layout!r} (looked in {folder.name}/); "
                                    f"train them with: dizco data dizco --layout {layout} && "
                                    f"dizco train models --layout {layout} --model world_model (and --model proposer)")
        world, _ = load_model(folder / "world_model", kind="world_model", layout=layout, device=device)
        proposer, _ = load_model(folder / "proposer", kind="proposer", layout=layout, device=device)
        value = None
        if planner.value_steps is not None:
            if not (folder / "value.json").exists():
                raise FileNotFoundError(f"value_steps needs the value model {folder.name}/value.*; train it with: "
                                        f"python -m dizco_agent.train_models --layout {layout} --model value")
            value, _ = load_model(folder / "value", kind="value", layout=layout, device=device)
        inference = None
        if planner.partner_mode is PartnerMode.INFER:
            from .planning.partner_inference import InferenceConfig, PartnerInference
            inference = PartnerInference(layout, cfg=InferenceConfig(temperature=planner.partner_temperature))
        return cls(layout, world, proposer, planner, runtime, agent=agent, partner_inference=inference,
                   oracle_partner=overrides.get("oracle_partner"), value_model=value)

    # -- the policy interface -------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        self.planner_cfg = replace(self.planner_cfg, seed=seed)

    def reset(self) -> None:
        self.runtime.reset()
        self._history: deque[np.ndarray] = deque(maxlen=self.history_len)
        self._state = None
        self._t = 0
        self._transitions: deque = deque()    # (s, s') not yet scored by partner inference
        self._last_action: int | None = None
        self._partner_action = int(Action.STAY)   # the partner's last action (lookahead's guess)
        # (start tick, plan, its proposer noise or None without shifted_noise) of the last search
        self._chosen: tuple[int, np.ndarray, torch.Tensor | None] | None = None
        if self.lock_breaker is not None:
            self.lock_breaker.reset(seed=self.planner_cfg.seed)
        if self._background is not None:
            self._background.reset()
        elif self.partner_inference is not None:
            self.partner_inference.reset()

    def act(self, observation: np.ndarray) -> int:
        obs = self._check(observation, batched=False)
        decoded = decode_lossless_checked(self.layout, obs[None], timestep=self._t)
        if not decoded.valid[0]:
            raise ValueError(f"DizcoPolicy: the observation is not a valid kitchen: {decoded.reasons[0]}")
        state = decoded.state
        if self._state is not None and self.runtime.lookahead:
            seen = self.inverse.consistent_partner_actions(self._state, state, 0, self._last_action)
            self._partner_action = int(seen[0]) if len(seen) else int(Action.STAY)
        if self._state is not None and self._background is not None:
            self._background.submit(self._state, state, 0)
        elif self._state is not None and self.partner_inference is not None:
            # Scored in the planner's thread (``_plan``): running every hypothesis partner here
            # would make this call, which the game waits on, as slow as a plan.
            self._transitions.append((self._state, state))
        self._state = state
        if not self._history:
            self._history.extend([obs] * self.history_len)   # an episode start repeats the first state
        self._history.append(obs)
        context = (state, np.stack(self._history), self._t)
        self._t += 1
        self._last_action = self.runtime.act(context)
        if self.lock_breaker is not None:
            # After the runtime's tick, so its queue and counters run as without the rule; the
            # next plan starts from wherever the break took the ego.
            unlock = self.lock_breaker.observe(state)
            if unlock is not None:
                self._last_action = unlock
        return self._last_action

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        obs = self._check(observations, batched=True)
        if len(obs) != 1:
            raise ValueError("DizcoPolicy plays one kitchen per instance; use one instance per kitchen")
        return np.array([self.act(obs[0])])

    def _partner_condition(self) -> PartnerCondition:
        mode = self.planner_cfg.partner_mode
        if mode is PartnerMode.ORACLE:
            return PartnerCondition.single(self.oracle_partner)
        mixed = self._inferred_mix() if mode is PartnerMode.INFER else None
        if mixed is not None:
            ids, weights = mixed
            return PartnerCondition(tuple(int(i) for i in ids), tuple(float(w) for w in weights))
        return PartnerCondition.unconditional()

    def _inferred_mix(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Partner inference's (ids, weights) of the steps seen so far; None before any (or without it)."""
        if self._background is not None:
            return self._background.mix()
        if self.partner_inference is None:
            return None
        while self._transitions:              # deque: appended by act, drained here (thread-safe)
            prev, nxt = self._transitions.popleft()
            self.partner_inference.update_transition(prev, nxt, ego_seat=0)
        return self.partner_inference.mix() if self.partner_inference.num_observations else None

    def _predict(self, context, committed: list[int]):
        """The context ``committed`` ego actions later: the real engine stepped with them, the
        partner repeating its last action (lookahead: where the ego will be when the plan lands)."""
        state, history, t = context
        s, frames = state.copy(), list(history)
        joint = np.array([[0, self._partner_action]], np.int64)
        for a in committed:
            joint[0, 0] = int(a)
            engine_step(self.layout, s, joint, validate=False)
            frames.append(encode_lossless(self.layout, s, self.horizon)[0, 0])
        return s, np.stack(frames[len(frames) - len(history):]), t + len(committed)

    def _plan(self, context, committed: list[int] | None = None) -> np.ndarray:
        if committed:
            context = self._predict(context, committed)
        state, history, t = context
        cfg = self.planner_cfg   # as the runtime runs it (RuntimeConfig.planner_for): its plan_steps too
        self._plans += 1
        result = search(state, 0, history, self.proposer, self.imaginer, self.reward, self.inverse,
                        cfg.num_candidates, cfg.sims_per_candidate, cfg.plan_steps,
                        cfg.reward_to_go_at(t, self.horizon), self._partner_condition(),
                        seed=cfg.seed * 100_003 + self._plans,
                        aggregate=cfg.aggregate, warm=self._warm_plan(t) if cfg.warm_start else None,
                        score_grounded=cfg.score_grounded, grounded_steps=cfg.grounded_steps,
                        frame_tiebreak=cfg.frame_tiebreak, discount=cfg.discount, value=self.value,
                        value_steps=cfg.value_steps, vote_tiebreak=cfg.vote_tiebreak,
                        noise_head=self._noise_head(t) if cfg.shifted_noise else None)
        self.last_search = result
        noise = self.proposer.last_noise[result.best[0]].clone() if cfg.shifted_noise else None
        self._chosen = (t, result.plan, noise)
        return result.actions

    def _noise_head(self, t: int) -> torch.Tensor | None:
        """The starting noise of the last chosen plan from tick ``t`` on (``shifted_noise``), indexed
        by ticks like ``_warm_plan``; None before the first plan or once it is used up."""
        if self._chosen is None or self._chosen[2] is None:
            return None
        start, _, noise = self._chosen
        return _remaining(noise, start, t)

    def _warm_plan(self, t: int) -> np.ndarray | None:
        """The last chosen plan from tick ``t`` on, STAY-padded to H; None before the first plan or
        once it is used up. Indexed by ticks, so it is right in both runtimes: synchronous plans
        start ``plan_steps`` apart, asynchronous ones wherever lookahead puts the ego."""
        if self._chosen is None:
            return None
        start, plan, _ = self._chosen
        rest = _remaining(plan, start, t)
        if rest is None:
            return None
        return np.concatenate([rest, np.full(len(plan) - len(rest), int(Action.STAY), np.int64)])

    @property
    def plans_made(self) -> int:
        """Searches run so far (``last_search`` is the latest)."""
        return self._plans

    def planned(self) -> list[int]:
        return self.runtime.planned()

    def close(self) -> None:
        self.runtime.close()
        if self._background is not None:
            self._background.close()
