"""Live play, the game session: it ticks at once whatever the agent does, and falls back to STAY."""
from __future__ import annotations

import threading
import time

import pytest

from dizco_agent.live.session import DirectSeat, GameConfig, GameSession, RuntimeSeat, make_seat
from dizco_agent.runtime import AgentRuntime
from dizco_agent.runtime_config import RuntimeConfig
from tests.agent.live_stubs import Broken, Const, Scripted


# ----------------------------------------------------------------------------- sessions
def test_session_ticks_at_once_with_a_slow_planner():
    release = threading.Event()

    def stuck_planner(obs):   # plans only when released: however long the game waits, it gets nothing
        release.wait(10)
        return [3, 3, 2, 2]

    rt = AgentRuntime(stuck_planner, RuntimeConfig(queue_size=8, replan_threshold=2))
    # A 200 ms budget: far under the planner's 10 s, and above what a loaded machine's scheduler
    # may add to one call (at 20 ms this failed with two training jobs on the 2 cores).
    s = GameSession(GameConfig(horizon=15, agent_budget_ms=200.0), make_seat(rt), "slow")
    s.start()
    human = Scripted()
    while not s.done:
        s.press(human.next())
        s.tick()
    release.set()
    assert s.timestep == 15 and s.ended == "finished" and s.slow_ticks == 0
    assert max(s.agent_ms) < 100
    assert rt.stats.underruns == 15   # no plan had landed: every tick fell back to STAY
    assert all(a == 4 for _, a in s.joint_actions)
    assert [h for h, _ in s.joint_actions] == [Scripted().keys[i % 7] for i in range(1, 16)]
    rt.wait(5)
    assert rt.stats.plans == 1 and s.summary()["agent"]["underruns"] == 15


def test_latest_key_wins_and_an_unpressed_tick_is_stay():
    s = GameSession(GameConfig(horizon=5), DirectSeat(Const(4)), "stay")
    s.start()
    s.press(0)
    s.press(2)
    s.tick()
    s.tick()
    assert [h for h, _ in s.joint_actions] == [2, 4]
    with pytest.raises(ValueError):
        s.press(6)
    s = GameSession(GameConfig(horizon=3, human_seat="player_1"), DirectSeat(Const(5)), "interact")
    s.start()
    s.press(1)
    s.tick()
    assert s.joint_actions == [(5, 1)] and s.hello()["human_index"] == 1   # (player_0, player_1)




def test_failing_policy_and_planner_fall_back_to_stay():
    for seat in (DirectSeat(Broken()), make_seat(AgentRuntime(lambda obs: 1 / 0))):
        s = GameSession(GameConfig(horizon=6), seat, "broken")
        s.start()
        while not s.done:
            s.tick()
        assert [a for _, a in s.joint_actions] == [4] * 6
        summary = s.summary()["agent"]
        assert summary.get("errors", 0) + summary.get("planner_errors", 0) >= 1


def test_seats_are_chosen_by_what_the_agent_exposes():
    class Planning:
        name, obs_type = "planning", "lossless"

        def __init__(self):
            self.runtime = AgentRuntime(lambda obs: [2, 2])

        def act(self, obs):
            return self.runtime.act(obs)

    assert isinstance(make_seat(Const(1)), DirectSeat)
    assert isinstance(make_seat(Planning()), RuntimeSeat)
    assert isinstance(make_seat(Const(1), async_policy=True), RuntimeSeat)
    with pytest.raises(ValueError, match="asynchronous"):
        make_seat(AgentRuntime(lambda obs: [1], RuntimeConfig(synchronous=True)))
    with pytest.raises(ValueError, match="wall clock"):
        make_seat(AgentRuntime(lambda obs: [1], RuntimeConfig(simulated_latency=2)))


def test_async_policy_plays_its_action_one_tick_late():
    seat = make_seat(Const(1), async_policy=True)
    s = GameSession(GameConfig(horizon=30), seat, "async")
    s.start()
    while not s.done:
        s.tick()
        time.sleep(0.005)   # the planner thread lands within a tick
    acts = [a for _, a in s.joint_actions]
    assert acts.count(1) >= 20 and set(acts) <= {1, 4}   # STAY only while a decision is in flight
