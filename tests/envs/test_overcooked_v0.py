"""The PettingZoo face: API conformance, seeding, state dicts, infos and bad input."""
from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from dizco_envs import overcooked_v0
from dizco_envs.overcooked import StateDictError

LAYOUTS = ["counter_circuit", "multi_strategy"]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("obs_type", ["lossless", "featurized"])
def test_parallel_api(layout, obs_type):
    parallel_api_test(overcooked_v0.parallel_env(layout=layout, obs_type=obs_type), num_cycles=300)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_seed_determinism(layout):
    parallel_seed_test(lambda: overcooked_v0.parallel_env(layout=layout))


def _play(env, actions):
    obs, _ = env.reset(seed=3)
    trace = [obs["player_0"].copy()]
    for a in actions:
        obs, rewards, _, truncs, infos = env.step({"player_0": int(a[0]), "player_1": int(a[1])})
        trace.append(obs["player_0"].copy())
    return trace, env.state_dict()


def test_same_actions_same_episode():
    actions = np.random.default_rng(0).integers(6, size=(200, 2))
    t1, s1 = _play(overcooked_v0.parallel_env(), actions)
    t2, s2 = _play(overcooked_v0.parallel_env(), actions)
    assert s1 == s2 and all(np.array_equal(a, b) for a, b in zip(t1, t2))


def test_spaces_and_agents():
    env = overcooked_v0.parallel_env(layout="counter_circuit")
    assert env.possible_agents == ["player_0", "player_1"]
    assert env.action_space("player_0").n == 6
    assert env.observation_space("player_1").shape == (8, 5, 26)
    assert overcooked_v0.parallel_env(obs_type="featurized").observation_space("player_0").shape == (96,)
    obs, _ = env.reset()
    # Ego first: player_1's view has player_1 in the first plane.
    d = env.state_dict()
    (x0, y0), (x1, y1) = d["players"][0]["position"], d["players"][1]["position"]
    assert obs["player_0"][x0, y0, 0] == 1 and obs["player_0"][x1, y1, 1] == 1
    assert obs["player_1"][x1, y1, 0] == 1 and obs["player_1"][x0, y0, 1] == 1


def test_horizon_truncates_and_step_after_end_fails():
    env = overcooked_v0.parallel_env(horizon=5)
    env.reset()
    for t in range(5):
        _, _, terms, truncs, _ = env.step({"player_0": 4, "player_1": 4})
        assert not any(terms.values())
        assert all(truncs.values()) == (t == 4)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({"player_0": 4, "player_1": 4})


def test_reset_from_state_dict_and_events():
    env = overcooked_v0.parallel_env()
    env.reset()
    d = env.state_dict()
    # Put player_0 at (1, 3) facing the onion... the dish dispenser is at (0, 2): stand at (1, 2) facing west.
    d["players"][0]["position"], d["players"][0]["orientation"] = (1, 2), (-1, 0)
    env.reset(options={"state": d})
    assert env.state_dict()["players"][0]["position"] == (1, 2)
    _, rewards, _, _, infos = env.step({"player_0": 5, "player_1": 4})
    assert env.state_dict()["players"][0]["held_object"]["name"] == "dish"
    assert "dish_pickup" in infos["player_0"]["events"] and infos["player_1"]["events"] == ()
    assert infos["player_0"]["shaped_reward"] == 0   # no pot in use: the pickup is not useful
    assert rewards == {"player_0": 0.0, "player_1": 0.0}


def test_delivery_gives_team_reward():
    env = overcooked_v0.parallel_env()
    env.reset()
    d = env.state_dict()
    soup = {"name": "soup", "position": (6, 2), "_ingredients": [{"name": "onion", "position": (6, 2)}] * 3,
            "cooking_tick": 20, "is_cooking": False, "is_ready": True, "is_idle": False, "cook_time": 20,
            "_cooking_tick": 20}
    d["players"][0].update(position=(6, 2), orientation=(1, 0), held_object=soup)
    env.reset(options={"state": d})
    _, rewards, _, _, infos = env.step({"player_0": 5, "player_1": 4})
    assert rewards == {"player_0": 20.0, "player_1": 20.0}
    assert "soup_delivery" in infos["player_0"]["events"] and infos["player_0"]["sparse_reward"] == 20
    assert env.score == 20


