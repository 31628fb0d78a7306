"""The asynchronous action queue under fast, slow and failing planners."""
from __future__ import annotations

import threading
import time

import pytest

from dizco_agent.runtime import ActionQueue, AgentRuntime
from dizco_agent.runtime_config import RuntimeConfig


def test_queue_replaces_whole_and_is_bounded():
    q = ActionQueue(4)
    q.replace([1, 2, 3, 4, 5, 6])
    assert q.peek() == [1, 2, 3, 4]
    assert q.pop() == 1
    q.replace([5])
    assert q.peek() == [5] and q.pop() == 5 and q.pop() is None


def test_synchronous_mode_plans_in_the_callers_thread():
    calls = []

    def planner(obs):
        calls.append(threading.current_thread())
        return [obs] * 8

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=4, synchronous=True))
    actions = [rt.act(2) for _ in range(10)]
    assert actions == [2] * 10
    assert all(t is threading.main_thread() for t in calls)
    assert rt.stats.underruns == 0 and rt.stats.stale_dropped == 0


def test_slow_planner_never_blocks_and_stale_steps_are_dropped():
    release = threading.Event()

    def planner(obs):
        release.wait(5)
        return list(range(10))   # a plan made for the tick planning started at

    rt = AgentRuntime(planner, RuntimeConfig(queue_size=32, replan_threshold=2, fallback_action=4))
    t0 = time.perf_counter()
    first = [rt.act(None) for _ in range(3)]          # planner is stuck: every tick falls back at once
    assert time.perf_counter() - t0 < 0.5
    assert first == [4, 4, 4] and rt.stats.underruns == 3
    release.set()
    rt.wait(5)
    # 3 ticks passed while planning: actions 0, 1, 2 are stale, the queue starts at 3.
    assert rt.planned()[0] == 3 and rt.stats.stale_dropped == 3
    assert rt.act(None) == 3


def test_replans_when_queue_runs_low_and_replaces_it():
    n = {"plans": 0}

    def planner(obs):
        n["plans"] += 1
        return [n["plans"]] * 6

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=3))
    rt.act(None)
    rt.wait(2)
    seen = []
    for _ in range(12):
        seen.append(rt.act(None))
        rt.wait(2)
    assert n["plans"] >= 3 and set(seen) >= {1, 2}


def test_failing_planner_falls_back_and_counts():
    def planner(obs):
        raise RuntimeError("world model exploded")

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=1, fallback_action=4))
    for _ in range(5):
        assert rt.act(None) == 4
        rt.wait(2)
    assert rt.stats.planner_errors >= 1 and rt.stats.underruns == 5
    summary = rt.stats.summary()
    assert summary["underruns"] == 5 and summary["plans"] == 0


def test_failing_planner_raises_when_synchronous():
    def planner(obs):
        raise RuntimeError("world model exploded")

    rt = AgentRuntime(planner, RuntimeConfig(synchronous=True))
    with pytest.raises(RuntimeError, match="world model exploded"):
        rt.act(None)
    assert rt.stats.planner_errors == 1


def test_lookahead_plans_after_the_committed_actions_and_keeps_them():
    gates = [threading.Event(), threading.Event()]
    calls = []

    def planner(obs, committed=None):
        calls.append(committed)
        gates[len(calls) - 1].wait(5)
        return [0, 0, 0, 0, 0] if len(calls) == 1 else [10, 11, 12, 13, 14, 15]

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=5, lookahead=True, fallback_action=4))
    assert rt.act("s0") == 4                        # nothing queued yet: fallback; plan 1 starts
    gates[0].set()
    rt.wait(2)
    # it started on tick 0, which the fallback played, and nothing was committed: one step dropped.
    assert calls == [[]] and rt.planned() == [0, 0, 0, 0] and rt.stats.stale_dropped == 1
    # below the threshold: plan 2 starts with as many queued actions as the recent plans took
    # ticks (1) as committed, and is made for the tick after them.
    assert rt.act("s1") == 0
    assert calls[1] == [0]
    rt.act("s2")                                    # ... which is played while it runs
    gates[1].set()
    rt.wait(2)
    # it landed 2 ticks after it started: the committed action covered one, the other is dropped.
    assert rt.planned() == [11, 12, 13, 14, 15] and rt.stats.stale_dropped == 2
    # a planner without a `committed` argument is called the plain way: the same 2 ticks drop
    # the first two steps of its plan.
    release = threading.Event()
    plain = AgentRuntime(lambda obs: release.wait(5) and [10, 11, 12], RuntimeConfig(replan_threshold=1))
    plain.act(None)
    plain.act(None)
    release.set()
    plain.wait(2)
    assert plain.planned() == [12] and plain.stats.stale_dropped == 2


