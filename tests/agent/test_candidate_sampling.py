"""How the search's candidates and simulations are sampled: per-candidate reward-to-go targets,
common random numbers across candidates and the last plan's noise carried over
(PlannerConfig.candidate_rtg_scales, common_noise, shifted_noise)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from dizco_agent.config import PlannerConfig, ProposerConfig, WorldModelConfig
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import WorldModel
from dizco_agent.planning.search import PartnerCondition
from dizco_agent.policy import DizcoPolicy, LearnedImaginer, LearnedProposer
from dizco_agent.runtime_config import RuntimeConfig
from dizco_envs import overcooked_v0


def _history(layout="counter_circuit", steps=5):
    env = overcooked_v0.parallel_env(layout=layout, obs_type="lossless")
    obs, _ = env.reset(seed=0)
    frames = [obs["player_0"]]
    for t in range(steps - 1):
        obs, *_ = env.step({"player_0": t % 4, "player_1": 4})
        frames.append(obs["player_0"])
    return np.stack(frames).astype(np.float32)


def _proposer():
    torch.manual_seed(0)
    return ActionProposer(ProposerConfig(layout="counter_circuit", base_channels=16, channel_mults=(1, 2))).eval()


def test_rtg_scales_of_one_reproduce_the_shared_target_exactly():
    model, history = _proposer(), _history()
    history = history[-(model.cfg.history + 1):]
    shared = LearnedProposer(model, PlannerConfig(num_candidates=4)).propose(history, 80.0, 4, seed=3)
    ones = LearnedProposer(model, PlannerConfig(num_candidates=4, candidate_rtg_scales=(1, 1, 1, 1)))
    np.testing.assert_array_equal(ones.propose(history, 80.0, 4, seed=3), shared)


def test_each_candidate_asks_for_its_own_reward_to_go_from_the_same_noise():
    model, history = _proposer(), _history()
    history = history[-(model.cfg.history + 1):]
    cfg = PlannerConfig(num_candidates=3, candidate_rtg_scales=(1.0, 2.0, 0.5))
    calls = []
    inner = model.sample_continuous

    def recording(hist, rtg=None, n_samples=1, *args, **kw):
        calls.append((np.asarray(hist).shape[0], list(rtg), n_samples))
        return inner(hist, rtg, n_samples, *args, **kw)
    model.sample_continuous = recording
    ladder = LearnedProposer(model, cfg).propose(history, 80.0, 3, seed=3)
    assert calls[-1] == (3, [80.0, 160.0, 40.0], 1)
    # Candidate 0 keeps scale 1, so it is the shared target's candidate 0 (the same noise draw).
    shared = LearnedProposer(model, PlannerConfig(num_candidates=3)).propose(history, 80.0, 3, seed=3)
    np.testing.assert_array_equal(ladder[0], shared[0])
    # The targets reach the net: the continuous plans of candidates 1 and 2 move with the scale.
    g = torch.Generator().manual_seed(3)
    hist = np.repeat(history[None], 3, axis=0)
    low = inner(hist, [80.0, 80.0, 80.0], 1, sampler_cfg=cfg.sampler, guidance=cfg.proposer_guidance, generator=g)
    g = torch.Generator().manual_seed(3)
    high = inner(hist, [80.0, 160.0, 40.0], 1, sampler_cfg=cfg.sampler, guidance=cfg.proposer_guidance, generator=g)
    assert torch.allclose(low[0], high[0], atol=1e-5)
    assert not torch.allclose(low[1], high[1], atol=1e-4) and not torch.allclose(low[2], high[2], atol=1e-4)


@pytest.mark.parametrize("scales", [(1.0, 2.0), (1.0, 1.0, -1.0)])
def test_rtg_scales_must_match_the_candidates_and_be_non_negative(scales):
    with pytest.raises(ValueError, match="candidate_rtg_scales needs num_candidates"):
        PlannerConfig(num_candidates=3, candidate_rtg_scales=scales)


def test_common_noise_gives_every_candidate_the_same_simulation_draws():
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(layout="counter_circuit", num_partners=4, hidden_channels=16, blocks=2,
                                        cond_dim=32)).eval()
    state = _history()[-1]
    plans = np.arange(3 * world.cfg.horizon).reshape(3, -1) % 6
    partner = PartnerCondition((0, 2, 3), (0.4, 0.3, 0.3))
    seen = {}
    inner = world.sample

    def recording(states, actions, ids, *args, noise=None, **kw):
        seen.update(ids=np.asarray(ids), noise=noise)
        return inner(states, actions, ids, *args, noise=noise, **kw)
    world.sample = recording
    futures = LearnedImaginer(world, PlannerConfig(common_noise=True)).imagine(state, plans, partner, 4, seed=5)
    assert futures.shape == (3, 4, world.cfg.horizon, 20, *state.shape[:2])
    noise, ids = seen["noise"].view(3, 4, -1), seen["ids"].reshape(3, 4)
    for i in (1, 2):   # trajectory i * J + j: candidate i, simulation j
        assert torch.equal(noise[i], noise[0]) and np.array_equal(ids[i], ids[0])
    assert not torch.equal(noise[0, 0], noise[0, 1])             # the simulations still differ
    LearnedImaginer(world, PlannerConfig()).imagine(state, plans, partner, 4, seed=5)
    assert seen["noise"] is None                                 # off: each trajectory its own draw
    # The sampler starts from the noise it is given: the same noise, the same sample.
    x = torch.randn(2, world.cfg.horizon, *world.frame_shape)
    a = inner(np.repeat(state[None], 2, 0), plans[:2], np.array([0, 1]), noise=x.clone())
    b = inner(np.repeat(state[None], 2, 0), plans[:2], np.array([0, 1]), noise=x.clone(),
              generator=torch.Generator().manual_seed(9))
    assert torch.equal(a, b)
    with pytest.raises(ValueError, match="starting noise of shape"):
        inner(np.repeat(state[None], 2, 0), plans[:2], np.array([0, 1]), noise=x[:1])


def test_propose_draws_the_samplers_own_noise_and_takes_a_head_for_candidate_zero():
    model, history = _proposer(), _history()
    history = history[-(model.cfg.history + 1):]
    cfg = PlannerConfig(num_candidates=3)
    g = torch.Generator().manual_seed(4)
    own = model.sample(history[None], rtg=[80.0], n_samples=3, sampler_cfg=cfg.sampler,
                       guidance=cfg.proposer_guidance, generator=g).numpy()
    proposer = LearnedProposer(model, cfg)
    plain = proposer.propose(history, 80.0, 3, seed=4)
    np.testing.assert_array_equal(plain, own[:, : cfg.horizon])    # drawn up front, the same draw
    drawn = proposer.last_noise.clone()
    head = torch.randn(model.cfg.horizon - 1, 6)
    headed = proposer.propose(history, 80.0, 3, seed=4, noise_head=head)
    assert torch.equal(proposer.last_noise[0, :-1], head) and torch.equal(proposer.last_noise[0, -1], drawn[0, -1])
    assert torch.equal(proposer.last_noise[1:], drawn[1:])
    np.testing.assert_array_equal(headed[1:], plain[1:])            # the other candidates are unchanged
    np.testing.assert_array_equal(proposer.propose(history, 80.0, 3, seed=4, noise_head=head.numpy()), headed)
    with pytest.raises(ValueError, match="noise_head of shape"):
        proposer.propose(history, 80.0, 3, seed=4, noise_head=torch.randn(model.cfg.horizon + 1, 6))


def test_shifted_noise_carries_the_played_plans_noise_into_the_next_search():
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(layout="counter_circuit", num_partners=4, hidden_channels=16, blocks=2,
                                        cond_dim=32)).eval()
    proposer = ActionProposer(ProposerConfig(layout="counter_circuit", base_channels=16, channel_mults=(1, 2))).eval()
    cfg = PlannerConfig(num_candidates=3, sims_per_candidate=1, plan_steps=2, partner_mode="unconditional",
                        shifted_noise=True)
    agent = DizcoPolicy("counter_circuit", world, proposer, cfg, RuntimeConfig(synchronous=True))
    heads, chosen = [], []
    inner = agent.proposer.propose

    def recording(*args, noise_head=None, **kw):
        heads.append(noise_head)
        return inner(*args, noise_head=noise_head, **kw)
    agent.proposer.propose = recording
    env = overcooked_v0.parallel_env(horizon=6)
    obs, _ = env.reset(seed=0)
    agent.reset()
    for _ in range(6):
        a = agent.act(obs["player_0"])
        if len(chosen) < len(heads):      # a search ran on this step: keep its chosen noise
            chosen.append(agent.proposer.last_noise[agent.last_search.best[0]].clone())
        obs, *_ = env.step({"player_0": a, "player_1": 4})
    assert len(heads) == 3 and heads[0] is None                      # 6 steps, 2 played per plan
    for k in (1, 2):   # plan k starts 2 ticks after plan k - 1: its noise shifted by 2
        assert torch.equal(heads[k], chosen[k - 1][2:])
    agent.reset()
    assert agent._noise_head(0) is None                              # a new episode starts afresh
    with pytest.raises(ValueError, match="shifted_noise and warm_start"):
        PlannerConfig(shifted_noise=True, warm_start=True)


def test_proposer_temperature_scales_the_starting_noise():
    model, history = _proposer(), _history()
    history = history[-(model.cfg.history + 1):]
    plain = LearnedProposer(model, PlannerConfig(num_candidates=3))
    plain.propose(history, 80.0, 3, seed=5)
    # at the default temperature the noise is the generator's own draw, unscaled
    torch.testing.assert_close(plain.last_noise, torch.randn((3, model.cfg.horizon, 6),
                                                             generator=torch.Generator().manual_seed(5)))
    cold = LearnedProposer(model, PlannerConfig(num_candidates=3, proposer_temperature=0.5))
    plans = cold.propose(history, 80.0, 3, seed=5)
    torch.testing.assert_close(cold.last_noise, 0.5 * plain.last_noise)
    g = torch.Generator().manual_seed(5)
    own = model.sample(history[None], rtg=[80.0], n_samples=3, sampler_cfg=cold.cfg.sampler,
                       guidance=cold.cfg.proposer_guidance, generator=g, noise=0.5 * plain.last_noise).numpy()
    np.testing.assert_array_equal(plans, own[:, : cold.cfg.horizon])   # the sampler started from that noise
    # at a temperature near 0 every candidate starts from (almost) the same point: one plan
    frozen = LearnedProposer(model, PlannerConfig(num_candidates=3, proposer_temperature=1e-6))
    plans = frozen.propose(history, 80.0, 3, seed=5)
    assert (plans == plans[0]).all()
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="proposer_temperature must be positive"):
            PlannerConfig(proposer_temperature=bad)
