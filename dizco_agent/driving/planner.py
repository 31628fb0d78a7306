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
   With ``safety_ttc > 0`` (our addition, not the paper's: off by default) the match is taken
   only over the actions whose 1 s outcome keeps a time-to-collision of at least ``safety_ttc``
   seconds to every other vehicle in the ego's lane at that moment, the others extrapolated at
   constant velocity, and whose whole 1 s path (frame by frame) never comes beside another car
   within a margin (``safety.safe_actions``); when none does, over those with the largest time
   (then the largest gap). A car on the access ramp counts as in the right lane, which the ramp
   ends in. A one-step check against a myopic model of the others: it catches closing on a slower
   car and cutting across one, not every conflict of two lane changes. ``safety_brake_gap > 0``
   checks the cars ahead for braking room instead (``safety.py``; measured, not better), and
   ``safety_strict_lane_change`` holds its lane changes to the time to collision too (measured: more
   crashes). With merge-v0's speed
   grid the slowest target speed is 20 m/s, so the ego cannot brake below it: the env's
   ``target_speeds`` (``benchmarks.driving --target-speeds``) widens the grid. The values used in
   results were picked on driving seeds 20000.. (``benchmarks.driving`` evaluates on 10000..).

``mode="product"`` (our addition) composes at the level of the decision instead of the noise:
eq. 5 sums what each condition adds to the unconditional prediction, so a condition that predicts
what the unconditional model does (a car beside: keep the lane, as without it) adds nothing and
cannot veto what another one adds (a slow car ahead: change lanes) - ``benchmarks.driving_probe``
measured exactly that. Eq. 4's product p(a | c_1..c_K) ~ p(a) prod_k p(a | c_k) / p(a) can veto:
each vehicle's condition alone gives ``samples`` futures (plain CFG on that one vehicle), every
sampled next state votes for the meta-action whose 1 s outcome it is closest to, the votes are
smoothed into a distribution over the available actions (``product_alpha`` pseudo-counts), the
unconditional model's votes likewise give p(a), and the action of the largest
sum_k log p(a | c_k) - (K - 1) log p(a) is played (ties: lower id). An action one vehicle's
model never predicts is then all but ruled out whatever the others predict. Measured
(``benchmarks.driving --methods dizco_product``; docs/driving_results.md): no better than eq. 5, because the
shipped model has no braking to fall back on once a lane change is vetoed.

Decisions are deterministic for a given ``seed``: the noise generator is reseeded by ``reset()``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from dizco_agent.config import SamplerConfig
from dizco_envs.highway.scenario import PERCEPTION_DISTANCE, simulate_alone
from dizco_envs.highway_merge_v0 import HighwayMergeParallelEnv, agent_index

from .safety import DECISION_S, SafetyRule, braking_paths, safe_actions
from .world_model import DrivingWorldModel

MODES = ("composed", "nearest", "product")


@dataclass(frozen=True)
class DrivingPlannerConfig:
    mode: str = "composed"
    samples: int = 4                   # trajectories per decision; their mean next state is matched
    guidance: float = 1.0              # w per vehicle condition (eq. 5: 1)
    max_distance: float = PERCEPTION_DISTANCE   # vehicles farther away (m) are not conditioned on
    match_scale: tuple[float, float, float, float] = (1.0, 0.5, 1.0, 0.5)   # x, y (m), vx, vy (m/s)
    safety_ttc: float = 0.0            # s; 0 = the paper's inverse planner, no safety filter
    safety_brake_gap: float = 0.0      # m; > 0: cars ahead are checked for braking room instead (safety.py)
    safety_lead_decel: bool = False    # the braking rule extrapolates the others' observed deceleration
    safety_strict_lane_change: bool = False   # with the braking rule: lane changes keep the TTC margin ahead too,
                                              # and the fallback keeps the lane (safety.py)
    product_alpha: float = 0.5         # mode "product": pseudo-count per action of each vote distribution
    product_prior: float = 1.0         # mode "product": exponent of eq. 4's 1 / p(a)^(K - 1) (0: plain product)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    seed: int = 0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"unknown planner mode {self.mode!r}; use one of {', '.join(MODES)}")
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if self.max_distance <= 0:
            raise ValueError(f"max_distance must be > 0 metres, got {self.max_distance}")
        if self.guidance < 0:
            raise ValueError(f"guidance must be >= 0 (0: the unconditional prediction), got {self.guidance}")
        self.safety_rule   # built once here: the rule refuses bad values (safety.SafetyRule)
        if self.product_alpha <= 0:
            raise ValueError(f"product_alpha must be > 0 (a zero count would make log p = -inf), "
                             f"got {self.product_alpha}")
        if len(self.match_scale) != 4 or min(self.match_scale) <= 0:
            raise ValueError(f"match_scale needs 4 positive scales (x, y, vx, vy), got {self.match_scale}")

    @property
    def safety_rule(self) -> SafetyRule:
        """The inverse planner's filter, from the ``safety_*`` fields (``safety.SafetyRule``)."""
        return SafetyRule(ttc=self.safety_ttc, brake_gap=self.safety_brake_gap,
                          strict_lane_change=self.safety_strict_lane_change)


def select_conditions(state: np.ndarray, ego: int, mode: str, max_distance: float) -> np.ndarray:
    """(K, 7) raw features of the vehicles the ego's prediction is conditioned on, nearest first."""
    me = state[ego]
    idx = [k for k in range(len(state)) if k != ego and state[k, 0] > 0.5]
    dist = np.array([np.hypot(*(state[k, 1:3] - me[1:3])) for k in idx])
    order = [idx[j] for j in np.argsort(dist, kind="stable") if dist[j] <= max_distance]
    if mode == "nearest":
        order = order[:1]
    return state[order].reshape(len(order), state.shape[1])


def closest_actions(outcomes: dict[int, np.ndarray], targets: np.ndarray, match_scale=(1.0, 0.5, 1.0, 0.5)
                    ) -> np.ndarray:
    """For every row of ``targets`` (..., 7 raw features), the action of ``outcomes`` (action -> its
    1 s outcome (7,)) closest in (x, y, vx, vy) / ``match_scale``; ties go to the lower id."""
    ids = sorted(outcomes)
    out = np.stack([np.asarray(outcomes[a], np.float64)[1:5] for a in ids])               # (A, 4)
    d = ((((np.asarray(targets, np.float64)[..., None, 1:5] - out) / np.asarray(match_scale)) ** 2).sum(-1))
    return np.asarray(ids)[d.argmin(-1)]                                                  # argmin: first = lowest id


def vote_distribution(votes: np.ndarray, actions: list[int], alpha: float) -> np.ndarray:
    """(len(actions),) smoothed share of ``votes`` (action ids) per action: (count + alpha) / (n + A alpha)."""
    counts = np.array([(np.asarray(votes) == a).sum() for a in actions], np.float64)
    return (counts + alpha) / (counts.sum() + alpha * len(actions))


def product_choice(conditional: np.ndarray, unconditional: np.ndarray, prior: float = 1.0) -> int:
    """Index of the action maximising sum_k log p(a | c_k) - (K - 1) log p(a) (eq. 4's product of the
    per-vehicle conditionals over the prior), ``conditional`` (K, A) and ``unconditional`` (A,)
    distributions; ties go to the lower index."""
    k = len(conditional)
    score = np.log(conditional).sum(0) - prior * (k - 1) * np.log(unconditional)
    return int(np.flatnonzero(score >= score.max() - 1e-9)[0])


def action_paths(vehicle, actions: list[int]) -> dict[int, np.ndarray]:
    """Each action's 1 s path (F, 7) of the ego's own controller alone, one row per frame."""
    return {a: simulate_alone(vehicle, [a], every_frame=True)[0] for a in sorted(actions)}


def allowed_actions(paths: dict[int, np.ndarray], others: np.ndarray | None, rule: SafetyRule = SafetyRule(),
                    vehicle=None, decel: np.ndarray | None = None) -> list[int]:
    """The actions of ``paths`` the planner may play: all of them, or with the filter ``rule`` on and
    other vehicles ``others`` (K, 7) present, the ``safe_actions``; with ``rule.brake_gap > 0`` the
    cars ahead are checked for braking room (the braking paths of ``vehicle``; ``decel`` (K,) the
    others' observed deceleration or None)."""
    if rule.on and others is not None and len(others):
        braking = braking_paths(vehicle, list(paths)) if rule.brake_gap > 0 else None
        return safe_actions(paths, others, rule, braking, decel)
    return sorted(paths)


def inverse_plan(vehicle, target: np.ndarray, actions: list[int], match_scale=(1.0, 0.5, 1.0, 0.5),
                 others: np.ndarray | None = None, rule: SafetyRule = SafetyRule(),
                 decel: np.ndarray | None = None) -> int:
    """The meta-action among ``actions`` whose 1 s outcome is closest to ``target`` (7 raw features);
    with the filter ``rule`` on, only among ``safe_actions`` with respect to ``others`` (K, 7)."""
    scale = np.asarray(match_scale, np.float64)
    paths = action_paths(vehicle, actions)
    actions = allowed_actions(paths, others, rule, vehicle, decel)
    best, best_d = actions[0], np.inf
    for a in sorted(actions):
        outcome = paths[a][-1]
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
        self.previous_state: np.ndarray | None = None      # (N, 7) scene of the last decision
        self.reset()

    def reset(self) -> None:
        self.generator.manual_seed(self.cfg.seed)
        self.previous_state = None

    def decelerations(self, state: np.ndarray, ego: int) -> np.ndarray | None:
        """(N - 1,) the other vehicles' deceleration (m/s^2, <= 0) since the last decision, for the
        braking rule (``safety_lead_decel``); None when it is off or there is no last decision."""
        if not self.cfg.safety_lead_decel:
            return None
        previous, self.previous_state = self.previous_state, np.array(state, np.float64)
        if previous is None or previous.shape != state.shape:
            return None
        both = (previous[:, 0] > 0.5) & (state[:, 0] > 0.5)
        decel = np.where(both, np.minimum(state[:, 3] - previous[:, 3], 0.0) / DECISION_S, 0.0)
        return np.delete(decel, ego)

    def predict(self, state: np.ndarray, ego: int) -> np.ndarray:
        """(samples, H, 7) raw future trajectories of vehicle ``ego`` given the scene ``state`` (N, 7)."""
        state = np.asarray(state, np.float32)
        others = select_conditions(state, ego, self.cfg.mode, self.cfg.max_distance)
        out = self.model.sample(state[ego][None], others[None], n=self.cfg.samples, weights=self.cfg.guidance,
                                sampler=self.cfg.sampler, generator=self.generator)
        return out[0].cpu().numpy()

    def act(self, env: HighwayMergeParallelEnv, agent: str) -> int:
        i = agent_index(agent)
        state = env.state()
        decel = self.decelerations(state, i)
        if self.cfg.mode == "product":
            return self._act_product(env, i, np.asarray(state, np.float32), decel)
        traj = self.predict(state, i)
        self.last_prediction = traj
        others = np.delete(state, i, axis=0)
        target = traj[:, 0].mean(axis=0)
        return inverse_plan(env.scenario.fleet[i], target, env.scenario.available_actions(i), self.cfg.match_scale,
                            others=others, rule=self.cfg.safety_rule, decel=decel)

    def _act_product(self, env: HighwayMergeParallelEnv, i: int, state: np.ndarray,
                     decel: np.ndarray | None = None) -> int:
        """Mode "product" (module docstring): per-vehicle votes over the actions, multiplied."""
        cfg = self.cfg
        others = select_conditions(state, i, "composed", cfg.max_distance)             # (K, 7)
        ego = state[i][None]
        kw = dict(n=cfg.samples, weights=cfg.guidance, sampler=cfg.sampler, generator=self.generator)
        uncond = self.model.sample(ego, np.zeros((1, 0, state.shape[1]), np.float32), **kw)[0].cpu().numpy()
        if len(others):   # one batch: row k is the ego conditioned on vehicle k alone
            cond = self.model.sample(np.repeat(ego, len(others), 0), others[:, None], **kw).cpu().numpy()
        else:
            cond = uncond[None]
        self.last_prediction = cond.reshape(-1, *cond.shape[2:])
        paths = action_paths(env.scenario.fleet[i], env.scenario.available_actions(i))
        actions = allowed_actions(paths, np.delete(state, i, axis=0), cfg.safety_rule, env.scenario.fleet[i], decel)
        outcomes = {a: paths[a][-1] for a in actions}
        p_cond = np.stack([vote_distribution(closest_actions(outcomes, c[:, 0], cfg.match_scale), actions,
                                             cfg.product_alpha) for c in cond])
        p_u = vote_distribution(closest_actions(outcomes, uncond[:, 0], cfg.match_scale), actions, cfg.product_alpha)
        return actions[product_choice(p_cond, p_u, cfg.product_prior)]
