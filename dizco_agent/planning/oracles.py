"""Stand-ins for the learned models, for tests and ablations.

- ``EngineImaginer``: a perfect world model: the true engine with a given partner policy
  (the upper bound a learned G can reach with a known partner).
- ``RandomProposer``: uniformly random action plans (paper Fig. 4a, "random actions").
- ``GoToOnionProposer``: the paper's deterministic "go to onion" heuristic: walk to the nearest
  onion dispenser and interact, then to a pot, repeated (all candidates alike but for noise).
"""
from __future__ import annotations

import numpy as np

from baselines.policy import Policy
from dizco_envs.overcooked.constants import NUM_ACTIONS, Action, Obj, Terrain
from dizco_envs.overcooked.decode import decode_lossless
from dizco_envs.overcooked.engine import step
from dizco_envs.overcooked.layouts import Layout
from dizco_envs.overcooked.lossless import encode_lossless
from dizco_envs.overcooked.navigation import approach_table
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.overcooked.state import EngineState

from ..dataset import dynamic_planes
from .search import PartnerCondition


class EngineImaginer:
    """Imagines with the real rules: the partner seat is played by ``partner``, which reads its own
    observation type of the imagined states (so any shipped policy can be the partner model).

    The timestep of the imagined states is ``timestep`` (0 by default): it only lights the lossless
    planes' urgency channel in an episode's last steps."""

    def __init__(self, layout: Layout, partner: Policy, horizon: int = 400, timestep: int = 0):
        self.layout, self.partner, self.horizon, self.timestep = layout, partner, horizon, timestep
        self.obs_type = getattr(partner, "obs_type", ObsType.LOSSLESS)

    def imagine(self, state: np.ndarray, plans: np.ndarray, partner: PartnerCondition, sims: int,
                seed: int) -> np.ndarray:
        i_n, h = plans.shape
        base = decode_lossless(self.layout, state[None], timestep=self.timestep)   # ego = player 0
        s = EngineState.stack([base] * (i_n * sims))
        flat_plans = np.repeat(plans, sims, axis=0)
        if hasattr(self.partner, "seed"):
            self.partner.seed(seed)
        self.partner.reset()
        out = np.empty((i_n * sims, h, 20, self.layout.width, self.layout.height), np.float32)
        for k in range(h):
            views = encode(self.layout, s, self.obs_type, self.horizon)
            joint = np.stack([flat_plans[:, k], self.partner.act_batch(views[:, 1])], axis=1)
            step(self.layout, s, joint)
            out[:, k] = dynamic_planes(encode_lossless(self.layout, s, self.horizon)[:, 0])
        return out.reshape(i_n, sims, h, *out.shape[2:])


class RandomProposer:
    def __init__(self, horizon: int = 32):
        self.horizon = horizon

    def propose(self, history: np.ndarray, reward_to_go: float, n: int, seed: int,
                noise_head=None) -> np.ndarray:          # no sampler noise: the head is ignored
        return np.random.default_rng(seed).integers(NUM_ACTIONS, size=(n, self.horizon))


class GoToOnionProposer:
    """Heads for the nearest onion dispenser, then a pot, then onions again (with a little noise)."""

    def __init__(self, layout: Layout, horizon: int = 32, noise: float = 0.1):
        self.layout, self.horizon, self.noise = layout, horizon, noise
        self.action, self.cost = approach_table(layout)
        self.onions = np.flatnonzero(layout.terrain == Terrain.ONION_DISPENSER)

    def propose(self, history: np.ndarray, reward_to_go: float, n: int, seed: int,
                noise_head=None) -> np.ndarray:          # no sampler noise: the head is ignored
        rng = np.random.default_rng(seed)
        s0 = decode_lossless(self.layout, history[-1][None])
        plans = np.empty((n, self.horizon), np.int64)
        for i in range(n):
            s = s0.copy()
            for k in range(self.horizon):
                held = s.held[0, 0]
                targets = self.layout.pot_cells if held == Obj.ONION else self.onions
                cell, face = s.pos[0, 0], s.facing[0, 0]
                t = min(targets, key=lambda c: self.cost[cell, c])
                a = Action.INTERACT if self.layout.facing_cell[cell, face] == t else self.action[cell, t]
                if rng.random() < self.noise:
                    a = rng.integers(NUM_ACTIONS)
                plans[i, k] = a
                step(self.layout, s, np.array([[a, Action.STAY]]))
        return plans
