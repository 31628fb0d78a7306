"""Inverse dynamics D(s, s_hat): the ego action that best explains an imagined next frame.

Why: the world model imagines frames, but the game needs actions (paper section 4.1, Algorithm 1
line 15). We know the true rules, so instead of learning D we search them: from the REAL
current state, all 36 joint actions are stepped in our engine at once (one batched ``step``),
the successors are encoded from the ego's view, and the ego action whose best successor (over
the partner's six actions) is closest to the imagined frame wins.

Distance: the number of mismatching cells over the 20 dynamic channels after rounding the
imagined planes to integers. Ties between ego actions are broken toward the action that is
best for the most partner actions (robust to what the partner really does), then by
``TIE_ORDER`` (doing less first: STAY, the moves, INTERACT). When a ``prior`` action is given
(the candidate plan's own action at that step) and it is among the tied ones, it wins: the
imagined frame cannot tell them apart, and the plan is the better guess than "do less".
``margin`` widens that: the prior wins while its successor is at most ``margin`` cells worse
than the best one (a world model that blurs a move into "stay" costs a few cells; 0 = ties only;
``None``: the prior always wins, and D only picks the partner action that explains the frame).

Seats: the ego may be player 0 or player 1 of the real state; planes are always ego-first
(``encode_lossless(...)[:, ego_seat]``), and actions are written into the right seat.

``ground_plan`` chains D along a whole imagined future: it steps the real engine with the chosen
ego action and the partner action that best explains the imagined frame, and continues from
that successor, so each step is grounded in a reachable state, not in the imagination.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dizco_envs.overcooked.constants import DEFAULT_HORIZON, NUM_ACTIONS, Action
from dizco_envs.overcooked.engine import step
from dizco_envs.overcooked.layouts import Layout, load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS, encode_lossless
from dizco_envs.overcooked.state import EngineState

from ..config import DYNAMIC_CHANNELS
from ..dataset import dynamic_planes

TIE_ORDER = (Action.STAY, Action.NORTH, Action.SOUTH, Action.EAST, Action.WEST, Action.INTERACT)
_RANK = np.empty(NUM_ACTIONS, np.int64)
_RANK[[int(a) for a in TIE_ORDER]] = np.arange(NUM_ACTIONS)
# Row j of the 36 successors is ego action j // 6 with partner action j % 6.
JOINT = np.array([(e, p) for e in range(NUM_ACTIONS) for p in range(NUM_ACTIONS)], np.int64)


@dataclass(frozen=True)
class Successors:
    """The 36 successors of one real kitchen, row j = joint action ``JOINT[j]`` (ego, partner)."""

    state: EngineState       # 36 kitchens
    planes: np.ndarray       # (36, 20, W, H) ego-view dynamic planes
    team_reward: np.ndarray  # (36,)


@dataclass(frozen=True)
class Inference:
    ego_action: int
    partner_action: int      # the partner action that best explains s_hat given ``ego_action``
    distance: int            # mismatching cells of that successor
    successor: EngineState   # the real successor for (ego_action, partner_action), one kitchen
    distances: np.ndarray    # (6, 6) mismatch count per (ego, partner) action


@dataclass(frozen=True)
class GroundedPlan:
    ego_actions: np.ndarray       # (H,)
    partner_actions: np.ndarray   # (H,)
    distances: np.ndarray         # (H,) mismatch of each grounded step with its imagined frame
    states: EngineState           # H kitchens: the grounded successors s_1..s_H


class InverseDynamics:
    """D(s, s_hat) and ``ground_plan`` for one layout (``horizon`` sets the urgency plane)."""

    def __init__(self, layout: str | Layout, horizon: int = DEFAULT_HORIZON, margin: int | None = 0):
        if margin is not None and margin < 0:
            raise ValueError(f"margin must be >= 0 cells or None (always the prior), got {margin}")
        self.layout = load_layout(layout) if isinstance(layout, str) else layout
        self.horizon, self.margin = int(horizon), (None if margin is None else int(margin))
        self._rows = np.zeros(len(JOINT), np.int64)

    def successors(self, state: EngineState, ego_seat: int) -> Successors:
        """Step one real kitchen under all 36 joint actions (one batched engine call)."""
        if state.num_envs != 1:
            raise ValueError(f"inverse dynamics works on one kitchen, got {state.num_envs}")
        if ego_seat not in (0, 1):
            raise ValueError(f"ego_seat must be 0 or 1, got {ego_seat}")
        s = state.select(self._rows)
        actions = np.empty_like(JOINT)
        actions[:, ego_seat], actions[:, 1 - ego_seat] = JOINT[:, 0], JOINT[:, 1]
        result = step(self.layout, s, actions, validate=False)
        planes = dynamic_planes(encode_lossless(self.layout, s, self.horizon)[:, ego_seat])
        return Successors(state=s, planes=planes, team_reward=result.team_reward)

    def _frame(self, s_hat) -> np.ndarray:
        x = s_hat.detach().float().cpu().numpy() if hasattr(s_hat, "detach") else np.asarray(s_hat)
        lay = self.layout
        if x.shape == (lay.width, lay.height, NUM_CHANNELS):
            x = dynamic_planes(x)
        want = (len(DYNAMIC_CHANNELS), lay.width, lay.height)
        if x.shape != want:
            raise ValueError(f"an imagined frame must have shape {want} (or full planes), got {x.shape}")
        return np.rint(x)

    def infer(self, state: EngineState, s_hat, ego_seat: int, prior: int | None = None) -> Inference:
        """D(s, s_hat): the ego action (and partner action) whose successor best matches ``s_hat``."""
        succ = self.successors(state, ego_seat)
        target = self._frame(s_hat)
        dist = (succ.planes != target).reshape(len(JOINT), -1).sum(axis=1).reshape(NUM_ACTIONS, NUM_ACTIONS)
        ego = self._pick_ego(dist, prior, self.margin)
        partner = int(min(np.flatnonzero(dist[ego] == dist[ego].min()), key=lambda a: _RANK[a]))
        j = ego * NUM_ACTIONS + partner
        return Inference(ego_action=ego, partner_action=partner, distance=int(dist[ego, partner]),
                         successor=succ.state.select(j), distances=dist)

    __call__ = infer

    @staticmethod
    def _pick_ego(dist: np.ndarray, prior: int | None = None, margin: int | None = 0) -> int:
        best = dist.min(axis=1)                                  # (6,) best over partner actions
        if prior is not None and (margin is None or best[int(prior)] <= best.min() + margin):
            return int(prior)
        tied = np.flatnonzero(best == best.min())
        if tied.size == 1:
            return int(tied[0])
        # Among tied ego actions: how many partner actions each one is the best response to.
        wins = (dist == dist.min(axis=0, keepdims=True)).sum(axis=1)
        return int(min(tied, key=lambda a: (-wins[a], _RANK[a])))

    def ground_plan(self, state: EngineState, imagined_future, ego_seat: int,
                    plan: np.ndarray | None = None) -> GroundedPlan:
        """(H,) ego actions chained along ``imagined_future`` (H, 20, W, H) from the real ``state``;
        ``plan`` (>= H,) the candidate's actions, used as the prior that breaks ties."""
        frames = imagined_future.detach().float().cpu().numpy() if hasattr(imagined_future, "detach") \
            else np.asarray(imagined_future)
        h = frames.shape[0]
        ego, partner, dist = (np.empty(h, np.int64) for _ in range(3))
        states = []
        s = state
        for k in range(h):
            inf = self.infer(s, frames[k], ego_seat, None if plan is None else int(plan[k]))
            ego[k], partner[k], dist[k] = inf.ego_action, inf.partner_action, inf.distance
            s = inf.successor
            states.append(s)
        return GroundedPlan(ego_actions=ego, partner_actions=partner, distances=dist,
                            states=EngineState.stack(states))

    def ground_batch(self, state: EngineState, futures: np.ndarray, ego_seat: int, plans: np.ndarray) -> np.ndarray:
        """(N, H, 20, W, H) the real successors of N imagined trajectories played with their plans.

        Trajectory n starts at the real ``state`` (one kitchen); at step k its ego plays
        ``plans[n, k]`` and the partner plays the action whose real successor best matches the
        imagined frame ``futures[n, k]`` (ties by ``TIE_ORDER``), as ``ground_plan`` does with
        ``margin=None``; it continues from that successor. One engine call of N x 6 kitchens per
        step. What the planner scores with ``PlannerConfig.score_grounded``: a world model that
        drifts from the ego's plan or imagines an impossible delivery scores nothing for it."""
        fut = np.rint(futures.detach().float().cpu().numpy() if hasattr(futures, "detach") else np.asarray(futures))
        plans = np.asarray(plans, np.int64)
        n, h = fut.shape[:2]
        if plans.shape[0] != n or plans.shape[1] < h:
            raise ValueError(f"plans {plans.shape} do not cover futures {fut.shape[:2]} (N, H)")
        if state.num_envs != 1:
            raise ValueError(f"inverse dynamics works on one kitchen, got {state.num_envs}")
        partner = np.tile(np.arange(NUM_ACTIONS), n)
        order = _RANK[np.arange(NUM_ACTIONS)]                    # tie-break: smaller rank first
        s = state.select(np.zeros(n, np.int64))
        out = np.empty((n, h, *fut.shape[2:]), np.float32)
        for k in range(h):
            rows = s.select(np.repeat(np.arange(n), NUM_ACTIONS))
            actions = np.empty((n * NUM_ACTIONS, 2), np.int64)
            actions[:, ego_seat], actions[:, 1 - ego_seat] = np.repeat(plans[:, k], NUM_ACTIONS), partner
            step(self.layout, rows, actions, validate=False)
            planes = dynamic_planes(encode_lossless(self.layout, rows, self.horizon)[:, ego_seat])
            dist = (planes.reshape(n, NUM_ACTIONS, -1) != fut[:, k].reshape(n, 1, -1)).sum(axis=2)
            best = np.lexsort((np.broadcast_to(order, dist.shape), dist), axis=1)[:, 0]
            pick = np.arange(n) * NUM_ACTIONS + best
            s = rows.select(pick)
            out[:, k] = planes[pick]
        return out

    def consistent_partner_actions(self, state: EngineState, next_state: EngineState, ego_seat: int,
                                   ego_action: int | None = None) -> np.ndarray:
        """The partner actions that (with the given or any ego action) lead exactly to ``next_state``.

        Empty when no joint action explains the pair (e.g. the episode restarted in between).
        """
        succ = self.successors(state, ego_seat)
        ok = succ.state.equal(next_state)
        if ego_action is not None:
            ok &= JOINT[:, 0] == int(ego_action)
        return np.unique(JOINT[ok, 1])
