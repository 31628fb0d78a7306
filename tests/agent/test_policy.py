"""DizcoPolicy in a plain PettingZoo loop with tiny untrained models, and its bad inputs."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from baselines import registry
from dizco_agent.config import PartnerMode, PlannerConfig, ProposerConfig, WorldModelConfig
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import WorldModel
from dizco_agent.policy import DizcoPolicy
from dizco_agent.runtime_config import RuntimeConfig
from dizco_envs import overcooked_v0
from dizco_envs.overcooked.decode import decode_lossless_checked


def _tiny_agent(layout="counter_circuit", runtime=RuntimeConfig(synchronous=True), **planner):
    torch.manual_seed(0)
    world = WorldModel(WorldModelConfig(layout=layout, num_partners=4, hidden_channels=16, blocks=2,
                                        cond_dim=32)).eval()
    proposer = ActionProposer(ProposerConfig(layout=layout, base_channels=16, channel_mults=(1, 2))).eval()
    cfg = PlannerConfig(**{"num_candidates": 2, "sims_per_candidate": 2, "plan_steps": 4,
                           "partner_mode": "unconditional", **planner})
    return DizcoPolicy(layout, world, proposer, cfg, runtime)


@pytest.mark.parametrize("layout", ["counter_circuit", "multi_strategy"])
def test_plays_in_a_pettingzoo_loop_from_observations(layout):
    agent = _tiny_agent(layout)
    partner = registry.load("scripted_onion_first", layout=layout)
    env = overcooked_v0.parallel_env(layout=layout, horizon=12)
    obs, _ = env.reset(seed=0)
    agent.reset()
    for _ in range(12):
        a0 = agent.act(obs["player_0"])
        a1 = partner.act(obs["player_1"])
        assert 0 <= a0 < 6
        obs, *_ = env.step({"player_0": a0, "player_1": a1})
    stats = agent.runtime.stats.summary()
    assert stats["plans"] == 3 and stats["underruns"] == 0   # 12 steps / 4 executed actions per plan
    assert agent.last_search.returns.shape == (2, 2)


def test_predict_and_seat_two():
    agent = _tiny_agent()
    env = overcooked_v0.parallel_env(horizon=5)
    obs, _ = env.reset(seed=1)
    action, state = agent.predict(obs["player_1"])
    assert state is None and 0 <= int(action) < 6


def test_bad_inputs():
    agent = _tiny_agent()
    with pytest.raises(ValueError, match=r"expected a lossless observation of shape \(8, 5, 26\)"):
        agent.act(np.zeros((6, 5, 26), np.float32))
    with pytest.raises(ValueError, match="not a valid kitchen"):
        agent.act(np.zeros((8, 5, 26), np.float32))
    with pytest.raises(ValueError, match="unknown partner_mode 'telepathy'; valid: unconditional, infer, oracle"):
        _tiny_agent(partner_mode="telepathy")
    assert PlannerConfig(partner_mode="infer").partner_mode is PartnerMode.INFER   # CLI / JSON strings coerce
    with pytest.raises(ValueError, match="frame_tiebreak and vote_tiebreak"):
        PlannerConfig(frame_tiebreak=True, vote_tiebreak=True)
    with pytest.raises(ValueError, match="unknown DiZCo setting"):
        DizcoPolicy.from_pretrained("counter_circuit", warp_drive=True)
    with pytest.raises(FileNotFoundError, match="no shipped DiZCo models"):
        DizcoPolicy.from_pretrained("counter_circuit", root=__import__("pathlib").Path("/nonexistent"))
    with pytest.raises(ValueError, match="unknown layout 'cramped_room'; valid layouts: "):
        DizcoPolicy.from_pretrained("cramped_room")


def test_reward_shaping_knob_reaches_the_planner_reward():
    plain, shaped = _tiny_agent(reward_shaping=0.0), _tiny_agent(reward_shaping=0.5)
    assert plain.reward.cfg.shaping_weight == 0.0      # the paper's R: deliveries only
    assert shaped.reward.cfg.shaping_weight == 0.5
    assert _tiny_agent().reward.cfg.shaping_weight == PlannerConfig().reward_shaping
    env = overcooked_v0.parallel_env(horizon=5)
    obs, _ = env.reset(seed=0)
    frames = np.stack([obs["player_0"]] * 2)
    # Same frames: no delivery, no potting, so both rewards are 0 - the knob must not invent reward.
    from dizco_agent.dataset import dynamic_planes
    d = dynamic_planes(frames)
    assert float(shaped.reward(d[0], d[1])) == 0.0


def test_partner_inference_is_scored_in_the_planner_not_in_act():
    """act() only queues the transition; the plan (the runtime's thread when asynchronous) scores it."""
    import threading

    class Recorder:
        num_observations = 0

        def __init__(self):
            self.calls = []

        def reset(self):
            self.calls.clear()

        def update_transition(self, prev, nxt, ego_seat):
            self.calls.append(threading.current_thread().name)
            self.num_observations += 1

        def mix(self):
            return [0], [1.0]

    agent = _tiny_agent(partner_mode="infer")
    agent.partner_inference = Recorder()
    agent.reset()
    env = overcooked_v0.parallel_env(horizon=6)
    obs, _ = env.reset(seed=0)
    for k in range(6):
        before = len(agent.partner_inference.calls)
        agent.act(obs["player_0"])
        if k and agent.runtime.stats.summary()["plans"] == 1:
            assert len(agent.partner_inference.calls) == before      # queued, not scored, by act
        obs, *_ = env.step({"player_0": 4, "player_1": 4})
    # 5 transitions seen; plans at steps 0 and 4 (4 actions per plan) scored the 4 queued by then.
    assert len(agent.partner_inference.calls) == 4 and len(agent._transitions) == 1


def test_async_plans_ground_async_plan_steps_actions():
    env = overcooked_v0.parallel_env(horizon=5)
    obs, _ = env.reset(seed=0)
    for synchronous, want in ((True, 2), (False, 6)):
        agent = _tiny_agent(runtime=RuntimeConfig(synchronous=synchronous, async_plan_steps=6),
                            sims_per_candidate=1, plan_steps=2)
        agent.act(obs["player_0"])
        agent.runtime.wait(timeout=60)
        assert len(agent.last_search.actions) == want
        agent.close()


def test_the_proposer_alone_queues_async_plan_steps_actions_too():
    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    torch.manual_seed(0)
    proposer = ActionProposer(ProposerConfig(layout="counter_circuit", base_channels=16, channel_mults=(1, 2))).eval()
    obs, _ = overcooked_v0.parallel_env(horizon=5).reset(seed=0)
    for runtime, want in ((RuntimeConfig(synchronous=True), 1),
                          (RuntimeConfig(async_plan_steps=6, lookahead=False), 6)):
        agent = ProposerOnlyPolicy("counter_circuit", proposer, PlannerConfig(plan_steps=1), runtime)
        agent.act(obs["player_0"])
        agent.runtime.wait(timeout=60)
        # the first plan: what is queued, plus the action played from it (synchronous) or the
        # ticks that passed while it was made (asynchronous: the one this act played, a fallback)
        played = 1 if runtime.synchronous else agent.runtime.stats.stale_dropped
        assert len(agent.planned()) + played == want
        agent.close()


def test_lookahead_plans_from_where_the_committed_actions_lead():
    from dizco_envs.overcooked.constants import Action
    from dizco_envs.overcooked.engine import step
    from dizco_envs.overcooked.lossless import encode_lossless
    agent = _tiny_agent(runtime=RuntimeConfig(lookahead=True, async_plan_steps=6), sims_per_candidate=1)
    env = overcooked_v0.parallel_env(horizon=50)
    obs, _ = env.reset(seed=0)
    a0 = agent.act(obs["player_0"])
    agent.runtime.wait(timeout=60)
    # the partner walks north: the agent reads that action off the next observation
    obs, *_ = env.step({"player_0": a0, "player_1": int(Action.NORTH)})
    agent.act(obs["player_0"])
    agent.runtime.wait(timeout=60)
    assert agent._partner_action == int(Action.NORTH)
    state = decode_lossless_checked(agent.layout, obs["player_0"][None], timestep=1).state
    history = np.stack([obs["player_0"]] * agent.history_len)
    s, frames, t = agent._predict((state, history, 1), [int(Action.EAST), int(Action.SOUTH)])
    want = state.copy()
    for a in (Action.EAST, Action.SOUTH):
        step(agent.layout, want, np.array([[int(a), int(Action.NORTH)]]))
    assert s.equal(want).all() and t == 3 and frames.shape == history.shape
    np.testing.assert_array_equal(frames[-1], encode_lossless(agent.layout, want, agent.horizon)[0, 0])
    np.testing.assert_array_equal(frames[0], history[2])          # the window slid by two frames
    agent.close()


def test_warm_start_offers_the_rest_of_the_last_plan_from_the_current_tick():
    agent = _tiny_agent(warm_start=True, plan_steps=2)
    env = overcooked_v0.parallel_env(horizon=10)
    obs, _ = env.reset(seed=0)
    first = None
    for t in range(3):
        agent.act(obs["player_0"])
        if t == 0:
            first = agent.last_search
            assert first.plans.shape[0] == 2          # no warm plan before the first search
        obs, *_ = env.step({"player_0": 4, "player_1": 4})
    second = agent.last_search                        # planned at tick 2
    assert second.plans.shape[0] == 3                 # I + the warm plan
    np.testing.assert_array_equal(second.plans[0, :-2], first.plan[2:])
    assert (second.plans[0, -2:] == 4).all()          # padded with STAY
    agent.reset()
    assert agent._warm_plan(2) is None
    assert _tiny_agent()._chosen is None and PlannerConfig().warm_start is False


def test_unknown_aggregate_is_an_error_that_lists_the_valid_ones():
    assert PlannerConfig(aggregate="mean").aggregate.value == "mean"
    with pytest.raises(ValueError, match="unknown aggregate 'median'.*max, mean"):
        PlannerConfig(aggregate="median")



def test_world_conditioning_is_checked_and_reaches_the_world_model():
    from types import SimpleNamespace

    from dizco_agent.config import WorldConditioning
    from dizco_agent.planning.search import PartnerCondition
    from dizco_agent.policy import LearnedImaginer
    assert PlannerConfig(world_conditioning="joint").world_conditioning is WorldConditioning.JOINT
    with pytest.raises(ValueError, match="unknown world_conditioning 'summed'.*composed, joint"):
        PlannerConfig(world_conditioning="summed")

    class Seen(Exception):
        pass

    class StubModel:
        cfg, device = SimpleNamespace(num_partners=3), "cpu"

        def sample(self, states, actions, ids, **kw):
            raise Seen(kw["guidance"], kw["joint"], ids.tolist())

    plans = np.zeros((2, 4), np.int64)
    for mode, joint in (("composed", False), ("joint", True)):
        imaginer = LearnedImaginer(StubModel(), PlannerConfig(world_conditioning=mode))
        with pytest.raises(Seen) as seen:
            imaginer.imagine(np.zeros((8, 5, 26)), plans, PartnerCondition.single(1), 1, seed=0)
        assert seen.value.args == ({"actions": 1.0, "partner": 1.0}, joint, [1, 1])
    # The default is the joint condition in either runtime; a setting is kept as given.
    assert PlannerConfig().world_conditioning is WorldConditioning.JOINT
    for runtime, planner, expected in ((RuntimeConfig(synchronous=True), {}, WorldConditioning.JOINT),
                                       (RuntimeConfig(synchronous=False), {}, WorldConditioning.JOINT),
                                       (RuntimeConfig(synchronous=True), {"world_conditioning": "composed"},
                                        WorldConditioning.COMPOSED)):
        agent = _tiny_agent(runtime=runtime, **planner)
        try:
            assert agent.planner_cfg.world_conditioning is expected
            assert agent.imaginer.cfg.world_conditioning is expected
        finally:
            agent.close()


def _sampler_steps_of_one_plan(agent, obs) -> list[int]:
    """The sampler steps of [the proposer's, the world model's] samples in the agent's first plan."""
    seen = []
    for part in (agent.proposer.model, agent.imaginer.model):
        real = part.sample

        def spy(*args, _real=real, **kwargs):
            seen.append(kwargs["sampler_cfg"].steps)
            return _real(*args, **kwargs)
        part.sample = spy
    try:
        agent.act(obs["player_0"])
        agent.runtime.wait()
    finally:
        agent.close()
    return seen


def test_async_sampler_steps_apply_to_the_asynchronous_planner_only():
    with pytest.raises(ValueError, match="async_sampler_steps must be None or >= 1, got 0"):
        RuntimeConfig(async_sampler_steps=0)
    planner = PlannerConfig()
    assert RuntimeConfig(synchronous=True, async_sampler_steps=2).planner_for(planner) is planner
    # asynchronous: the sampler's steps, the world model's, the proposer's guidance and the
    # grounded actions, nothing else
    plain = RuntimeConfig(async_world_sampler_steps=None, async_proposer_guidance=None)
    assert plain.planner_for(planner) == PlannerConfig(plan_steps=8)
    fast = replace(plain, async_sampler_steps=2).planner_for(planner)
    assert fast.sampler.steps == 2 and fast.sampler.solver == planner.sampler.solver
    assert fast == PlannerConfig(sampler=fast.sampler, plan_steps=8)
    assert RuntimeConfig(async_plan_steps=40).planner_for(planner).plan_steps == planner.horizon   # at most H
    long = PlannerConfig(plan_steps=12)
    assert plain.planner_for(long) is long                                                        # at least 8
    obs, _ = overcooked_v0.parallel_env(obs_type="lossless").reset(seed=0)
    for runtime, expected in ((RuntimeConfig(synchronous=True, async_sampler_steps=2), [4, 4]),
                              (replace(plain, async_sampler_steps=2), [2, 2]),
                              (plain, [4, 4]),
                              (RuntimeConfig(async_sampler_steps=2), [2, 1]),   # the default one-step world model
                              (RuntimeConfig(), [4, 1])):
        assert _sampler_steps_of_one_plan(_tiny_agent(runtime=runtime), obs) == expected


def test_the_real_time_planner_has_its_own_world_steps_and_guidance():
    for bad, message in (({"async_world_sampler_steps": 0}, "async_world_sampler_steps must be None or >= 1, got 0"),
                         ({"async_proposer_guidance": -1.0}, "async_proposer_guidance must be None or >= 0")):
        with pytest.raises(ValueError, match=message):
            RuntimeConfig(**bad)
    offline = PlannerConfig()
    assert RuntimeConfig(synchronous=True).planner_for(offline) is offline       # offline: 4 steps, 1.5
    realtime = RuntimeConfig().planner_for(offline)
    assert (realtime.world_sampler.steps, realtime.proposer_guidance, realtime.sampler.steps) == (1, 1.0, 4)
    assert realtime == replace(offline, plan_steps=8, world_sampler_steps=1, proposer_guidance=1.0)
    # None leaves the planner's own settings in real time too
    kept = RuntimeConfig(async_world_sampler_steps=None, async_proposer_guidance=None).planner_for(
        replace(offline, world_sampler_steps=2, proposer_guidance=2.0))
    assert (kept.world_sampler.steps, kept.proposer_guidance) == (2, 2.0)
    # an asynchronous agent plans with them
    agent = _tiny_agent(runtime=RuntimeConfig())
    try:
        assert agent.planner_cfg.proposer_guidance == 1.0 and agent.planner_cfg.world_sampler.steps == 1
    finally:
        agent.close()


def test_world_sampler_steps_apply_to_the_world_model_only_in_both_runtimes():
    with pytest.raises(ValueError, match="world_sampler_steps must be None or >= 1, got 0"):
        PlannerConfig(world_sampler_steps=0)
    default = PlannerConfig()
    assert default.world_sampler is default.sampler                           # unset: the proposer's
    one = PlannerConfig(world_sampler_steps=1)
    assert one.world_sampler.steps == 1 and one.sampler.steps == 4
    assert one.world_sampler.solver == one.sampler.solver
    obs, _ = overcooked_v0.parallel_env(obs_type="lossless").reset(seed=0)
    for runtime, planner, expected in ((RuntimeConfig(synchronous=True), {"world_sampler_steps": 1}, [4, 1]),
                                       (RuntimeConfig(synchronous=False), {"world_sampler_steps": 1}, [4, 1]),
                                       # the asynchronous sampler steps reach the proposer, not a set world model
                                       (RuntimeConfig(synchronous=False, async_sampler_steps=2),
                                        {"world_sampler_steps": 1}, [2, 1]),
                                       (RuntimeConfig(synchronous=True), {}, [4, 4])):
        assert _sampler_steps_of_one_plan(_tiny_agent(runtime=runtime, **planner), obs) == expected


def test_grounded_steps_must_be_positive_and_reach_the_search(monkeypatch):
    with pytest.raises(ValueError, match="grounded_steps must be None or >= 1, got 0"):
        PlannerConfig(grounded_steps=0)
    import dizco_agent.policy as policy_module
    seen = []
    real_search = policy_module.search

    def spy(*args, **kwargs):
        seen.append((kwargs["score_grounded"], kwargs["grounded_steps"]))
        return real_search(*args, **kwargs)
    monkeypatch.setattr(policy_module, "search", spy)
    agent = _tiny_agent(grounded_steps=4)
    obs, _ = overcooked_v0.parallel_env(obs_type="lossless").reset(seed=0)
    agent.act(obs["player_0"])
    assert seen == [(True, 4)]


def test_partner_temperature_reaches_the_shipped_agents_inference():
    with pytest.raises(ValueError, match="partner_temperature must be positive, got 0"):
        PlannerConfig(partner_temperature=0)
    agent = DizcoPolicy.from_pretrained("counter_circuit", synchronous=True, partner_temperature=4.0)
    inference = agent.partner_inference
    assert agent.planner_cfg.partner_temperature == 4.0 and inference.cfg.temperature == 4.0
    env = overcooked_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    for _ in range(6):
        obs, *_ = env.step({"player_0": agent.act(obs["player_0"]), "player_1": 2})
    agent._inferred_mix()                     # drains the steps seen into the posterior
    z = inference.log_likelihood() / 4.0
    np.testing.assert_allclose(inference.posterior(), np.exp(z - z.max()) / np.exp(z - z.max()).sum())
    assert inference.num_observations >= 5
    with pytest.raises(ValueError, match="temperature 4.0 is not the planner's partner_temperature 1.0"):
        DizcoPolicy("counter_circuit", None, None, PlannerConfig(), RuntimeConfig(synchronous=True),
                    partner_inference=inference)


def test_a_scaled_reward_to_go_shrinks_with_the_time_left():
    assert PlannerConfig().reward_to_go_at(300, 400) == PlannerConfig().reward_to_go            # constant
    scaled = PlannerConfig(reward_to_go=80.0, reward_to_go_scaled=True)
    assert [scaled.reward_to_go_at(t, 400) for t in (0, 100, 399, 400)] == [80.0, 60.0, 0.2, 0.0]
    agent = _tiny_agent(reward_to_go=80.0, reward_to_go_scaled=True, plan_steps=1)
    agent.horizon = 10
    asked = []
    inner = agent.proposer

    class Recording:
        def propose(self, history, reward_to_go, n, seed, noise_head=None):
            asked.append(reward_to_go)
            return inner.propose(history, reward_to_go, n, seed, noise_head)
    agent.proposer = Recording()
    env = overcooked_v0.parallel_env(horizon=10)
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        obs, *_ = env.step({"player_0": agent.act(obs["player_0"]), "player_1": 4})
    np.testing.assert_allclose(asked, [80.0, 72.0, 64.0, 56.0])
