"""The search trace reads every search of one episode and refuses the held-out partners."""
from __future__ import annotations

import pytest
import torch

from benchmarks import search_trace
from dizco_agent.config import PlannerConfig, ProposerConfig, WorldModelConfig
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import WorldModel
from dizco_agent.policy import DizcoPolicy
from dizco_agent.runtime_config import RuntimeConfig


def _tiny(layout="counter_circuit"):
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(layout=layout, num_partners=4, hidden_channels=16, blocks=2,
                                        cond_dim=32)).eval()
    proposer = ActionProposer(ProposerConfig(layout=layout, base_channels=16, channel_mults=(1, 2))).eval()
    cfg = PlannerConfig(num_candidates=3, sims_per_candidate=2, plan_steps=4, partner_mode="unconditional")
    return DizcoPolicy(layout, world, proposer, cfg, RuntimeConfig(synchronous=True))


def test_trace_records_every_search_of_the_episode():
    agent = _tiny()
    out = search_trace.trace("counter_circuit", "scripted_onion_first", frames=False, seed=0, steps=8, agent=agent)
    assert out["searches"] == 2 == agent.plans_made                  # 8 steps, a plan every 4
    assert len(out["reward_per_4_steps"]) == agent.planner_cfg.horizon // 4
    assert 0.0 <= out["all_tied_at_zero"] <= out["all_tied"] <= 1.0
    assert out["scored_on"] == "real successors" and out["episode_return"] >= 0
    assert (out["num_candidates"], out["sims_per_candidate"]) == (3, 2)


def test_trace_refuses_held_out_partners():
    with pytest.raises(ValueError, match="held out"):
        search_trace.trace("counter_circuit", "human_proxy", frames=False, seed=0, steps=8, agent=_tiny())
    with pytest.raises(SystemExit, match="held out"):
        search_trace.main(["--partner", "scripted_human_like", "--steps", "4"])


@pytest.mark.parametrize("budget", [dict(num_candidates=0), dict(sims_per_candidate=0)])
def test_a_search_budget_below_one_is_refused(budget):
    with pytest.raises(ValueError, match=r"num_candidates \(I\) and sims_per_candidate \(J\) must be >= 1"):
        PlannerConfig(**budget)
