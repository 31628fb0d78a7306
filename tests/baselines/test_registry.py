"""Loading every shipped policy by name, the policy interface, and the held-out proxy rule."""
from __future__ import annotations

import numpy as np
import pytest

from baselines import registry
from baselines.policy import Policy
from baselines.populations import POOLS, PopulationPartner, pool_names
from dizco_envs import overcooked_v0
from dizco_envs.overcooked.observations import encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv

LAYOUTS = ["counter_circuit", "multi_strategy"]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_shipped_policy_loads_and_acts(layout):
    names = registry.available(layout)
    assert "human_proxy" in names and "bc_train" in names
    vec = OvercookedVectorEnv(3, layout=layout)
    vec.reset()
    for name in names:
        policy = registry.load(name, layout=layout, agent="player_1")
        assert isinstance(policy, Policy), name
        policy.reset()
        obs = encode(vec.layout, vec.state, policy.obs_type, vec.horizon)[:, 1]
        actions = policy.act_batch(obs)
        assert actions.shape == (3,) and ((0 <= actions) & (actions < 6)).all(), name
        single = policy.act(obs[0])
        assert 0 <= single < 6
        action, state = policy.predict(obs[0], deterministic=True)
        assert state is None and 0 <= int(action) < 6


def test_policy_plays_in_a_pettingzoo_loop():
    env = overcooked_v0.parallel_env(layout="counter_circuit", obs_type="lossless")
    policy = registry.load("sp_s0_init" if "sp_s0_init" in registry.available("counter_circuit") else "bc_train")
    obs, _ = env.reset(seed=0)
    proxy = registry.load("human_proxy", agent="player_1")
    fenv = overcooked_v0.parallel_env(layout="counter_circuit", obs_type="featurized")
    fobs, _ = fenv.reset(seed=0)
    for _ in range(20):
        view = obs["player_0"] if policy.obs_type.value == "lossless" else fobs["player_0"]
        a0, a1 = policy.act(view), proxy.act(fobs["player_1"])
        obs, *_ = env.step({"player_0": a0, "player_1": a1})
        fobs, *_ = fenv.step({"player_0": a0, "player_1": a1})


def test_unknown_names_and_agents():
    with pytest.raises(ValueError, match="unknown policy 'chef_bot'.*valid names: .*human_proxy"):
        registry.load("chef_bot")
    with pytest.raises(ValueError, match="unknown agent 'player_7'"):
        registry.load("human_proxy", agent="player_7")
    with pytest.raises(ValueError, match="unknown layout"):
        registry.available("moon_base")


def test_wrong_observation_shape_is_a_clear_error():
    policy = registry.load("human_proxy")
    with pytest.raises(ValueError, match=r"expected a featurized observation of shape \(96,\), got \(8, 5, 26\)"):
        policy.act(np.zeros((8, 5, 26), np.float32))


@pytest.mark.parametrize("layout", LAYOUTS)
def test_human_proxy_never_trains_anything(layout):
    names = registry.available(layout)
    for held_out in registry.HELD_OUT:
        assert held_out in names
        assert held_out not in registry.training_population_names(names)
        for pool in POOLS:
            assert held_out not in pool_names(pool, layout)
    try:
        manifest = registry.training_population(layout)
    except FileNotFoundError:
        return
    assert not set(registry.HELD_OUT) & {e.name for e in manifest}
    ids = [e.partner_id for e in manifest]
    assert len(set(ids)) == len(ids)


def test_population_partner_resamples_members_at_episode_end():
    class Fixed:
        stateless = True

        def __init__(self, a):
            self.a, self.name = a, f"fixed{a}"
            from dizco_envs.overcooked.observations import ObsType
            self.obs_type = ObsType.LOSSLESS

        def reset(self):
            pass

        def act_batch(self, obs):
            return np.full(len(obs), self.a)

    pop = PopulationPartner([Fixed(1), Fixed(2), Fixed(3)], num_kitchens=64, seed=0)
    assert set(pop.assignment) == {0, 1, 2}

    class Views:
        def __call__(self, obs_type):
            return np.zeros((64, 8, 5, 26), np.float32)

    actions = pop(Views())
    np.testing.assert_array_equal(actions, pop.assignment + 1)
    before = pop.assignment.copy()
    done = np.zeros(64, bool)
    done[:32] = True
    pop.episode_end(done)
    np.testing.assert_array_equal(pop.assignment[32:], before[32:])
    assert (pop.assignment[:32] != before[:32]).any()
