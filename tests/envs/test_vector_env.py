"""The batched face: same dynamics as single envs, auto-reset, and the SB3 adapters."""
from __future__ import annotations

import numpy as np
import pytest

from dizco_envs import overcooked_v0
from dizco_envs.sb3_vec import PartnerVecEnv, SelfPlayVecEnv


@pytest.mark.parametrize("layout", ["counter_circuit", "multi_strategy"])
def test_batched_equals_independent_single_envs(layout):
    rng = np.random.default_rng(1)
    n = 6
    vec = overcooked_v0.vector_env(n, layout=layout, horizon=150)
    vec.reset()
    singles = [overcooked_v0.parallel_env(layout=layout, horizon=150) for _ in range(n)]
    for env in singles:
        env.reset()
    for t in range(149):   # the last step would auto-reset the batch, so stop one short of it
        actions = rng.integers(6, size=(n, 2))
        obs, rewards, _, truncated, _ = vec.step(actions)
        for k, env in enumerate(singles):
            single_obs, single_rewards, *_ = env.step({"player_0": actions[k, 0], "player_1": actions[k, 1]})
            assert rewards[k] == single_rewards["player_0"]
            assert vec.state_dict(k) == env.state_dict()
            np.testing.assert_array_equal(obs[k, 1], single_obs["player_1"])


def test_auto_reset_at_horizon():
    vec = overcooked_v0.vector_env(3, horizon=4)
    first = vec.reset()
    for t in range(4):
        obs, _, terminated, truncated, infos = vec.step(np.full((3, 2), 4))
    assert truncated.all() and not terminated.any()
    assert infos["done_mask"].all() and infos["final_obs"].shape == first.shape
    assert (vec.state.timestep == 0).all()
    np.testing.assert_array_equal(obs, first)


def test_vector_env_bad_input():
    with pytest.raises(ValueError, match="num_envs must be a positive integer"):
        overcooked_v0.vector_env(0)
    vec = overcooked_v0.vector_env(2)
    vec.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\)"):
        vec.step(np.zeros((3, 2), int))
    with pytest.raises(ValueError, match="action 9 out of range"):
        vec.step(np.array([[0, 9], [0, 0]]))


def test_selfplay_adapter_slots_and_rewards():
    env = SelfPlayVecEnv(3, horizon=10, shaped_coef=0.5)
    obs = env.reset()
    assert obs.shape == (6, 8, 5, 26) and env.num_envs == 6
    # Slot 2b+1 is player_1's ego-first view of kitchen b.
    np.testing.assert_array_equal(obs[1], env.kitchens.observe()[0, 1])
    for t in range(10):
        obs, rewards, dones, infos = env.step(np.full(6, 4))
    assert dones.all() and rewards.shape == (6,)
    assert all("terminal_observation" in i and i["episode"]["l"] == 10 for i in infos)


def test_partner_adapter_alternates_seats_and_uses_partner():
    calls = []

    def partner(views):
        obs = views("featurized")
        calls.append(obs.shape)
        return np.full(len(obs), 5)

    env = PartnerVecEnv(4, partner=partner, horizon=3)
    env.reset()
    seats_before = env.seats.copy()
    assert set(seats_before) == {0, 1}
    for _ in range(3):
        _, _, dones, infos = env.step(np.full(4, 4))
    assert dones.all() and calls[0] == (4, 96)
    np.testing.assert_array_equal(env.seats, 1 - seats_before)
    with pytest.raises(ValueError, match="ego_seat must be"):
        PartnerVecEnv(2, partner=partner, ego_seat=2)


def test_sb3_ppo_trains_on_adapter():
    from stable_baselines3 import PPO
    env = SelfPlayVecEnv(2, horizon=50)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, device="cpu", seed=0)
    model.learn(256)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (4,)


def test_supersuit_conversion_trains_with_sb3():
    """The PettingZoo env also works through SuperSuit's standard PettingZoo -> SB3 route."""
    import supersuit as ss
    from stable_baselines3 import PPO
    env = ss.pettingzoo_env_to_vec_env_v1(overcooked_v0.parallel_env(horizon=40))
    env = ss.concat_vec_envs_v1(env, 2, num_cpus=0, base_class="stable_baselines3")
    # (no seed=: SuperSuit's ConcatVecEnv has no seed() for SB3 to call)
    model = PPO("MlpPolicy", env, n_steps=20, batch_size=40, n_epochs=1, device="cpu")
    model.learn(160)
    assert env.num_envs == 4
