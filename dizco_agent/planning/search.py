"""Search over imagined trajectories (paper Algorithm 1).

1. The proposer gives I candidate ego plans of H actions from the recent history and a
   reward-to-go target.
2. The world model imagines J futures for every plan, all I x J in one batch.
3. Each imagined trajectory is scored by R(s, s') summed over consecutive frames
   (``PlaneReward``: deliveries, plus an optional documented shaping term).
4. The best of all I x J trajectories is grounded into real actions by inverse dynamics,
   chained along its first ``plan_steps`` frames from the REAL current state.

Ties (often: no imagined delivery within H steps) are broken by the mean return of the plan
over its J futures, then by the proposer's order, so that a plan that delivers in most
imagined futures beats one that delivers in a lucky one.

Three departures from the paper (``PlannerConfig.aggregate``, ``warm_start``, ``score_grounded``;
only the last is on by default):

- ``Aggregate.MEAN`` ranks a candidate by its mean return over its J futures instead of its
  best one. The maximum over I x J rewards luck: with a partner that acts at random in part,
  the top trajectory is mostly the one whose imagined partner happened to help.
- A ``warm`` plan (the rest of the previously chosen plan, from where the ego now is) enters as
  candidate 0 and, being first, wins ties: re-planning every few steps otherwise switches
  between plans of different intent (fetch an onion / fetch a dish) and the ego dithers. This
  is the warm start of model-predictive control.
- ``score_grounded`` scores each imagined trajectory on its real successors: the engine plays the
  candidate's own actions for the ego and, at each step, the partner action that best explains
  the imagined frame (``InverseDynamics.ground_batch``). The world model then contributes what
  only it can (what this partner will do); the ego's part is exact. Scored on the imagined frames,
  a candidate is credited for whatever its imagined future shows, and the shipped world models
  follow a replaced first action in only about a third of windows, so the imagined return says
  little about the candidate's own actions. A 32-step plan played open loop drifts from what the
  re-planning agent will do (with ``bc_train`` on counter circuit, the grounded trajectories earn
  0.46 shaped reward in their first 4 steps and 0.03-0.13 per 4 steps after step 8, the imagined
  frames 0.6-0.9 throughout), so ``grounded_steps = k`` grounds only the first k steps and scores
  the rest on the imagined frames (off: with ``bc_train`` it scored no better than grounding all H).

Shapes: history (N+1, W, H, 26); plans (I, H); futures (I, J, H, 20, W, H); returns (I, J).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dizco_envs.overcooked.state import EngineState

from ..config import Aggregate
from .inverse_dynamics import InverseDynamics
from .reward import PlaneReward


@dataclass(frozen=True)
class PartnerCondition:
    """Which partner the world model imagines: none (unconditional), one id, or a weighted mix."""

    ids: tuple[int, ...] = ()
    weights: tuple[float, ...] = ()

    @classmethod
    def unconditional(cls) -> "PartnerCondition":
        return cls()

    @classmethod
    def single(cls, partner_id: int) -> "PartnerCondition":
        return cls((int(partner_id),), (1.0,))


class Proposer(Protocol):
    # noise_head (k, 6) or None: the start of candidate 0's sampler noise (PlannerConfig.shifted_noise);
    # a proposer that samples no noise ignores it.
    def propose(self, history: np.ndarray, reward_to_go: float, n: int, seed: int,
                noise_head: Any = None) -> np.ndarray: ...


class Value(Protocol):
    def __call__(self, frames: np.ndarray) -> np.ndarray: ...     # (N, 20, W, H) real frames -> (N,)


class Imaginer(Protocol):
    def imagine(self, state: np.ndarray, plans: np.ndarray, partner: PartnerCondition, sims: int,
                seed: int) -> np.ndarray: ...


@dataclass(frozen=True)
class SearchResult:
    actions: np.ndarray      # (plan_steps,) grounded ego actions to execute
    plan: np.ndarray         # (H,) the chosen candidate as proposed
    grounded: np.ndarray     # (plan_steps,) the grounded prefix (same as ``actions``)
    returns: np.ndarray      # (I, J) imagined return of every trajectory
    best: tuple[int, int]    # (i, j) of the chosen trajectory
    plans: np.ndarray        # (I, H) all candidates (I + 1 with a warm plan, which is row 0)


def choose(returns: np.ndarray, aggregate: Aggregate = Aggregate.MAX,
           tiebreak: np.ndarray | None = None) -> tuple[int, int]:
    """The chosen (candidate, simulation) of ``returns`` (I, J).

    ``MAX``: argmax over all I x J, ties broken by the plan's mean return, then by index.
    ``MEAN``: argmax over I of the mean over J, ties broken by the plan's best return, then by
    index; j is the candidate's best simulation (the one grounded). ``tiebreak`` (I, J): a second
    score ranked the same way, consulted only between trajectories tied on ``returns`` (before
    the index)."""
    def keys(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        best, means = r.max(axis=1), r.mean(axis=1)
        return (best, means) if Aggregate(aggregate) is Aggregate.MAX else (means, best)

    tiebreak = np.zeros_like(returns) if tiebreak is None else tiebreak
    (first, second), (third, fourth) = keys(returns), keys(tiebreak)
    i = min(range(len(returns)), key=lambda k: (-first[k], -second[k], -third[k], -fourth[k], k))
    return i, min(range(returns.shape[1]), key=lambda j: (-returns[i, j], -tiebreak[i, j], j))


def first_action_votes(plans: np.ndarray, sims: int) -> np.ndarray:
    """(I, sims): for each candidate, the number of candidates (itself included) whose first
    action is the same as its own, repeated over its simulations."""
    first = np.asarray(plans)[:, 0]
    votes = (first[:, None] == first[None, :]).sum(axis=1).astype(np.float32)
    return np.repeat(votes[:, None], sims, axis=1)


def search(state: EngineState, ego_seat: int, history: np.ndarray, proposer: Proposer, imaginer: Imaginer,
           reward: PlaneReward, inverse: InverseDynamics, num_candidates: int, sims_per_candidate: int,
           plan_steps: int, reward_to_go: float, partner: PartnerCondition, seed: int = 0,
           aggregate: Aggregate = Aggregate.MAX, warm: np.ndarray | None = None,
           score_grounded: bool = False, grounded_steps: int | None = None,
           frame_tiebreak: bool = False, discount: float = 1.0, value: Value | None = None,
           value_steps: int | None = None, vote_tiebreak: bool = False,
           noise_head: Any = None) -> SearchResult:
    """Algorithm 1 from the real ``state`` (one kitchen) with the ego in seat ``ego_seat``;
    ``warm`` (H,): an extra candidate placed first (see the module docstring); ``score_grounded``:
    score each trajectory on its real successors (``InverseDynamics.ground_batch``), not on the
    imagined frames; ``grounded_steps``: only the first k steps (None: all H), the rest of the
    trajectory scored on its imagined frames; ``frame_tiebreak`` (with ``score_grounded``): rank
    trajectories tied on their grounded return by the return of their imagined frames;
    ``vote_tiebreak``: rank tied trajectories by how many candidates share their first action;
    ``discount``: step k's reward counts ``discount ** k`` (1: Algorithm 1's plain sum);
    ``value`` with ``value_steps = k`` (with ``score_grounded``): ground k steps and add
    ``discount ** k * value(k-th real successor)`` instead of scoring the rest; ``noise_head``
    (k, 6) array or tensor: the start of candidate 0's sampler noise, handed to the proposer
    (``PlannerConfig.shifted_noise``)."""
    if frame_tiebreak and vote_tiebreak:   # before any sampling: the search would be wasted
        raise ValueError("frame_tiebreak and vote_tiebreak are two rules for the same ties; pick one")
    plans = np.asarray(proposer.propose(history, reward_to_go, num_candidates, seed, noise_head=noise_head), np.int64)
    if plans.ndim != 2 or plans.shape[0] != num_candidates:
        raise ValueError(f"proposer returned plans of shape {plans.shape}, expected ({num_candidates}, H)")
    if warm is not None:
        warm = np.asarray(warm, np.int64)
        if warm.shape != plans.shape[1:]:
            raise ValueError(f"warm plan of shape {warm.shape}, expected ({plans.shape[1]},) like the proposer's")
        plans = np.concatenate([warm[None], plans])
    i_n, j_n = plans.shape[0], sims_per_candidate
    futures = np.asarray(imaginer.imagine(history[-1], plans, partner, j_n, seed))
    if futures.shape[:3] != (i_n, j_n, plans.shape[1]):
        raise ValueError(f"world model returned futures of shape {futures.shape}, expected "
                         f"({i_n}, {j_n}, {plans.shape[1]}, 20, W, H)")
    s0 = np.repeat(history[-1][None], i_n * j_n, axis=0)
    flat = futures.reshape(i_n * j_n, *futures.shape[2:])
    if score_grounded:
        k = plans.shape[1] if grounded_steps is None else min(int(grounded_steps), plans.shape[1])
        if value_steps is not None:
            if value is None:
                raise ValueError("value_steps needs a value function")
            k = min(int(value_steps), plans.shape[1])
        real = inverse.ground_batch(state, flat[:, :k], ego_seat, np.repeat(plans, j_n, axis=0))
        returns = reward.trajectory_return(s0, real, discount)
        if value_steps is not None:
            returns = returns + discount ** k * np.asarray(value(real[:, -1]), np.float32)
        elif k < plans.shape[1]:
            # The tail's transitions are the imagined ones (frame k-1 -> k on), not grounded frame
            # k-1 -> imagined frame k, which would credit whatever the two disagree about.
            returns = returns + discount ** k * reward.trajectory_return(flat[:, k - 1], flat[:, k:], discount)
        returns = returns.reshape(i_n, j_n)
    else:
        returns = reward.trajectory_return(s0, flat, discount).reshape(i_n, j_n)
    tiebreak = None
    if score_grounded and frame_tiebreak:
        tiebreak = reward.trajectory_return(s0, flat, discount).reshape(i_n, j_n)
    elif vote_tiebreak:
        tiebreak = first_action_votes(plans, j_n)
    i, j = choose(returns, aggregate, tiebreak)
    # Only the executed prefix is grounded: the rest of the plan is never played.
    grounded = inverse.ground_plan(state, futures[i, j, :plan_steps], ego_seat, plan=plans[i])
    return SearchResult(actions=grounded.ego_actions.copy(), plan=plans[i], grounded=grounded.ego_actions,
                        returns=returns, best=(i, j), plans=plans)
