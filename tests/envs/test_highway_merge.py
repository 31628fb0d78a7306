"""The highway merge PettingZoo env: API conformance, highway-env oracles, episode rules, bad input."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from highway_env.envs.common.observation import KinematicObservation
from pettingzoo.test import parallel_api_test, parallel_seed_test

from dizco_envs import highway_merge_v0
from dizco_envs.highway.scenario import FEATURES, MergeConfig


@pytest.mark.parametrize("kwargs", [{"n_vehicles": 3}, {"n_vehicles": 4, "idm_vehicles": "others"}])
def test_parallel_api(kwargs):
    parallel_api_test(highway_merge_v0.parallel_env(**kwargs), num_cycles=30)


def test_seed_determinism():
    parallel_seed_test(lambda: highway_merge_v0.parallel_env(n_vehicles=3))


def _trace(env, seed, actions):
    env.reset(seed=seed)
    states = [env.state()]
    for a in actions:
        if not env.agents:
            break
        env.step({agent: a for agent in env.agents})
        states.append(env.state())
    return np.array(states)


def test_same_seed_same_episode_other_seed_differs():
    def make():
        return highway_merge_v0.parallel_env(n_vehicles=5, idm_vehicles="others")
    actions = [3, 1, 0, 1, 2, 1]
    a, b, c = _trace(make(), 7, actions), _trace(make(), 7, actions), _trace(make(), 8, actions)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_agents_spaces_and_state():
    env = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles=(2,))
    assert env.possible_agents == ["vehicle_0", "vehicle_1", "vehicle_3"]
    assert env.action_space("vehicle_3").n == 5
    assert env.observation_space("vehicle_0").shape == (5, len(FEATURES))
    obs, infos = env.reset(seed=0)
    state = env.state()
    assert state.shape == (4, 7) and (state[:, 0] == 1).all()
    assert np.allclose(state[0, 1:5], [30.0, 4.0, 30.0, 0.0])          # merge-v0's ego start
    assert state[1, 2] > 8.0                                            # vehicle 1 on the ramp
    assert infos["vehicle_0"]["distance"] == 0.0
    with pytest.raises(KeyError, match="unknown agent"):
        env.observation_space("vehicle_2")                              # IDM traffic is no agent


def test_observation_and_reward_match_highway_env():
    env = highway_merge_v0.parallel_env(n_vehicles=6, idm_vehicles="others")
    env.reset(seed=3)
    sc = env.scenario
    oracle = KinematicObservation(sc, features=list(FEATURES), vehicles_count=5)
    oracle.observer_vehicle = sc.fleet[0]
    for a in [3, 1, 2, 0, 4, 1]:
        obs, rewards, terms, _, _ = env.step({"vehicle_0": a})
        np.testing.assert_allclose(obs["vehicle_0"], oracle.observe(), atol=1e-6)
        assert rewards["vehicle_0"] == pytest.approx(sc._reward(a))     # MergeEnv's own reward
        if terms["vehicle_0"]:
            break


def test_road_end_terminates_and_retires_vehicle():
    env = highway_merge_v0.parallel_env(n_vehicles=1, ramp_vehicle=False)
    env.reset(seed=0)
    for t in range(20):
        _, _, terms, truncs, infos = env.step({"vehicle_0": 1})
        if terms["vehicle_0"]:
            break
    assert terms["vehicle_0"] and not truncs["vehicle_0"] and not infos["vehicle_0"]["crashed"]
    assert infos["vehicle_0"]["x"] > 370 and env.agents == []
    assert env.state()[0, 0] == 0                                       # off the road
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"vehicle_0": 1})


def test_crash_terminates_only_the_crashed_agent():
    # vehicle_1 starts on the ramp and never merges: it hits the obstacle at the ramp's end.
    env = highway_merge_v0.parallel_env(n_vehicles=2, horizon=40)
    env.reset(seed=0)
    crashed = None
    for t in range(20):
        _, rewards, terms, _, infos = env.step({a: 1 for a in env.agents})
        if terms.get("vehicle_1"):
            crashed = infos["vehicle_1"]
            break
    assert crashed is not None and crashed["crashed"]
    assert "vehicle_1" not in env.agents
    assert env.state()[1, 0] == 1                                       # the wreck stays on the road


def test_horizon_truncates():
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others", horizon=3)
    env.reset(seed=0)
    for t in range(3):
        _, _, terms, truncs, _ = env.step({"vehicle_0": 1})
    assert truncs == {"vehicle_0": True} and terms == {"vehicle_0": False} and env.agents == []


def test_idm_agent_ignores_actions():
    def make():
        return highway_merge_v0.parallel_env(n_vehicles=3, idm_vehicles="others", idm_agents=(0,))
    a = _trace(make(), 1, [3, 3, 0, 0])
    b = _trace(make(), 1, [4, 4, 2, 2])
    assert np.array_equal(a, b)


@pytest.mark.parametrize("kwargs, message", [
    ({"n_vehicles": 0}, "n_vehicles must be an integer in 1..10"),
    ({"n_vehicles": 11}, "n_vehicles must be an integer in 1..10"),
    ({"n_vehicles": "3"}, "n_vehicles must be an integer"),
    ({"n_vehicles": 3, "idm_vehicles": (3,)}, r"out of range for n_vehicles=3"),
    ({"n_vehicles": 3, "idm_vehicles": "some"}, "idm_vehicles must be"),
    ({"n_vehicles": 3, "idm_vehicles": (1, 1)}, "repeated"),
    ({"n_vehicles": 3, "idm_vehicles": "all"}, "at least one vehicle must be an agent"),
    ({"n_vehicles": 3, "idm_vehicles": (1,), "idm_agents": (1,)}, "in both"),
    ({"n_vehicles": 1}, "ramp_vehicle needs n_vehicles >= 2"),
    ({"ramp_vehicle": 1.5}, "probability"),
    ({"horizon": 0}, "horizon must be an integer >= 1"),
    ({"observed_vehicles": 0}, "observed_vehicles"),
    ({"render_mode": "human"}, "unknown render_mode"),
    ({"traffic_speed": (30.0, 20.0)}, "traffic_speed must be"),
    ({"traffic_speed": (0.0, 20.0)}, "traffic_speed must be"),
    ({"traffic_speed": 25.0}, "traffic_speed must be"),
    ({"target_speeds": (20.0,)}, "target_speeds must be"),
    ({"target_speeds": (30.0, 20.0)}, "target_speeds must be"),
    ({"target_speeds": (20.0, 50.0)}, "target_speeds must be"),
])
def test_bad_config(kwargs, message):
    with pytest.raises(ValueError, match=message):
        highway_merge_v0.parallel_env(**kwargs)


def test_bad_actions():
    env = highway_merge_v0.parallel_env(n_vehicles=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        env.step({"vehicle_0": 5, "vehicle_1": 1})
    with pytest.raises(ValueError, match="integer"):
        env.step({"vehicle_0": "fast", "vehicle_1": 1})
    with pytest.raises(KeyError, match="missing"):
        env.step({"vehicle_0": 1})
    with pytest.raises(KeyError, match="not active"):
        env.step({"vehicle_0": 1, "vehicle_1": 1, "vehicle_7": 1})


def test_config_indices_and_probability():
    cfg = MergeConfig(n_vehicles=4, idm_vehicles="others", ramp_vehicle=0.5)
    assert cfg.idm_vehicles == (1, 2, 3) and cfg.agent_ids == (0,) and cfg.ramp_vehicle == 0.5
    starts = set()
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others", ramp_vehicle=0.5)
    for seed in range(8):
        env.reset(seed=seed)
        starts.add(env.scenario.ramp_start)
    assert starts == {True, False}


def test_traffic_speed_sets_the_highway_cars_cruise_speed():
    env = highway_merge_v0.parallel_env(n_vehicles=6, idm_vehicles="others", traffic_speed=(15.0, 20.0))
    default = highway_merge_v0.parallel_env(n_vehicles=6, idm_vehicles="others")
    for seed in range(3):
        env.reset(seed=seed)
        default.reset(seed=seed)
        slow, usual = env.state()[2:, 3], default.state()[2:, 3]      # vehicles 2.. are highway cars
        assert ((15.0 <= slow) & (slow <= 20.0)).all() and ((28.5 <= usual) & (usual <= 31.5)).all()
        assert all(v.target_speed == pytest.approx(v.speed) for v in env.scenario.fleet[2:])
    for _ in range(3):                                  # IDM keeps cruising at the slow speed
        env.step({"vehicle_0": 1})
    assert (env.state()[2:, 3] <= 20.5).all()


def test_target_speeds_let_the_ego_brake_below_merge_v0s_grid():
    def brake(**kwargs):
        env = highway_merge_v0.parallel_env(n_vehicles=2, ramp_vehicle=False, idm_vehicles="others", **kwargs)
        env.reset(seed=0)
        for _ in range(6):
            actions = env.scenario.available_actions(0)
            env.step({"vehicle_0": 4 if 4 in actions else 1})
        return env.state()[0, 3], env.scenario.fleet[0].target_speed
    speed, target = brake()
    assert target == 20.0 and speed > 19.0                  # merge-v0's grid stops at 20 m/s
    speed, target = brake(target_speeds=(10.0, 15.0, 20.0, 25.0, 30.0))
    assert target == 10.0 and speed < 12.0
    assert MergeConfig().target_speeds == (20.0, 25.0, 30.0)


def test_randomize_ego_moves_the_ego():
    fixed = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles="others")
    moved = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles="others", randomize_ego=True)
    lanes, speeds = set(), set()
    for seed in range(6):
        fixed.reset(seed=seed)
        moved.reset(seed=seed)
        a, b = fixed.state(), moved.state()
        np.testing.assert_array_equal(a[1], b[1])                         # same merging car
        assert 20 <= b[0, 3] <= 30 and abs(b[0, 1] - 30) <= 10
        lanes.add(float(b[0, 2]))
        speeds.add(round(float(b[0, 3]), 1))
    assert lanes == {0.0, 4.0} and len(speeds) > 1
    with pytest.raises(ValueError, match="randomize_ego must be a bool"):
        highway_merge_v0.parallel_env(randomize_ego="yes")


def test_single_agent_env_and_render():
    env = highway_merge_v0.single_agent_env(n_vehicles=3, render_mode="rgb_array")
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (150, 600, 3) and frame.mean() > 10        # drawn, not black
    with pytest.raises(ValueError, match="exactly one agent"):
        highway_merge_v0.SingleAgentMergeEnv(highway_merge_v0.parallel_env(n_vehicles=2))
