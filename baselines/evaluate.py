"""Play two policies together for a number of episodes and report the team reward.

All episodes run at once in the batched engine: row k of every ``act_batch`` call is kitchen k
for the whole episode, so stateful policies (stuck detection, scripted plans) can keep per-row
memory between ``reset()`` calls.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from dizco_envs.overcooked.constants import DEFAULT_HORIZON
from dizco_envs.overcooked.observations import encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv

from .policy import Policy


@dataclass(frozen=True)
class PairResult:
    layout: str
    player_0: str
    player_1: str
    returns: tuple[float, ...]   # team reward (sum of deliveries) per episode

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    def __str__(self) -> str:
        return (f"{self.player_0} + {self.player_1} on {self.layout}: "
                f"{self.mean:.1f} ± {self.std:.1f} (n={len(self.returns)})")


def _seed(policy: Policy, seed: int) -> None:
    if hasattr(policy, "seed"):
        policy.seed(seed)


def play_steps(layout: str, player_0: Policy, player_1: Policy, episodes: int = 20, seed: int = 0,
               horizon: int = DEFAULT_HORIZON) -> Iterator[tuple[OvercookedVectorEnv, np.ndarray, np.ndarray]]:
    """Step ``episodes`` kitchens of ``player_0`` (seat 0) with ``player_1`` (seat 1) from the start
    state for ``horizon`` steps; after each step yield (the env, the joint actions (B, 2), the team
    rewards (B,)), for callers that watch the game as well as score it."""
    vec = OvercookedVectorEnv(episodes, layout=layout, horizon=horizon, encode_obs=False)
    vec.reset(seed=seed)
    _seed(player_0, seed)
    _seed(player_1, seed + 1)
    player_0.reset()
    player_1.reset()
    for _ in range(horizon):
        views: dict = {}
        actions = np.empty((episodes, 2), np.int64)
        for seat, policy in enumerate((player_0, player_1)):
            if policy.obs_type not in views:
                views[policy.obs_type] = encode(vec.layout, vec.state, policy.obs_type, horizon)
            actions[:, seat] = policy.act_batch(views[policy.obs_type][:, seat])
        _, rewards, _, _, _ = vec.step(actions)
        yield vec, actions, rewards


def play_pair(layout: str, player_0: Policy, player_1: Policy, episodes: int = 20, seed: int = 0,
              horizon: int = DEFAULT_HORIZON) -> PairResult:
    """``episodes`` episodes of ``player_0`` (seat 0) with ``player_1`` (seat 1), run in parallel."""
    totals = np.zeros(episodes)
    for _, _, rewards in play_steps(layout, player_0, player_1, episodes, seed, horizon):
        totals += rewards
    return PairResult(layout, player_0.name, player_1.name, tuple(float(x) for x in totals))


def play_both_seats(layout: str, ego: Policy, partner: Policy, episodes: int = 20, seed: int = 0,
                    horizon: int = DEFAULT_HORIZON) -> tuple[PairResult, PairResult]:
    """The pair with ``ego`` as player_0, then as player_1 (half the episodes... each gets ``episodes``)."""
    return (play_pair(layout, ego, partner, episodes, seed, horizon),
            play_pair(layout, partner, ego, episodes, seed + 1000, horizon))