@pytest.mark.parametrize("kwargs,match", [
    ({"layout": "kitchen_of_doom"}, "unknown layout 'kitchen_of_doom'; valid layouts: counter_circuit, multi_strategy"),
    ({"obs_type": "pixels"}, "unknown obs_type 'pixels'; valid: lossless, featurized"),
    ({"render_mode": "human"}, "unknown render_mode 'human'"),
    ({"horizon": 0}, "horizon must be a positive integer"),
])
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        overcooked_v0.parallel_env(**kwargs)


@pytest.mark.parametrize("actions,error,match", [
    ({"player_0": 6, "player_1": 0}, ValueError, "action 6 for player_0 out of range; valid actions are 0..5"),
    ({"player_0": -1, "player_1": 0}, ValueError, "out of range"),
    ({"player_0": 1.5, "player_1": 0}, ValueError, "out of range"),
    ({"player_0": "left", "player_1": 0}, ValueError, "must be an integer"),
    ({"player_0": 0}, KeyError, "actions missing for agent"),
    ({"player_0": 0, "player_1": 0, "chef": 1}, KeyError, "unknown agent"),
])
def test_bad_actions(actions, error, match):
    env = overcooked_v0.parallel_env()
    env.reset()
    with pytest.raises(error, match=match):
        env.step(actions)


def test_unknown_agent_space():
    with pytest.raises(KeyError, match="unknown agent 'player_2'"):
        overcooked_v0.parallel_env().action_space("player_2")


def _start_dict():
    env = overcooked_v0.parallel_env()
    env.reset()
    return env.state_dict()


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.pop("players"), "missing field 'players'"),
    (lambda d: d["players"][0].pop("orientation"), r"players\[0\]: missing field 'orientation'"),
    (lambda d: d["players"][0].update(position=(0, 0)), "not a floor cell"),
    (lambda d: d["players"][0].update(position=(30, 1)), "outside the 8x5 grid"),
    (lambda d: d["players"][1].update(position=d["players"][0]["position"]), "same cell"),
    (lambda d: d["players"][0].update(orientation=(1, 1)), "orientation must be one of"),
    (lambda d: d["players"][0].update(held_object={"name": "pizza", "position": (3, 3)}), "unknown object 'pizza'"),
    (lambda d: d["players"][0].update(held_object={"name": "onion", "position": (1, 1)}), "differs from its holder"),
    (lambda d: d["objects"].append({"name": "onion", "position": (1, 1)}), "objects lie on counters or pots"),
    (lambda d: d["objects"].append({"name": "onion", "position": (3, 0)}), "only a soup can be in the pot"),
    (lambda d: d["objects"].append({"name": "soup", "position": (3, 0), "_ingredients": [],
                                    "cooking_tick": 5}), "an empty soup cannot be cooking"),
    (lambda d: d["objects"].append({"name": "soup", "position": (3, 0), "cooking_tick": 5,
                                    "_ingredients": [{"name": "onion", "position": (3, 0)}], "is_idle": True}),
     "'is_idle'=True is inconsistent with cooking_tick 5"),
    (lambda d: d.update(all_orders=[{"ingredients": ["tomato"] * 3}]), "differ from layout 'counter_circuit'"),
    (lambda d: d.update(timestep=-3), "'timestep' must be a non-negative integer"),
])
def test_bad_state_dicts(mutate, match):
    d = _start_dict()
    mutate(d)
    env = overcooked_v0.parallel_env()
    with pytest.raises(StateDictError, match=match):
        env.reset(options={"state": d})


def test_state_at_horizon_rejected():
    d = _start_dict()
    d["timestep"] = 400
    with pytest.raises(ValueError, match="not below the horizon"):
        overcooked_v0.parallel_env().reset(options={"state": d})
