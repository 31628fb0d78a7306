"""The asynchronous agent interface (paper section 4.2, appendix B): planning never blocks acting.

An ``ActionQueue`` holds up to ``queue_size`` planned actions. Every tick, ``AgentRuntime.act``
returns at once: the next queued action, or the fallback (STAY) when the queue is empty (an
underrun). When fewer than ``replan_threshold`` actions remain and no plan is in flight, the
runtime hands the latest observation to a background planner thread. A finished plan was made
for the tick it started at, so the steps that elapsed while it ran are dropped from its front
before it replaces the queue (staleness). A failing planner is counted and the agent keeps
acting from the queue / fallback. ``synchronous=True`` plans in the caller's thread instead
(offline evaluation: a plan is made when the queue is empty, its actions all run, nothing is
dropped); there a failing planner raises, since an evaluation that silently plays the
fallback for the rest of the game measures nothing.

``simulated_latency=k`` keeps the asynchronous semantics on a virtual clock: a plan is made in
the caller's thread when one would start and lands, with the same staleness and look-ahead
rules, exactly k ticks later (at the start of the tick k after the one it started at). A game
is then reproducible and independent of the machine's speed; a failing planner raises, as
synchronously.

With ``lookahead``, and a planner that takes a ``committed`` argument (others are called as
before), the planner is called as ``planner(observation, committed)``: ``committed``
are the queued actions expected to play while it runs (as many as the recent plans took ticks),
and it plans for the tick after them. When the plan lands, those of them not yet played stay in
front of it, and only ticks beyond them are dropped from it.

Counters (``RuntimeStats``): plans made, planner latency (ms) per plan, underruns, stale steps
dropped, planner errors.
"""
from __future__ import annotations

import inspect
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .runtime_config import RuntimeConfig

Planner = Callable[[Any], Sequence[int]]   # observation (or context) -> planned action ids


@dataclass
class RuntimeStats:
    plans: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    underruns: int = 0
    stale_dropped: int = 0
    planner_errors: int = 0
    ticks: int = 0

    def summary(self) -> dict[str, float]:
        lat = np.array(self.latencies_ms) if self.latencies_ms else np.zeros(1)
        return {"ticks": self.ticks, "plans": self.plans, "underruns": self.underruns,
                "stale_dropped": self.stale_dropped, "planner_errors": self.planner_errors,
                "latency_median_ms": float(np.median(lat)), "latency_p95_ms": float(np.percentile(lat, 95))}


class ActionQueue:
    """A bounded FIFO of planned actions that a new plan replaces whole."""

    def __init__(self, size: int):
        self.size = size
        self._q: deque[int] = deque()

    def __len__(self) -> int:
        return len(self._q)

    def pop(self) -> int | None:
        return self._q.popleft() if self._q else None

    def replace(self, actions: Sequence[int]) -> None:
        self._q = deque(int(a) for a in list(actions)[: self.size])

    def peek(self) -> list[int]:
        return list(self._q)

    def clear(self) -> None:
        self._q.clear()


