"""The stall trace finds every long still run of a player, and refuses the held-out partners."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks import stall_trace
from benchmarks.diagnostic_args import load_player
from tests.agent.test_policy import _tiny_agent


def test_still_runs_are_the_maximal_runs_of_unchanged_cells():
    #                 steps: 0  1  2  3  4  5  6  7  8   (cells before step 0 ... after step 8)
    cells = np.array([5, 5, 5, 6, 6, 6, 6, 7, 7, 7])
    assert stall_trace.still_runs(cells, 1) == [(0, 2), (3, 6), (7, 9)]
    assert stall_trace.still_runs(cells, 3) == [(3, 6)]
    assert stall_trace.still_runs(cells, 4) == []
    assert stall_trace.still_runs(np.array([1, 1, 1]), 2) == [(0, 2)]


def test_trace_lists_runs_that_match_the_played_cells():
    out = stall_trace.trace("counter_circuit", "scripted_counter_passer", "scripted_lazy", episodes=2,
                            min_run=3, seed=0, steps=80)
    assert len(out["episodes"]) == 2 and out["min_run"] == 3
    for ep in out["episodes"]:
        assert ep["return"] >= 0 and 0.0 <= ep["still_share"] <= 1.0
        assert ep["still_share"] == sum(r["length"] for r in ep["runs"]) / 80
        for r in ep["runs"]:
            assert r["length"] >= 3 and len(r["ego_actions"]) == r["length"] == len(r["partner_actions"])
            assert 0 <= r["partner_moves"] <= r["length"]
    # the same episode replayed: the listed runs are exactly the still runs of its cells
    player = load_player("scripted_counter_passer", "counter_circuit", 0)
    partner = stall_trace.registry.load("scripted_lazy", "counter_circuit", "player_1", 1)
    game = stall_trace.play_episode("counter_circuit", player, partner, 0, 80)
    cells = game["cells"]
    runs = out["episodes"][0]["runs"]
    assert [(r["start"], r["start"] + r["length"]) for r in runs] == stall_trace.still_runs(cells[:, 0], 3)
    for r in runs:
        s, e = r["start"], r["start"] + r["length"]
        assert (cells[s:e + 1, 0] == cells[s, 0]).all() and (e == 80 or cells[e + 1, 0] != cells[s, 0])
        assert r["partner_moves"] == int((cells[s + 1:e + 1, 1] != cells[s:e, 1]).sum())


def test_trace_refuses_held_out_partners_and_bad_runs():
    with pytest.raises(ValueError, match="held out"):
        stall_trace.trace("counter_circuit", "scripted_onion_first", "human_proxy", 1, 5, 0, 8)
    with pytest.raises(ValueError, match="min_run"):
        stall_trace.trace("counter_circuit", "scripted_onion_first", "bc_train", 1, 0, 0, 8)
    with pytest.raises(SystemExit, match="held out"):
        stall_trace.main(["--partner", "scripted_human_like", "--steps", "4"])
    with pytest.raises(ValueError, match="unlock-steps is a setting of the dizco player"):
        stall_trace.trace("counter_circuit", "scripted_onion_first", "bc_train", 1, 5, 0, 8, unlock_steps=6)
    with pytest.raises(ValueError, match="unlock-hold is a setting of the dizco player"):
        stall_trace.trace("counter_circuit", "proposer", "bc_train", 1, 5, 0, 8, unlock_hold=4)


def test_the_dizco_player_gets_the_lock_breakers_steps_and_hold():
    agent = load_player("dizco", "counter_circuit", 0, unlock_steps=6, unlock_hold=4)
    assert (agent.planner_cfg.unlock_steps, agent.planner_cfg.unlock_hold) == (6, 4)
    assert load_player("dizco", "counter_circuit", 0).planner_cfg.unlock_hold == 0


def test_trace_counts_the_locks_the_lock_breaker_broke():
    # An untrained agent with a 2-tick lock breaker, beside bc_train in multi-strategy's corridors:
    # the trace reports each episode's count, and replaying the first episode on a fresh copy of
    # the agent (its search seeds run on across games) gives the same count.
    out = stall_trace.trace("multi_strategy", "dizco", "bc_train", episodes=3, min_run=2, seed=0, steps=40,
                            agent=_tiny_agent("multi_strategy", unlock_steps=2, plan_steps=1))
    breaks = [ep["breaks"] for ep in out["episodes"]]
    assert breaks[0] > 0
    again = _tiny_agent("multi_strategy", unlock_steps=2, plan_steps=1)
    stall_trace.play_episode("multi_strategy", again, stall_trace.registry.load("bc_train", "multi_strategy",
                                                                                "player_1", 1), 0, 40)
    assert again.lock_breaker.breaks == breaks[0]
    plain = stall_trace.trace("multi_strategy", "scripted_onion_first", "bc_train", 1, 2, 0, 8)
    assert plain["episodes"][0]["breaks"] is None
