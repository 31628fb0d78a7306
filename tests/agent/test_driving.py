"""Driving domain: the tree-search expert, expert windows, the trajectory world model, composition, planning."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines.tree_search import OptimisticPlanner, TreeSearchConfig, TreeSearchExpert
from dizco_agent.config import SamplerConfig
from dizco_agent.driving import dataset as ds
from dizco_agent.driving.planner import (DrivingPlannerConfig, WorldModelPlanner, closest_actions, inverse_plan,
                                         product_choice, select_conditions, vote_distribution)
from dizco_agent.driving.safety import (SafetyRule, braking_gap, braking_paths, extrapolate_x, safe_actions,
                                        swept_overlap, time_to_collision)
from dizco_agent.driving.train import KIND, export_world_model, load_world_model
from dizco_agent.driving.world_model import DrivingWorldModel, DrivingWorldModelConfig
from dizco_agent.models.diffusion import guided
from dizco_agent.train import CheckpointError, TrainConfig, train
from dizco_envs import highway_merge_v0
from dizco_envs.highway.scenario import simulate_alone

TINY = DrivingWorldModelConfig(horizon=4, base_channels=8, channel_mults=(1, 2), cond_dim=16, batch_size=8)


# ---------------------------------------------------------------- tree search


def test_one_expansion_picks_the_best_immediate_reward():
    env = highway_merge_v0.parallel_env(n_vehicles=3, idm_vehicles="others")
    env.reset(seed=2)
    planner = OptimisticPlanner(TreeSearchConfig(budget=5, gamma=0.7))
    plan = planner.plan(env.scenario, 0)
    # Budget 5 = one expansion: every available action is simulated once on its own copy.
    assert planner.expansions == 1 and planner.env_steps == len(env.scenario.available_actions(0))
    rewards = {}
    for a in env.scenario.available_actions(0):
        sc = env.scenario.clone()
        sc.step_joint({0: a})
        rewards[a] = float(np.clip(sc.merge_reward(0, a)[0], 0, 1))
    best = max(sorted(rewards), key=lambda a: rewards[a])
    assert plan == [best]
    for a, child in planner.root.children.items():
        assert child.lower == pytest.approx(rewards[a])
        # Open leaves: every later reward could still be 1. A crash leaf: nothing more to come.
        assert child.upper == pytest.approx(rewards[a] + (0 if child.done else 0.7 / 0.3))
    assert any(not c.done for c in planner.root.children.values())
    assert env.state()[0, 1] == 30.0                                   # the real road was not moved


def test_planner_is_deterministic_and_values_terminal_nodes():
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others")
    env.reset(seed=0)
    cfg = TreeSearchConfig(budget=10, gamma=0.7)
    p1, p2 = OptimisticPlanner(cfg), OptimisticPlanner(cfg)
    assert p1.plan(env.scenario, 0) == p2.plan(env.scenario, 0)
    # A horizon one step away makes every child terminal: the tail is its last reward repeated.
    p3 = OptimisticPlanner(TreeSearchConfig(budget=10, gamma=0.5))
    p3.plan(env.scenario, 0, horizon=1)
    assert p3.expansions == 1                                          # nothing left to expand
    for child in p3.root.children.values():
        assert child.done and child.lower == pytest.approx(child.reward * 2) == pytest.approx(child.upper)


def test_expert_drives_a_short_episode_and_reuses_its_tree():
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others", horizon=3)
    env.reset(seed=1)
    expert = TreeSearchExpert(TreeSearchConfig(budget=10, reuse_subtree=True))
    expert.reset()
    a = expert.act(env, "vehicle_0")
    child = expert.planner.root.children[a]
    env.step({"vehicle_0": a})
    expert.act(env, "vehicle_0")
    assert expert.planner.root is child                                # same state: subtree kept


def test_lane_change_cost_lowers_only_lane_change_rewards():
    env = highway_merge_v0.parallel_env(n_vehicles=3, idm_vehicles="others")
    env.reset(seed=2)
    plain = OptimisticPlanner(TreeSearchConfig(budget=5))
    costly = OptimisticPlanner(TreeSearchConfig(budget=5, lane_change_cost=0.3))
    plain.plan(env.scenario, 0)
    costly.plan(env.scenario, 0)
    assert 0 in plain.root.children                                    # LANE_LEFT is available here
    for a, child in plain.root.children.items():
        want = max(child.reward - 0.3, 0.0) if a in (0, 2) else child.reward
        assert costly.root.children[a].reward == pytest.approx(want)


def test_keep_lane_planner_never_simulates_a_lane_change():
    env = highway_merge_v0.parallel_env(n_vehicles=3, idm_vehicles="others")
    env.reset(seed=2)
    free = OptimisticPlanner(TreeSearchConfig(budget=25))
    boxed = OptimisticPlanner(TreeSearchConfig(budget=25, keep_lane=True))
    free.plan(env.scenario, 0)
    plan = boxed.plan(env.scenario, 0)
    assert 0 in free.root.children                                     # LANE_LEFT is available here
    stack, seen = [boxed.root], set()
    while stack:
        node = stack.pop()
        seen |= set(node.children)
        stack.extend(node.children.values())
    assert seen and not seen & {0, 2} and not set(plan) & {0, 2}


def test_keep_lane_episodes_are_a_seeded_share(tmp_path):
    cfg = ds.ExpertDataConfig(episodes=200, keep_lane_frac=0.5, seed=3)
    picks = [cfg.keeps_lane(k) for k in range(200)]
    assert 70 < sum(picks) < 130 and picks == [cfg.keeps_lane(k) for k in range(200)]
    assert not any(ds.ExpertDataConfig(keep_lane_frac=0.0).keeps_lane(k) for k in range(50))
    with pytest.raises(ValueError, match="keep_lane_frac"):
        ds.ExpertDataConfig(keep_lane_frac=1.5)
    one = ds.ExpertDataConfig(episodes=1, budget=5, horizon=3, keep_lane_frac=1.0)
    ds.collect(tmp_path, one, progress=False)
    ep = ds.load_episodes(tmp_path)[0]
    assert bool(ep["keep_lane"]) and not set(ep["actions"].tolist()) & {0, 2}


@pytest.mark.parametrize("kwargs, message", [({"budget": 4}, "budget"), ({"gamma": 1.0}, "gamma"),
                                             ({"crash_value": -1}, "crash_value"), ({"partner_action": 7}, "partner"),
                                             ({"lane_change_cost": 2.0}, "lane_change_cost")])
def test_tree_search_config_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TreeSearchConfig(**kwargs)


# ---------------------------------------------------------------- expert data


def test_collect_is_resumable_and_windows_are_padded(tmp_path):
    cfg = ds.ExpertDataConfig(episodes=2, budget=5, horizon=3, seed=0)
    ds.collect(tmp_path, cfg, progress=False)
    stamp = (tmp_path / "episodes" / "ep_00000.npz").stat().st_mtime_ns
    ds.collect(tmp_path, ds.ExpertDataConfig(episodes=3, budget=5, horizon=3, seed=0), progress=False)
    assert (tmp_path / "episodes" / "ep_00000.npz").stat().st_mtime_ns == stamp     # not redone
    eps = ds.load_episodes(tmp_path)
    assert len(eps) == 3 and eps[0]["states"].shape == (4, 2, 7) and eps[0]["actions"].shape == (3,)
    assert str(eps[0]["end"]) == "horizon"
    with pytest.raises(ValueError, match="holds expert data made with"):
        ds.collect(tmp_path, ds.ExpertDataConfig(episodes=3, budget=10, horizon=3), progress=False)
    w = ds.DrivingWindows(eps, horizon=4)
    assert len(w) == 9 and w.get_batch(np.arange(2))["future"].shape == (2, 4, 7)
    first = w[0]
    np.testing.assert_allclose(first["future"][0], eps[0]["states"][1, 0])
    assert json.loads((tmp_path / "manifest.json").read_text())["config"]["budget"] == 5


def test_future_padding_rules():
    track = np.zeros((3, 7), np.float32)
    track[:, 0], track[:, 1], track[:, 3] = 1, [0, 10, 20], 10.0
    drive_on = ds._future(track, 1, 3, crashed=False)
    np.testing.assert_allclose(drive_on[:, 1], [20, 30, 40])           # constant velocity past the end
    held = ds._future(track, 1, 3, crashed=True)
    np.testing.assert_allclose(held[:, 1], [20, 20, 20])


def test_crashed_episodes_are_left_out_by_default():
    ep = {"states": np.ones((3, 2, 7), np.float32), "actions": np.ones(2, np.int64), "end": np.asarray("crash")}
    assert len(ds.DrivingWindows([ep], 2, include_crashes=True)) == 2
    with pytest.raises(ValueError, match="no windows"):
        ds.DrivingWindows([ep], 2)


# ---------------------------------------------------------------- world model and composition


def _scene(B=2, K=3, seed=0):
    g = np.random.default_rng(seed)
    ego = np.tile(np.array([1, 30, 4, 30, 0, 1, 0], np.float32), (B, 1))
    ego[:, 1] += g.uniform(0, 100, B)
    others = np.tile(np.array([1, 60, 0, 28, 0, 1, 0], np.float32), (B, K, 1))
    others[..., 1] += g.uniform(-30, 80, (B, K))
    return torch.tensor(ego), torch.tensor(others)


def _fitted_model(seed=0):
    torch.manual_seed(seed)
    model = DrivingWorldModel(TINY)
    ego, others = _scene(16, 1, seed)
    fut = ego[:, None].repeat(1, TINY.horizon, 1)
    fut[..., 1] += torch.arange(1, TINY.horizon + 1) * 30.0
    model.fit_normalizer([{"ego": ego, "other": others[:, 0], "future": fut}])
    return model, {"ego": ego, "other": others[:, 0], "future": fut}


def test_loss_is_finite_and_trains():
    model, batch = _fitted_model()
    loss = model.loss(batch)
    loss.backward()
    assert torch.isfinite(loss) and model.unet.out.weight.grad is not None


def test_composition_is_eq5_in_one_batched_forward():
    model, _ = _fitted_model()
    model.eval()
    ego, others = _scene(B=2, K=3)
    conds = [model.condition(ego, None)] + [model.condition(ego, others[:, k]) for k in range(3)]
    x, sigma = torch.randn(2, TINY.horizon, 7), torch.full((2,), 1.3)
    calls = []
    hook = model.unet.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    with torch.no_grad():
        composed = guided(model.denoise, x, sigma, conds, [1.0, 1.0, 1.0])
    assert calls == [8]                                                # (K + 1) x B rows, one call
    with torch.no_grad():
        d_u = model.denoise(x, sigma, conds[0])
        expected = d_u + sum(model.denoise(x, sigma, c) - d_u for c in conds[1:])
    hook.remove()
    torch.testing.assert_close(composed, expected, atol=1e-5, rtol=1e-4)
    # One vehicle at weight 1 is the plain conditional model (the "nearest" planner).
    with torch.no_grad():
        torch.testing.assert_close(guided(model.denoise, x, sigma, conds[:2], [1.0]), model.denoise(x, sigma, conds[1]))


def test_sample_shapes_and_determinism():
    model, _ = _fitted_model()
    ego, others = _scene(B=2, K=3)
    cfg = SamplerConfig(steps=2)
    a = model.sample(ego, others, n=3, sampler=cfg, generator=torch.Generator().manual_seed(1))
    b = model.sample(ego, others, n=3, sampler=cfg, generator=torch.Generator().manual_seed(1))
    assert a.shape == (2, 3, TINY.horizon, 7) and torch.equal(a, b)
    assert model.sample(ego, others[:, :0], n=1, sampler=cfg).shape == (2, 1, TINY.horizon, 7)   # K = 0
    with pytest.raises(ValueError, match="guidance weights"):
        model.sample(ego, others, weights=[1.0], sampler=cfg)


def test_config_checks_the_horizon():
    with pytest.raises(ValueError, match="divisible"):
        DrivingWorldModelConfig(horizon=6, channel_mults=(1, 2, 4))


# ---------------------------------------------------------------- planner


def test_select_conditions_orders_by_distance():
    state = np.zeros((4, 7), np.float32)
    state[:, 0] = 1
    state[:, 1] = [100, 180, 90, 400]
    state[2, 0] = 1
    got = select_conditions(state, 0, "composed", 200.0)
    np.testing.assert_array_equal(got[:, 1], [90, 180])                # nearest first, far one dropped
    assert select_conditions(state, 0, "nearest", 200.0)[:, 1].tolist() == [90]


def test_inverse_planner_recovers_simulated_actions():
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others")
    env.reset(seed=0)
    env.step({"vehicle_0": 4})                                         # slow down: every action available
    v = env.scenario.fleet[0]
    actions = env.scenario.available_actions(0)
    assert set(actions) >= {1, 3, 4}
    for a in actions:
        assert inverse_plan(v, simulate_alone(v, [a])[0], actions) == a
    # simulate_alone leaves the real vehicle untouched and matches the real step when nothing is near.
    before = env.state()[0].copy()
    outcome = simulate_alone(v, [3])[0]
    np.testing.assert_array_equal(env.state()[0], before)
    env.step({"vehicle_0": 3})
    np.testing.assert_allclose(env.state()[0], outcome, atol=1e-4)


def _car(x, y, vx, vy=0.0):
    return np.array([1.0, x, y, vx, vy, 1.0, 0.0])


def test_time_to_collision_ahead_behind_and_overlap():
    ego = _car(100, 4, 30)
    # 20 m ahead (15 m bumper gap) closing at 10 m/s; a faster car 30 m behind closing at 5 m/s;
    # a car in the other lane and an absent slot never count.
    others = np.stack([_car(120, 4, 20), _car(70, 4, 35), _car(101, 0, 10), np.zeros(7)])
    same = np.abs(others[:, 2] - ego[2]) < 2.0
    ttc, gap = time_to_collision(ego, others, same)
    assert ttc == pytest.approx(1.5) and gap == pytest.approx(15.0)
    assert time_to_collision(ego, others[2:3], np.array([False])) == (np.inf, np.inf)
    ttc, gap = time_to_collision(ego, np.stack([_car(103, 4, 30)]), np.array([True]))
    assert ttc == 0.0 and gap == pytest.approx(-2.0)


def test_safe_actions_filter_and_fallback():
    outcomes = {1: _car(130, 4, 30), 0: _car(130, 0.6, 30), 4: _car(127.5, 4, 25)}
    slow_ahead = _car(135, 4, 20)                       # at 155 in 1 s: IDLE leaves 20 m closing at 10 m/s
    assert safe_actions(outcomes, slow_ahead[None], SafetyRule(ttc=1.5)) == [0, 1, 4]
    assert safe_actions(outcomes, slow_ahead[None], SafetyRule(ttc=3.0)) == [0, 4]
    # a car moving into the left lane blocks it now and 1 s later; nothing is safe at 10 s, so the
    # fallback is the largest time to collision (braking).
    merging = _car(132, 2.5, 20, vy=-2.0)
    assert safe_actions(outcomes, np.stack([slow_ahead, merging]), SafetyRule(ttc=3.0)) == [4]
    assert safe_actions(outcomes, np.stack([slow_ahead, merging]), SafetyRule(ttc=10.0)) == [4]


def test_swept_check_catches_a_lane_change_across_a_car():
    env = highway_merge_v0.parallel_env(n_vehicles=2, ramp_vehicle=False, idm_vehicles="others")
    env.reset(seed=0)
    v = env.scenario.fleet[0]
    ego = env.state()[0]                                          # right lane, y = 4
    paths = {a: simulate_alone(v, [a], every_frame=True)[0] for a in env.scenario.available_actions(0)}
    assert paths[1].shape == (15, 7)
    np.testing.assert_allclose(paths[1][-1], simulate_alone(v, [1])[0])
    # a car in the left lane 6 m ahead, 15 m/s slower: at the end of the lane change the ego is
    # ~9 m ahead of it (the end point alone looks safe), but it cuts across it on the way.
    beside = _car(ego[1] + 6.0, 0.0, ego[3] - 15.0)
    assert swept_overlap(paths[0], beside[None]) < 0 < swept_overlap(paths[1], beside[None])
    assert time_to_collision(paths[0][-1], beside[None] + np.r_[0, ego[3] - 15.0, 0, 0, 0, 0, 0],
                             np.array([True]))[0] == np.inf
    assert 0 not in safe_actions(paths, beside[None], SafetyRule(ttc=3.0))
    assert 0 in safe_actions({a: p[-1] for a, p in paths.items()}, beside[None], SafetyRule(ttc=3.0))


def test_a_car_on_the_ramp_counts_as_in_the_right_lane():
    idle = _car(130, 4, 30)                                       # the ego's 1 s outcomes, right lane
    ramp_car = _car(120, 8, 19)                                   # on the ramp, 10 m/s slower, ahead
    assert safe_actions({1: idle, 0: _car(130, 0.6, 30)}, ramp_car[None], SafetyRule(ttc=3.0)) == [0]
    assert safe_actions({1: idle}, _car(120, 0, 19)[None], SafetyRule(ttc=3.0)) == [1]   # the left lane is not the ramp


def test_safety_filter_overrides_the_target_only_when_unsafe():
    env = highway_merge_v0.parallel_env(n_vehicles=2, idm_vehicles="others")
    env.reset(seed=0)
    v = env.scenario.fleet[0]
    ego = env.state()[0]
    actions = env.scenario.available_actions(0)
    faster = simulate_alone(v, [3])[0] if 3 in actions else simulate_alone(v, [1])[0]
    wall = _car(ego[1] + 25.0, ego[2], 0.0)             # a stopped car 25 m ahead in the ego's lane
    unsafe_pick = inverse_plan(v, faster, actions)
    safe_pick = inverse_plan(v, faster, actions, others=wall[None], rule=SafetyRule(ttc=2.0))
    assert safe_pick != unsafe_pick
    assert inverse_plan(v, faster, actions, others=np.zeros((1, 7)), rule=SafetyRule(ttc=2.0)) == unsafe_pick
    with pytest.raises(ValueError, match="ttc must be >= 0"):
        DrivingPlannerConfig(safety_ttc=-1.0)


@pytest.mark.parametrize("mode, safety", [("composed", {}), ("nearest", {}),
                                          ("composed", dict(safety_ttc=4.0, safety_brake_gap=5.0,
                                                            safety_lead_decel=True))])
def test_one_planning_step(mode, safety):
    model, _ = _fitted_model()
    planner = WorldModelPlanner(model, DrivingPlannerConfig(mode=mode, samples=2, sampler=SamplerConfig(steps=2),
                                                            **safety))
    env = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles="others")
    env.reset(seed=0)
    a = planner.act(env, "vehicle_0")
    assert a in env.scenario.available_actions(0)
    assert planner.last_prediction.shape == (2, TINY.horizon, 7)
    planner.reset()
    assert planner.act(env, "vehicle_0") == a                          # reseeded: same decision
    with pytest.raises(ValueError, match="unknown planner mode"):
        DrivingPlannerConfig(mode="mean")


def test_product_composition_lets_one_vehicle_veto_an_action():
    actions = [0, 1, 2]
    ahead = vote_distribution(np.array([0, 0, 0, 1]), actions, 0.5)    # a car ahead: change lanes
    beside = vote_distribution(np.array([1, 1, 1, 1]), actions, 0.5)   # a car beside: keep the lane
    prior = vote_distribution(np.array([1, 1, 1, 1]), actions, 0.5)    # no car: keep the lane
    np.testing.assert_allclose(ahead, [3.5 / 5.5, 1.5 / 5.5, 0.5 / 5.5])
    assert product_choice(ahead[None], prior) == 0                      # alone, the car ahead decides
    # A condition that predicts what the prior does cancels out (eq. 4), whatever it is ...
    assert product_choice(np.stack([ahead, beside]), prior) == 0
    # ... but one that rules action 0 out (the prior allows it) vetoes it.
    veto = vote_distribution(np.array([2, 2, 2, 1]), actions, 0.5)
    flat = vote_distribution(np.array([0, 1, 2, 0, 1, 2]), actions, 0.5)
    assert product_choice(np.stack([ahead, veto]), flat) != 0
    assert product_choice(np.stack([ahead, beside]), prior, prior=0.0) == 1   # plain product: majority
    outcomes = {0: np.array([1, 0, 0, 0, 0, 1, 0.]), 2: np.array([1, 10, 0, 0, 0, 1, 0.])}
    targets = np.array([[1, 1, 0, 0, 0, 1, 0], [1, 9, 0, 0, 0, 1, 0], [1, 5, 0, 0, 0, 1, 0]], np.float64)
    np.testing.assert_array_equal(closest_actions(outcomes, targets), [0, 2, 0])   # tie: lower id
    with pytest.raises(ValueError, match="product_alpha"):
        DrivingPlannerConfig(mode="product", product_alpha=0.0)


def test_one_product_planning_step_batches_one_condition_per_vehicle():
    model, _ = _fitted_model()
    planner = WorldModelPlanner(model, DrivingPlannerConfig(mode="product", samples=3, sampler=SamplerConfig(steps=2)))
    env = highway_merge_v0.parallel_env(n_vehicles=4, idm_vehicles="others")
    env.reset(seed=0)
    a = planner.act(env, "vehicle_0")
    k = len(select_conditions(np.asarray(env.state(), np.float32), 0, "composed", planner.cfg.max_distance))
    assert a in env.scenario.available_actions(0) and k >= 1
    assert planner.last_prediction.shape == (3 * k, TINY.horizon, 7)
    planner.reset()
    assert planner.act(env, "vehicle_0") == a


# ---------------------------------------------------------------- training, export, loading


def test_train_export_load_roundtrip(tmp_path):
    model, batch = _fitted_model()
    windows = type("W", (), {"__len__": lambda s: 16,
                             "get_batch": lambda s, i: {k: v[torch.as_tensor(i)].numpy() for k, v in batch.items()}})()
    trained = train(KIND, TINY, windows, tmp_path / "run", TrainConfig(steps=3, progress=False, checkpoint_every=2))
    stem = export_world_model(trained, tmp_path / "wm", command="test")
    loaded, meta = load_world_model(stem)
    assert meta["kind"] == KIND and loaded.cfg == TINY
    torch.testing.assert_close(loaded.probe_sample(), trained.probe_sample(), atol=0.05, rtol=0)
    (tmp_path / "wm.safetensors").write_bytes(b"broken")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_world_model(stem)
    with pytest.raises(CheckpointError, match="missing"):
        load_world_model(tmp_path / "nothing")


def test_extrapolation_at_constant_velocity_and_braking_to_a_stop():
    cars = np.stack([_car(100, 0, 20), _car(50, 4, 10)])
    x = extrapolate_x(cars, np.array([1.0, 4.0]))
    np.testing.assert_allclose(x, [[120, 60], [180, 90]])
    x = extrapolate_x(cars, np.array([1.0, 4.0]), decel=np.array([-5.0, 0.0]))
    np.testing.assert_allclose(x[:, 0], [117.5, 140.0])            # stopped after 4 s, 40 m on
    np.testing.assert_allclose(x[:, 1], [60, 90])


def _ego_paths():
    """vehicle_0 of a two-car scene (right lane, 30 m/s), its 1 s paths and braking paths."""
    env = highway_merge_v0.parallel_env(n_vehicles=2, ramp_vehicle=False, idm_vehicles="others",
                                        target_speeds=(10, 15, 20, 25, 30))
    env.reset(seed=0)
    v = env.scenario.fleet[0]
    actions = env.scenario.available_actions(0)
    paths = {a: simulate_alone(v, [a], every_frame=True)[0] for a in actions}
    return env.state()[0], paths, braking_paths(v, actions)


def test_braking_rule_lets_the_ego_close_on_a_car_it_can_still_brake_behind():
    ego, paths, braking = _ego_paths()
    assert all(b.shape == (60, 7) for b in braking.values())
    for a in paths:                                     # the braking path starts with the action's path
        np.testing.assert_allclose(braking[a][:15], paths[a])
    # 45 m ahead (40 m bumper gap), 10 m/s slower: in 1 s the gap is 30 m at 10 m/s closing (3 s to
    # collision): the 4 s rule forbids keeping the speed, but braking from there stops well short.
    lead = _car(ego[1] + 45.0, ego[2], ego[3] - 10.0)
    assert 1 not in safe_actions(paths, lead[None], SafetyRule(ttc=4.0))
    kept = safe_actions(paths, lead[None], SafetyRule(ttc=4.0, brake_gap=5.0), braking=braking)
    assert 1 in kept and 4 in kept
    assert braking_gap(braking[1], lead[None], np.full((3, 1), ego[2])) > 5.0
    # a stopped car 25 m ahead: braking in the lane cannot keep 5 m of room; what is allowed is the
    # swerve to the left lane if its room suffices, else the action with the most room
    wall = _car(ego[1] + 25.0, ego[2], 0.0)
    room = {a: braking_gap(braking[a], wall[None], np.full((3, 1), ego[2])) for a in braking}
    assert max(room[a] for a in room if a != 0) < 5.0
    allowed = safe_actions(paths, wall[None], SafetyRule(ttc=4.0, brake_gap=5.0), braking=braking)
    expected = [0] if room[0] >= 5.0 else [max(room, key=room.get)]
    assert allowed == expected and 1 not in allowed
    # the same lead braking hard (6 m/s^2) leaves no room to keep the speed
    assert 1 not in safe_actions(paths, lead[None], SafetyRule(ttc=4.0, brake_gap=5.0), braking=braking,
                                 decel=np.array([-6.0]))
    with pytest.raises(ValueError, match="braking paths"):
        safe_actions(paths, lead[None], SafetyRule(ttc=4.0, brake_gap=5.0))


def test_braking_rule_leaves_the_cars_behind_to_the_time_to_collision_rule():
    ego, paths, braking = _ego_paths()
    # 20 m behind in the ego's lane, 10 m/s faster: the braking rule ignores it, the 4 s rule does not
    chaser = _car(ego[1] - 20.0, ego[2], ego[3] + 10.0)
    assert braking_gap(braking[1], chaser[None], np.full((3, 1), ego[2])) == np.inf
    assert 4 not in safe_actions(paths, chaser[None], SafetyRule(ttc=4.0, brake_gap=5.0), braking=braking)


def test_strict_lane_change_keeps_the_margin_ahead_in_the_target_lane_and_falls_back_in_lane():
    ego, paths, braking = _ego_paths()
    left = ego[2] - 4.0
    assert 0 in paths and abs(paths[0][-1, 2] - left) < 2.0         # LANE_LEFT ends in the left lane
    # the left lane's car 45 m ahead, 10 m/s slower: room to brake behind it, but 3 s to collision
    slow_left = _car(ego[1] + 45.0, left, ego[3] - 10.0)
    assert 0 in safe_actions(paths, slow_left[None], SafetyRule(ttc=4.0, brake_gap=5.0), braking=braking)
    strict = safe_actions(paths, slow_left[None], SafetyRule(ttc=4.0, brake_gap=5.0, strict_lane_change=True),
                          braking=braking)
    assert 0 not in strict and 1 in strict                          # keeping the lane is still fine
    # stopped cars 25 m ahead in both lanes: nothing passes; the strict fallback brakes in the lane
    walls = np.stack([_car(ego[1] + 25.0, ego[2], 0.0), _car(ego[1] + 25.0, left, 0.0)])
    strict = safe_actions(paths, walls, SafetyRule(ttc=4.0, brake_gap=5.0, strict_lane_change=True), braking=braking)
    room = {a: min(braking_gap(braking[a], w[None], np.full((3, 1), w[2])) for w in walls) for a in braking}
    assert all(r < 5.0 for r in room.values())
    keep = {a: r for a, r in room.items() if a not in (0, 2)}
    assert strict == [max(keep, key=keep.get)] == [4]
    with pytest.raises(ValueError, match="strict_lane_change needs brake_gap"):
        DrivingPlannerConfig(safety_ttc=4.0, safety_strict_lane_change=True)


def test_planner_config_validates_the_braking_rule_and_reads_decelerations():
    with pytest.raises(ValueError, match="brake_gap must be >= 0"):
        DrivingPlannerConfig(safety_ttc=4.0, safety_brake_gap=-1.0)
    with pytest.raises(ValueError, match="brake_gap needs ttc > 0"):
        DrivingPlannerConfig(safety_brake_gap=5.0)
    rule = DrivingPlannerConfig(safety_ttc=4.0, safety_brake_gap=5.0, safety_strict_lane_change=True).safety_rule
    assert rule == SafetyRule(ttc=4.0, brake_gap=5.0, strict_lane_change=True) and rule.on
    assert not DrivingPlannerConfig().safety_rule.on
    planner = WorldModelPlanner(DrivingWorldModel(TINY), DrivingPlannerConfig(safety_ttc=4.0, safety_brake_gap=5.0,
                                                            safety_lead_decel=True))
    scene = np.stack([_car(100, 4, 30), _car(140, 4, 25), np.zeros(7)])
    assert planner.decelerations(scene, 0) is None                 # no last decision yet
    later = np.stack([_car(130, 4, 30), _car(162, 4, 19), np.zeros(7)])
    np.testing.assert_allclose(planner.decelerations(later, 0), [-6.0, 0.0])
    planner.reset()
    assert planner.decelerations(later, 0) is None