class AgentRuntime:
    """Ticks the agent: immediate actions from the queue, re-planning in the background."""

    def __init__(self, planner: Planner, config: RuntimeConfig = RuntimeConfig()):
        self.planner, self.config = planner, config
        self.queue = ActionQueue(config.queue_size)
        self.stats = RuntimeStats()
        self._lock = threading.Lock()
        self._tick = 0
        self._thread: threading.Thread | None = None
        self._closed = False
        self._recent_elapsed: deque[int] = deque([1], maxlen=5)   # ticks per plan (lookahead)
        self._pending: tuple | None = None   # virtual clock: (plan, latency ms, started, committed)
        # Only asynchronous plans land late, and only a planner taking ``committed`` can use it.
        self.lookahead = config.lookahead and not config.synchronous and _takes_committed(planner)

    # -- the execution loop -------------------------------------------------------------------
    def act(self, observation: Any) -> int:
        """This tick's action; never waits for the planner (unless synchronous)."""
        if self.config.synchronous:
            if not len(self.queue):   # offline: execute the whole plan, then plan afresh
                self._plan(observation, self._tick)
        elif self.config.simulated_latency is not None:
            self._virtual_tick(observation)
        else:
            with self._lock:
                need = len(self.queue) < self.config.replan_threshold and not self.planning
            if need:
                self._start(observation)
        with self._lock:
            action = self.queue.pop()
            self._tick += 1
            self.stats.ticks += 1
            if action is None:
                self.stats.underruns += 1
                action = self.config.fallback_action
        return int(action)

    @property
    def planning(self) -> bool:
        return (self._thread is not None and self._thread.is_alive()) or self._pending is not None

    def _virtual_tick(self, observation: Any) -> None:
        """Virtual clock: land the pending plan once its latency has passed, then start the next
        one if the queue needs it (made now, landing ``simulated_latency`` ticks later)."""
        if self._pending is not None and self._tick - self._pending[2] >= self.config.simulated_latency:
            plan, latency, started, committed = self._pending
            self._pending = None
            with self._lock:
                self._land(plan, started, committed, latency)
        if self._pending is None and len(self.queue) < self.config.replan_threshold and not self._closed:
            committed = self._committed()
            self._pending = (*self._make(observation, committed), self._tick, committed)   # errors raise

    def _committed(self) -> list[int] | None:
        """The queued actions expected to play while a plan runs (lookahead), else None."""
        if not self.lookahead:
            return None
        expect = int(np.median(self._recent_elapsed))
        with self._lock:
            return self.queue.peek()[:expect]

    # -- the planning loop --------------------------------------------------------------------
    def _start(self, observation: Any) -> None:
        if self._closed:
            return
        started = self._tick
        committed = self._committed()
        self._thread = threading.Thread(target=self._plan, args=(observation, started, committed), daemon=True)
        self._thread.start()

    def _make(self, observation: Any, committed: list[int] | None) -> tuple[list[int], float]:
        """One planner call: (the plan, its latency in ms); a failing call is counted, then raised."""
        t0 = time.perf_counter()
        try:
            plan = list(self.planner(observation) if committed is None else self.planner(observation, committed))
        except Exception:
            with self._lock:
                self.stats.planner_errors += 1
            raise
        return plan, (time.perf_counter() - t0) * 1000

    def _plan(self, observation: Any, started: int, committed: list[int] | None = None) -> None:
        try:
            plan, latency = self._make(observation, committed)
        except Exception:   # a failing planner must not freeze the game: keep acting on what we have
            if self.config.synchronous:
                raise
            return
        with self._lock:
            self._land(plan, started, committed, latency)

    def _land(self, plan: list[int], started: int, committed: list[int] | None, latency: float) -> None:
        """A finished plan replaces the queue (the caller holds the lock)."""
        elapsed = self._tick - started   # ticks that passed while planning: those steps are gone
        self.stats.plans += 1
        self.stats.latencies_ms.append(latency)
        if committed is None:
            self.stats.stale_dropped += min(elapsed, len(plan))
            self.queue.replace(plan[elapsed:])
        else:                            # the plan starts after the committed actions
            self._recent_elapsed.append(elapsed)
            late = max(0, elapsed - len(committed))
            self.stats.stale_dropped += min(late, len(plan))
            self.queue.replace(self.queue.peek()[: max(0, len(committed) - elapsed)] + plan[late:])

    def planned(self) -> list[int]:
        """The actions queued now (what the agent intends to do next)."""
        with self._lock:
            return self.queue.peek()

    def wait(self, timeout: float | None = None) -> None:
        """Block until the plan in flight (if any) lands: for tests and clean shutdown. On the
        virtual clock a pending plan is already made; it lands only when its ticks have passed."""
        if self._thread is not None:
            self._thread.join(timeout)

    def reset(self) -> None:
        self.wait()
        with self._lock:
            self.queue.clear()
            self._tick = 0
            self._pending = None
        self.stats = RuntimeStats()

    def close(self) -> None:
        self._closed = True
        self.wait()


def _takes_committed(planner: Callable) -> bool:
    try:
        return "committed" in inspect.signature(planner).parameters
    except (TypeError, ValueError):      # a builtin or C callable: call it the plain way
        return False
