"""One live game: the kitchen, the person's seat and the agent's seat, stepped one tick at a time.

The server calls ``GameSession.tick()`` at a fixed rate and must never wait on the agent, so the
agent sits behind a *seat* whose ``act`` returns at once:

- ``DirectSeat``: an ordinary policy (scripted, BC, PPO): its ``act`` takes about a millisecond,
  so it is called in the tick itself. An exception falls back to STAY instead of ending the game.
- ``RuntimeSeat``: a planning agent: ``act`` pops the next action from an ``AgentRuntime``'s
  queue while the planner runs in a background thread; an empty queue is an underrun (STAY).
  Any policy whose ``act`` may be slow can be put behind one with ``async_policy=True``.

Every agent call is timed; a tick whose call took longer than ``agent_budget_ms`` is counted as
a *slow tick* (the measure of "a tick waited on the agent", which should stay 0).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dizco_envs.overcooked.constants import DELTA_TO_DIRECTION, NUM_ACTIONS, Action
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.observations import ObsType
from dizco_envs.overcooked_v0 import AGENTS, parallel_env

from ..runtime import AgentRuntime
from ..runtime_config import RuntimeConfig

STAY = int(Action.STAY)
PLAN_SHOWN = 8   # planned steps sent to the page each tick


class Seat(Protocol):
    """The agent side of a live game: ``act`` must return at once."""

    name: str
    obs_type: ObsType

    def reset(self) -> None: ...
    def act(self, observation: np.ndarray) -> int: ...
    def planned(self) -> list[int]: ...
    def summary(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


def _valid(action: Any) -> int:
    a = int(action)
    if a != action or not 0 <= a < NUM_ACTIONS:
        raise ValueError(f"action {action!r} is not in 0..{NUM_ACTIONS - 1}")
    return a


class DirectSeat:
    """An ordinary, fast policy called inside the tick; a failing call plays STAY and is counted."""

    def __init__(self, policy: Any):
        self.policy = policy
        self.name = str(getattr(policy, "name", type(policy).__name__))
        self.obs_type = ObsType.parse(getattr(policy, "obs_type", ObsType.LOSSLESS))
        self.errors = 0

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def act(self, observation: np.ndarray) -> int:
        try:
            return _valid(self.policy.act(observation))
        except Exception:   # one bad step must not end a person's game
            self.errors += 1
            return STAY

    def planned(self) -> list[int]:
        return []

    def summary(self) -> dict[str, Any]:
        return {"kind": "direct", "errors": self.errors}

    def close(self) -> None:
        pass


class RuntimeSeat:
    """A planning agent behind an ``AgentRuntime``: actions come from its queue, never from a wait.

    ``act`` is the call made each tick: the runtime's own ``act`` by default, or the owning
    policy's ``act`` (which keeps its own context, e.g. a state history, and promises to return
    from the same runtime's queue).
    """

    def __init__(self, runtime: AgentRuntime, owner: Any = None, name: str | None = None,
                 obs_type: ObsType | str | None = None):
        if not runtime.config.threaded:
            raise ValueError("live play needs an asynchronous AgentRuntime on the wall clock (RuntimeConfig("
                             "synchronous=False, simulated_latency=None): a synchronous or virtual-clock one "
                             "plans inside the tick and would stall the game")
        self.runtime, self.owner = runtime, owner
        self.name = name or str(getattr(owner, "name", "planner"))
        self.obs_type = ObsType.parse(obs_type or getattr(owner, "obs_type", ObsType.LOSSLESS))
        self._act = owner.act if owner is not None and hasattr(owner, "act") else runtime.act
        self.errors = 0

    def reset(self) -> None:
        if self.owner is not None and hasattr(self.owner, "reset"):
            self.owner.reset()
        else:
            self.runtime.reset()

    def act(self, observation: np.ndarray) -> int:
        try:
            return _valid(self._act(observation))
        except Exception:
            self.errors += 1
            return int(self.runtime.config.fallback_action)

    def planned(self) -> list[int]:
        return self.runtime.planned()

    def summary(self) -> dict[str, Any]:
        return {"kind": "runtime", "errors": self.errors, **self.runtime.stats.summary()}

    def close(self) -> None:
        """Stops re-planning and waits for the plan in flight: call it off the event loop."""
        self.runtime.close()


def policy_planner(policy: Any, hold: int = 2):
    """A planner for ``AgentRuntime`` from a one-step policy.

    The runtime drops the steps that elapsed while a plan was made, starting with the tick it was
    made for, so the policy's action is repeated ``hold`` times: a decision that lands within one
    tick is played one tick late; an older one is dropped (STAY) rather than played stale.
    """
    def plan(observation: np.ndarray) -> list[int]:
        return [_valid(policy.act(observation))] * hold
    return plan


def make_seat(policy: Any, async_policy: bool = False) -> Seat:
    """The right seat for ``policy``: its own runtime, a new runtime (``async_policy``), or direct."""
    if isinstance(policy, (DirectSeat, RuntimeSeat)):
        return policy
    if isinstance(policy, AgentRuntime):
        return RuntimeSeat(policy)
    runtime = getattr(policy, "runtime", None)
    if isinstance(runtime, AgentRuntime):
        return RuntimeSeat(runtime, owner=policy)
    if async_policy:
        rt = AgentRuntime(policy_planner(policy), RuntimeConfig(queue_size=2, replan_threshold=2))
        return RuntimeSeat(rt, name=str(getattr(policy, "name", "policy")), obs_type=getattr(policy, "obs_type", None))
    return DirectSeat(policy)


@dataclass(frozen=True)
class GameConfig:
    layout: str = "counter_circuit"
    horizon: int = 400              # steps; 400 at 6.7 steps/s is the studies' one-minute game
    fps: float = 6.7                # ticks per second (the 2019 studies ran at ~150 ms per tick)
    human_seat: str = "player_0"
    agent_budget_ms: float = 20.0   # an agent call longer than this counts as a slow tick
    seed: int = 0
    start_state: dict | None = None   # a reference state dict to start from (tests, tutorials)

    def __post_init__(self):
        if self.human_seat not in AGENTS:
            raise ValueError(f"human_seat must be one of {', '.join(AGENTS)}, got {self.human_seat!r}")
        if not 0.5 <= self.fps <= 60:
            raise ValueError(f"fps must be in 0.5..60, got {self.fps}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be positive, got {self.horizon}")


@functools.lru_cache(maxsize=None)
def _warm_up(layout: str, obs_type: str) -> None:
    """Step a throwaway kitchen once: the first step compiles and builds tables (~0.3-0.8 s), which
    must not happen inside the first tick of a game, where it would stall every game."""
    env = parallel_env(layout, horizon=2, obs_type=obs_type)
    env.reset(seed=0)
    env.step({a: STAY for a in AGENTS})


def _item(o: dict | None) -> dict | None:
    """A held or placed object as the page draws it."""
    if o is None:
        return None
    if o["name"] != "soup":
        return {"name": o["name"]}
    return {"name": "soup", "ings": [i["name"] for i in o["_ingredients"]], "tick": int(o["cooking_tick"]),
            "ready": bool(o["is_ready"])}


def view_of(state: dict) -> dict[str, Any]:
    """The slim JSON the page draws, from a reference state dict."""
    players = [{"pos": list(p["position"]), "dir": int(DELTA_TO_DIRECTION[tuple(p["orientation"])]),
                "held": _item(p["held_object"])} for p in state["players"]]
    objects = [{"pos": list(o["position"]), **_item(o)} for o in state["objects"]]
    return {"players": players, "objects": objects}


class GameSession:
    """The kitchen of one person's game. Not thread-safe: the server's event loop owns it."""

    def __init__(self, config: GameConfig, seat: Seat, partner: str):
        self.config, self.seat, self.partner = config, seat, partner
        self.layout = load_layout(config.layout)
        self.human = config.human_seat
        self.agent = AGENTS[1 - AGENTS.index(self.human)]
        self.env = parallel_env(config.layout, horizon=config.horizon, obs_type=seat.obs_type.value)
        self._pending = STAY
        self.started = False
        self.states: list[dict] = []
        self.joint_actions: list[tuple[int, int]] = []
        self.soups: list[int] = []           # soups delivered at each step
        self.agent_ms: list[float] = []      # wall time of each agent call
        self.keys_received = 0
        self.ended: str | None = None        # "finished", "closed" or "error"

    # -- the game --------------------------------------------------------------------------
    def start(self) -> dict[str, Any]:
        """Reset the kitchen and the agent; slow the first time per layout (call it off the loop)."""
        _warm_up(self.config.layout, self.seat.obs_type.value)
        options = {"state": self.config.start_state} if self.config.start_state is not None else None
        self._obs, _ = self.env.reset(seed=self.config.seed, options=options)
        self.seat.reset()
        self.states = [self.env.state_dict()]
        self.started = True
        return self.frame(None)

    def press(self, action: int) -> None:
        """The person's key; the latest one pressed before a tick is played, then it resets to STAY."""
        self._pending = _valid(action)
        self.keys_received += 1

    @property
    def timestep(self) -> int:
        return len(self.joint_actions)

    @property
    def done(self) -> bool:
        return self.ended is not None or (self.started and not self.env.agents)

    def tick(self) -> dict[str, Any]:
        """One step: the person's latest key (or STAY) and the agent's immediate action."""
        if not self.started or self.done:
            raise RuntimeError("tick() needs a started game that has not ended")
        human, self._pending = self._pending, STAY
        t0 = time.perf_counter()
        agent = self.seat.act(self._obs[self.agent])
        self.agent_ms.append((time.perf_counter() - t0) * 1000)
        self._obs, _, _, _, infos = self.env.step({self.human: human, self.agent: agent})
        self.states.append(self.env.state_dict())
        self.joint_actions.append((human, agent) if self.human == AGENTS[0] else (agent, human))
        self.soups.append(sum(i["events"].count("soup_delivery") for i in infos.values()))
        if not self.env.agents:
            self.ended = "finished"
        return self.frame({"human": human, "agent": agent})

    def frame(self, actions: dict | None) -> dict[str, Any]:
        t = int(self.states[-1]["timestep"])
        return {"type": "state", "t": t, "time_left": self.config.horizon - t, "score": self.env.score,
                "soups": int(sum(self.soups)), "actions": actions, "plan": self.seat.planned()[:PLAN_SHOWN],
                **view_of(self.states[-1])}

    def end(self, reason: str) -> None:
        if self.ended is None:
            self.ended = reason

    # -- reporting -------------------------------------------------------------------------
    @property
    def slow_ticks(self) -> int:
        return int(sum(ms > self.config.agent_budget_ms for ms in self.agent_ms))

    def summary(self) -> dict[str, Any]:
        ms = np.array(self.agent_ms or [0.0])
        return {"partner": self.partner, "layout": self.config.layout, "human_seat": self.human,
                "ended": self.ended or "playing", "steps": self.timestep, "horizon": self.config.horizon,
                "score": self.env.score, "soups": int(sum(self.soups)), "keys_received": self.keys_received,
                "slow_ticks": self.slow_ticks, "agent_call_max_ms": round(float(ms.max()), 3),
                "agent_call_p95_ms": round(float(np.percentile(ms, 95)), 3), "agent": self.seat.summary()}

    def hello(self) -> dict[str, Any]:
        """What the page needs before the first tick: the kitchen, the seats and the clock."""
        lay = self.layout
        rows = ["".join(" " if c.isdigit() else c for c in row) for row in lay.grid]
        return {"type": "hello", "layout": {"name": lay.name, "grid": rows, "width": lay.width,
                                            "height": lay.height, "cook_time": lay.cook_time,
                                            "orders": [list(o) for o in lay.orders]},
                "fps": self.config.fps, "horizon": self.config.horizon, "partner": self.partner,
                "human_index": AGENTS.index(self.human), "agent_index": AGENTS.index(self.agent)}
