"""Planning with the driving world model: composed guidance over N - 1 vehicles, then inverse planning.

Each decision (paper section 4.1):

1. read the raw scene (``env.state()``: every vehicle's 7 features, absolute);
2. sample ``samples`` future ego trajectories from the world model, conditioned on
   - ``mode="composed"``: every other vehicle within ``max_distance``, composed as in eq. 5
     (D_u + sum_k w (D_k - D_u); all K + 1 variants of all samples in one batched forward),
   - ``mode="nearest"``: the nearest vehicle only (the non-composed baseline: a model trained on
     two-vehicle scenes used as it was trained);
3. the inverse planner: the predicted next state is the mean over samples of step t+1; each
   available meta-action is simulated for 1 s on the ego's own controller alone
   (``scenario.simulate_alone`` - an MDPVehicle ignores other cars, so this is its exact motion
   short of a collision) and the action whose outcome is closest to the prediction in
   (x, y, vx, vy), each divided by ``match_scale``, is played. Ties go to the lower action id.

Decisions are deterministic for a given ``seed``: the noise generator is reseeded by ``reset()``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from dizco_agent.config import SamplerConfig
from dizco_envs.highway.scenario import PERCEPTION_DISTANCE, simulate_alone
from dizco_envs.highway_merge_v0 import HighwayMergeParallelEnv, agent_index

from .world_model import DrivingWorldModel

MODES = ("composed", "nearest")


@dataclass(frozen=True)
class DrivingPlannerConfig:
    mode: str = "composed"
    samples: int = 4                   # trajectories per decision; their mean next state is matched
    guidance: float = 1.0              # w per vehicle condition (eq. 5: 1)
    max_distance: float = PERCEPTION_DISTANCE   # vehicles farther away (m) are not conditioned on
    match_scale: tuple[float, float, float, float] = (1.0, 0.5, 1.0, 0.5)   # x, y (m), vx, vy (m/s)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    seed: int = 0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"unknown planner mode {self.mode!r}; use one of {', '.join(MODES)}")
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if len(self.match_scale) != 4 or min(self.match_scale) <= 0:
            raise ValueError(f"match_scale needs 4 positive scales (x, y, vx, vy), got {self.match_scale}")


def select_conditions(state: np.ndarray, ego: int, mode: str, max_distance: float) -> np.ndarray:
    """(K, 7) raw features of the vehicles the ego's prediction is conditioned on, nearest first."""
    me = state[ego]
    idx = [k for k in range(len(state)) if k != ego and state[k, 0] > 0.5]
    dist = np.array([np.hypot(*(state[k, 1:3] - me[1:3])) for k in idx])
    order = [idx[j] for j in np.argsort(dist, kind="stable") if dist[j] <= max_distance]
    if mode == "nearest":
        order = order[:1]
    return state[order].reshape(len(order), state.shape[1])


def inverse_plan(vehicle, target: np.ndarray, actions: list[int], match_scale=(1.0, 0.5, 1.0, 0.5)) -> int:
    """The meta-action among ``actions`` whose 1 s outcome is closest to ``target`` (7 raw features)."""
    scale = np.asarray(match_scale, np.float64)
    best, best_d = actions[0], np.inf
    for a in sorted(actions):
        outcome = simulate_alone(vehicle, [a])[0]
        d = float((((outcome[1:5] - target[1:5]) / scale) ** 2).sum())
        if d < best_d - 1e-12:
            best, best_d = a, d
    return best


class WorldModelPlanner:
    """A driver ``act(env, agent) -> meta-action`` planning with the (composed) world model."""

    def __init__(self, model: DrivingWorldModel, cfg: DrivingPlannerConfig = DrivingPlannerConfig()):
        self.model = model.eval()
        self.cfg = cfg
        self.name = f"dizco_{cfg.mode}"
        self.generator = torch.Generator(device=model.device)
        self.last_prediction: np.ndarray | None = None     # (samples, H, 7) of the last decision
        self.reset()

    def reset(self) -> None:
        self.generator.manual_seed(self.cfg.seed)

    def predict(self, state: np.ndarray, ego: int) -> np.ndarray:
        """(samples, H, 7) raw future trajectories of vehicle ``ego`` given the scene ``state`` (N, 7)."""
        state = np.asarray(state, np.float32)
        others = select_conditions(state, ego, self.cfg.mode, self.cfg.max_distance)
        out = self.model.sample(state[ego][None], others[None], n=self.cfg.samples, weights=self.cfg.guidance,
                                sampler=self.cfg.sampler, generator=self.generator)
        return out[0].cpu().numpy()

    def act(self, env: HighwayMergeParallelEnv, agent: str) -> int:
        i = agent_index(agent)
        traj = self.predict(env.state(), i)
        self.last_prediction = traj
        target = traj[:, 0].mean(axis=0)
        return inverse_plan(env.scenario.fleet[i], target, env.scenario.available_actions(i), self.cfg.match_scale)