def test_virtual_clock_lands_each_plan_exactly_k_ticks_late_in_the_callers_thread():
    with pytest.raises(ValueError, match="simulated_latency must be None or >= 1"):
        RuntimeConfig(simulated_latency=0)
    with pytest.raises(ValueError, match="synchronous=True"):
        RuntimeConfig(simulated_latency=2, synchronous=True)
    assert RuntimeConfig().threaded and not RuntimeConfig(simulated_latency=2).threaded
    assert not RuntimeConfig(synchronous=True).threaded
    threads = []

    def plain(obs):
        threads.append(threading.current_thread())
        return list(range(10))

    rt = AgentRuntime(plain, RuntimeConfig(replan_threshold=2, simulated_latency=2, fallback_action=4,
                                           lookahead=False))
    # ticks 0 and 1 fall back while the plan of tick 0 is "running"; it lands at tick 2, its first
    # two steps stale, as a plan two ticks late lands on the wall clock.
    assert [rt.act(None) for _ in range(5)] == [4, 4, 2, 3, 4]
    assert rt.stats.underruns == 2 and rt.stats.stale_dropped == 2 and rt.stats.plans == 1
    assert threads == [threading.main_thread()]

    calls = []

    def planner(obs, committed=None):
        calls.append((obs, committed))
        return [0, 0, 0, 0, 0] if len(calls) == 1 else [10, 11, 12, 13, 14, 15]

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=5, simulated_latency=2, fallback_action=4))
    played = [rt.act(f"s{t}") for t in range(6)]
    # plan 1 (tick 0, nothing committed) lands at tick 2 less its 2 stale steps; plan 2 starts
    # there with one committed action (the median of the ticks recent plans took, 1 and 2) and
    # lands at tick 4, where that action covers one of its 2 ticks and one step is dropped.
    assert calls[:2] == [("s0", []), ("s2", [0])]
    assert played == [4, 4, 0, 0, 11, 12] and rt.stats.stale_dropped == 3
    # at tick 5 the queue is low again: plan 3 commits 2 actions (the median of 1, 2, 2 ticks)
    assert calls[2:] == [("s5", [12, 13])]
    # the same inputs give the same game: nothing depends on the machine's speed
    calls.clear()
    again = AgentRuntime(planner, RuntimeConfig(replan_threshold=5, simulated_latency=2, fallback_action=4))
    assert [again.act(f"s{t}") for t in range(6)] == played


def test_virtual_clock_planner_errors_raise():
    def planner(obs):
        raise RuntimeError("world model exploded")

    rt = AgentRuntime(planner, RuntimeConfig(simulated_latency=1))
    with pytest.raises(RuntimeError, match="world model exploded"):
        rt.act(None)
    assert rt.stats.planner_errors == 1


@pytest.mark.parametrize("threshold, plans", [(16, 39), (8, 20)])
def test_the_default_threshold_plans_every_tick_when_plans_land_within_one(threshold, plans):
    # A look-ahead plan of async_plan_steps actions landing one tick after it started (the fast
    # planner in play) leaves the queue full: at the default threshold, above the plan's length,
    # the next starts the tick one lands; at 8 it waits a tick, so a plan every 2 ticks.
    steps = RuntimeConfig().async_plan_steps

    def planner(obs, committed):
        return [1] * steps

    rt = AgentRuntime(planner, RuntimeConfig(replan_threshold=threshold, simulated_latency=1))
    played = [rt.act(t) for t in range(40)]
    assert rt.stats.plans == plans and rt.stats.underruns == 1 and played[1:] == [1] * 39


def test_the_default_threshold_is_the_one_measured_above():
    # The parametrized case above pins what 16 does; this pins that 16 is what ships.
    assert RuntimeConfig().replan_threshold == 16
