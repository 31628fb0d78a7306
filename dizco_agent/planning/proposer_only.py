"""``ProposerOnlyPolicy``: the learned action proposer alone, no world model and no search.

Why: the paper's "Action Proposal Model Only" row (Fig. 3, section 6.3) measures how much of
DiZCo's score comes from the proposer itself. The policy samples ONE plan from the recent
history with the reward-to-go target (the same guidance weight and sampler as inside DiZCo),
executes its first ``plan_steps`` (H_plan) actions open-loop and then samples again; only the
I x J imagined search is left out, so the difference between the two rows is the contribution of
the world model and the search. Each plays at its own best cadence: loaded with
``from_pretrained`` the proposer alone re-plans every step (``PROPOSER_ONLY_PLAN_STEPS``), DiZCo
every ``PlannerConfig.plan_steps``.

    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    agent = ProposerOnlyPolicy.from_pretrained("counter_circuit", synchronous=True)
    action = agent.act(lossless_observation)

Planning goes through ``AgentRuntime`` like ``DizcoPolicy`` (asynchronous by default,
``synchronous=True`` for offline evaluation), so its stats are comparable. One instance plays
one kitchen (it keeps the history).

Shapes: observations (W, H, 26) lossless, ego first; history (N+1, W, H, 26); plan (H,).
"""
from __future__ import annotations

from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policy import PolicyBase
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.observations import ObsType
from dizco_envs.overcooked_v0 import AGENTS

from ..config import PlannerConfig
from ..policy import CHECKPOINTS, LearnedProposer, pick_device
from ..runtime import AgentRuntime
from ..runtime_config import RuntimeConfig, planner_and_runtime

# H_plan of the proposer alone unless overridden. Picked with the training partner bc_train only
# (16 episodes per seat, the DAgger-fine-tuned proposers): counter circuit 82.5 at 2 -> 86.9 at 1,
# multi-strategy 66.9 -> 81.9 (at 4: 43.1). Full DiZCo did not gain from it (multi-strategy, 8 per
# seat: 70.0 at 2, 65.0 at 1, for twice the planning) while it scored on imagined frames; with
# grounded scoring it does (PlannerConfig.plan_steps).
PROPOSER_ONLY_PLAN_STEPS = 1


class ProposerOnlyPolicy(PolicyBase):
    """Plays the first ``plan_steps`` actions of one proposed plan, then proposes again."""

    obs_type = ObsType.LOSSLESS
    stateless = False
    name = "proposer_only"

    def __init__(self, layout: str, proposer, planner: PlannerConfig = PlannerConfig(),
                 runtime: RuntimeConfig = RuntimeConfig(), agent: str = "player_0"):
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; agents are {', '.join(AGENTS)}")
        if not 1 <= planner.plan_steps <= planner.horizon:
            raise ValueError(f"plan_steps must be in [1, {planner.horizon}], got {planner.plan_steps}")
        planner = runtime.planner_for(planner)
        self.layout = load_layout(layout)
        self.obs_shape = (self.layout.width, self.layout.height, 26)
        self.agent = agent
        self.planner_cfg, self.runtime_cfg = planner, runtime
        self.proposer = LearnedProposer(proposer, planner)
        self.history_len = int(proposer.cfg.history) + 1
        self.runtime = AgentRuntime(self._plan, runtime)
        self._plans = 0
        self.reset()

    @classmethod
    def from_pretrained(cls, layout: str, agent: str = "player_0", root: Path | None = None,
                        **overrides: Any) -> "ProposerOnlyPolicy":
        """The shipped proposer for ``layout``; ``overrides`` set PlannerConfig / RuntimeConfig fields."""
        from ..train import load_model
        overrides.setdefault("plan_steps", PROPOSER_ONLY_PLAN_STEPS)
        planner, runtime = planner_and_runtime(overrides, what="setting")
        folder = (root or CHECKPOINTS) / layout
        if not (folder / "proposer.json").exists():
            raise FileNotFoundError(f"no shipped DiZCo proposer for layout {layout!r} (looked in {folder.name}/); "
                                    f"train it with: dizco data dizco --layout {layout} && "
                                    f"python -m dizco_agent.train_models --layout {layout} --model proposer")
        model, _ = load_model(folder / "proposer", kind="proposer", layout=layout,
                              device=str(pick_device(planner.device)))
        return cls(layout, model, planner, runtime, agent=agent)

    # -- the policy interface -------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        self.planner_cfg = replace(self.planner_cfg, seed=seed)

    def reset(self) -> None:
        self.runtime.reset()
        self._history: deque[np.ndarray] = deque(maxlen=self.history_len)

    def act(self, observation: np.ndarray) -> int:
        obs = self._check(observation, batched=False)
        if not self._history:
            self._history.extend([obs] * self.history_len)   # an episode start repeats the first state
        self._history.append(obs)
        return self.runtime.act(np.stack(self._history))

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        obs = self._check(observations, batched=True)
        if len(obs) != 1:
            raise ValueError("ProposerOnlyPolicy plays one kitchen per instance; use one instance per kitchen")
        return np.array([self.act(obs[0])])

    def _plan(self, history: np.ndarray) -> np.ndarray:
        cfg = self.planner_cfg
        self._plans += 1
        plan = self.proposer.propose(history, cfg.reward_to_go, 1, seed=cfg.seed * 100_003 + self._plans)[0]
        self.last_plan = plan
        return plan[: cfg.plan_steps]

    def planned(self) -> list[int]:
        return self.runtime.planned()

    def close(self) -> None:
        self.runtime.close()
