"""The expert driver: deterministic optimistic planning (OPD, Hren & Munos 2008) on copies of the road.

This is the planner of rl-agents' ``DeterministicPlannerAgent`` that the paper's expert driving
data came from (rl-agents is not installable here, so it is rewritten on our merge scenario).
highway-env is deterministic given its state, so a look-ahead tree of action sequences whose
nodes hold exact copies of the simulator is a complete model of the future.

Each node stores the discounted return of its action sequence so far, ``lower`` =
sum_t gamma^t r_t (rewards clipped to [0, 1]), and the optimistic bound ``upper`` = lower +
gamma^d / (1 - gamma) (every later reward at most 1). A decision spends ``budget`` simulated
steps the way rl-agents counts them: ``budget // 5`` expansions of the leaf with the highest
upper bound, each expansion stepping one copy per available meta-action. The action played is
the root child with the best ``lower`` value (ties: higher ``upper``, then lower action id).

``lane_change_cost`` makes the planner prefer following a slower car to overtaking it (merge-v0's
own lane-change penalty, 0.05 before normalisation, is smaller than one step of the speed
reward, so the unmodified planner overtakes whenever it can - see ``dizco_agent.driving.dataset``).
``keep_lane`` forbids lane changes outright: behind a slower car the planner can only brake,
which is what a driver boxed in by traffic must do (expert data with such episodes teaches a
two-vehicle world model that braking is an answer to a car ahead, not only overtaking).

How episode ends are valued (the tail credited after a terminal node, per remaining step):

- a crash of the planned vehicle: ``crash_value`` (0 - no reward ever again, the worst outcome
  since rewards are >= 0), so any crash-free branch with a comparable start is preferred;
- passing the road end or reaching the horizon: ``finish_value``, by default the last step's
  reward repeated, so that finishing is neutral - with a zero tail (rl-agents' default) the
  planner would slow down near the end to keep collecting reward.

Other learned agents on the road are assumed to play ``partner_action`` (IDLE) in the
look-ahead; IDM/MOBIL traffic is simulated exactly. Everything is deterministic: no random
tie-breaking, so a seed fixes an expert episode.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dizco_envs.highway.scenario import ACTIONS, IDLE, MergeScenario
from dizco_envs.highway_merge_v0 import HighwayMergeParallelEnv, agent_index

LANE_CHANGES = (ACTIONS.index("LANE_LEFT"), ACTIONS.index("LANE_RIGHT"))


@dataclass(frozen=True)
class TreeSearchConfig:
    budget: int = 75                   # simulated steps per decision (paper / rl-agents: ~75)
    gamma: float = 0.7                 # discount (paper: 0.7)
    crash_value: float = 0.0           # per-step value after a crash of the planned vehicle
    finish_value: float | None = None  # per-step value after the road end / horizon; None: last reward
    partner_action: int = IDLE         # assumed action of the other learned agents in the look-ahead
    reuse_subtree: bool = False        # keep the played branch for the next decision (rl-agents "subtree")
    lane_change_cost: float = 0.0      # subtracted from the planned vehicle's reward per lane change (a preference)
    keep_lane: bool = False            # the planned vehicle may not change lanes at all (a constraint)

    def __post_init__(self):
        n = len(ACTIONS)
        if isinstance(self.budget, bool) or not isinstance(self.budget, (int, np.integer)) or self.budget < n:
            raise ValueError(f"budget must be an integer >= {n} (one expansion of {n} actions), got {self.budget!r}")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {self.gamma!r}")
        for name in ("crash_value", "finish_value"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1] (rewards are normalised), got {v!r}")
        if not 0.0 <= self.lane_change_cost <= 1.0:
            raise ValueError("lane_change_cost must be in [0, 1] (rewards are normalised), "
                             f"got {self.lane_change_cost!r}")
        if self.partner_action not in range(n):
            raise ValueError(f"partner_action must be in 0..{n - 1}, got {self.partner_action!r}")


class _Node:
    __slots__ = ("parent", "state", "children", "reward", "depth", "done", "lower", "upper")

    def __init__(self, parent: "_Node | None", state: MergeScenario, reward: float = 0.0, depth: int = 0):
        self.parent, self.state, self.children = parent, state, {}
        self.reward, self.depth, self.done = reward, depth, False
        self.lower, self.upper = 0.0, 0.0


class OptimisticPlanner:
    """The tree search itself, on a ``MergeScenario``; ``plan`` returns the best action sequence."""

    def __init__(self, cfg: TreeSearchConfig = TreeSearchConfig()):
        self.cfg = cfg
        self.root: _Node | None = None
        self.env_steps = 0                 # simulated steps of the last plan() call
        self.expansions = 0

    def reset(self) -> None:
        self.root = None

    # -- the tree -------------------------------------------------------------------------------
    def _step(self, node: _Node, vehicle: int, action: int, horizon: int) -> _Node:
        sc = node.state.clone()
        fleet = set(sc.cfg.agent_ids) - set(sc.cfg.idm_agents)
        on = {id(v) for v in sc.road.vehicles}
        actions = {i: self.cfg.partner_action for i in fleet if id(sc.fleet[i]) in on}
        if vehicle in fleet:
            actions[vehicle] = action
        sc.step_joint(actions)
        cost = self.cfg.lane_change_cost if action in LANE_CHANGES else 0.0
        reward = float(np.clip(sc.merge_reward(vehicle, action)[0] - cost, 0.0, 1.0))
        child = _Node(node, sc, reward, node.depth + 1)
        self._value(child, sc, vehicle, horizon)
        self.env_steps += 1
        return child

    def _value(self, node: _Node, sc: MergeScenario, vehicle: int, horizon: int) -> None:
        g = self.cfg.gamma
        node.lower = node.parent.lower + g ** (node.depth - 1) * node.reward
        node.upper = node.lower + g ** node.depth / (1 - g)
        crashed = sc.fleet[vehicle].crashed
        node.done = bool(crashed or sc.finished(vehicle) or sc.time >= horizon)
        if node.done:
            tail = self.cfg.crash_value if crashed else (
                node.reward if self.cfg.finish_value is None else self.cfg.finish_value)
            node.lower = node.upper = node.lower + tail * g ** node.depth / (1 - g)

    def _expand(self, node: _Node, vehicle: int, horizon: int) -> None:
        for a in node.state.available_actions(vehicle):
            if not (self.cfg.keep_lane and a in LANE_CHANGES):        # IDLE is always available
                node.children[a] = self._step(node, vehicle, a, horizon)
        self.expansions += 1

    @staticmethod
    def _backup(node: _Node | None) -> None:
        while node is not None:
            if node.children:
                node.lower = max(c.lower for c in node.children.values())
                node.upper = max(c.upper for c in node.children.values())
            node = node.parent

    @staticmethod
    def _leaves(node: _Node) -> list[_Node]:
        out, stack = [], [node]
        while stack:
            n = stack.pop()
            if n.children:
                stack.extend(n.children[a] for a in sorted(n.children, reverse=True))
            elif not n.done:
                out.append(n)
        return out

    # -- public -----------------------------------------------------------------------------------
    def plan(self, scenario: MergeScenario, vehicle: int, horizon: int | None = None,
             previous_action: int | None = None) -> list[int]:
        """Best action sequence for ``vehicle`` from ``scenario`` (not modified) within the budget."""
        horizon = scenario.cfg.horizon if horizon is None else horizon
        self.env_steps = self.expansions = 0
        root = None
        if self.cfg.reuse_subtree and self.root is not None and previous_action in self.root.children:
            cand = self.root.children[previous_action]
            if not cand.done and np.allclose(cand.state.features(), scenario.features()) \
                    and cand.state.time == scenario.time:
                root = cand
                root.parent = None
                self._refresh(root, vehicle, horizon)
        if root is None:
            root = _Node(None, scenario.clone())
        self.root = root
        for _ in range(self.cfg.budget // len(ACTIONS)):
            leaves = self._leaves(root)
            if not leaves:
                break
            best = max(leaves, key=lambda n: n.upper)     # first maximum: deterministic
            self._expand(best, vehicle, horizon)
            self._backup(best)
        return self.best_sequence()

    def _refresh(self, root: _Node, vehicle: int, horizon: int) -> None:
        root.depth, root.lower, root.upper, root.reward = 0, 0.0, 1 / (1 - self.cfg.gamma), 0.0
        stack = [root]
        while stack:
            n = stack.pop()
            for c in n.children.values():
                c.depth = n.depth + 1
                self._value(c, c.state, vehicle, horizon)
                stack.append(c)
        # Inner nodes take their children's best values again (leaves first).
        order, stack = [], [root]
        while stack:
            n = stack.pop()
            order.append(n)
            stack.extend(n.children.values())
        for n in reversed(order):
            if n.children:
                n.lower = max(c.lower for c in n.children.values())
                n.upper = max(c.upper for c in n.children.values())

    def best_sequence(self) -> list[int]:
        actions, node = [], self.root
        while node is not None and node.children:
            a = max(sorted(node.children), key=lambda k: (node.children[k].lower, node.children[k].upper))
            actions.append(a)
            node = node.children[a]
        return actions


class TreeSearchExpert:
    """The planner as a driver: ``act(env, agent)`` plans on a copy of ``env``'s road and returns an action."""

    name = "tree_search"

    def __init__(self, cfg: TreeSearchConfig = TreeSearchConfig()):
        self.cfg = cfg
        self.planner = OptimisticPlanner(cfg)
        self._last: int | None = None

    def reset(self) -> None:
        self.planner.reset()
        self._last = None

    def act(self, env: HighwayMergeParallelEnv, agent: str) -> int:
        plan = self.planner.plan(env.scenario, agent_index(agent), previous_action=self._last)
        self._last = plan[0] if plan else IDLE
        return self._last
