"""Planning pieces against the real engine: plane reward, inverse dynamics, partner inference."""
from __future__ import annotations

import numpy as np
import pytest

from baselines import registry
from baselines.registry import PartnerEntry
from dizco_agent.dataset import dynamic_planes
from dizco_agent.planning.inverse_dynamics import InverseDynamics
from dizco_agent.planning.partner_inference import BackgroundInference, InferenceConfig, PartnerInference
from dizco_agent.planning.reward import PlaneReward, RewardConfig
from dizco_envs.overcooked import Action, EngineState, load_layout, step
from dizco_envs.overcooked.constants import EVENT_INDEX, Obj
from dizco_envs.overcooked.lossless import encode_lossless
from dizco_envs.overcooked.observations import encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv
from tests.envs.rollout_policies import goal_directed_actions

LAYOUTS = ["counter_circuit", "multi_strategy"]


def rollout(layout: str, kitchens: int, steps: int, seed: int, noise: float = 0.1):
    """Goal-directed rollouts: states (T+1 of them), actions (T, B, 2), step results."""
    lay = load_layout(layout)
    rng = np.random.default_rng(seed)
    s = EngineState.initial(lay, kitchens)
    states, actions, results = [s.copy()], [], []
    for _ in range(steps):
        a = goal_directed_actions(lay, s, rng, noise=noise)
        results.append(step(lay, s, a, track_events=True))
        actions.append(a)
        states.append(s.copy())
    return lay, states, np.array(actions), results


@pytest.fixture(scope="module", params=LAYOUTS)
def rollouts(request):
    return rollout(request.param, kitchens=12, steps=400, seed=7)


def test_plane_reward_equals_the_engine_reward(rollouts):
    lay, states, _, results = rollouts
    reward = PlaneReward(lay)
    frames = np.stack([dynamic_planes(encode_lossless(lay, s, 400)) for s in states])   # (T+1, B, 2, 20, W, H)
    team = np.stack([r.team_reward for r in results])                                   # (T, B)
    assert team.sum() >= 200, "the rollouts should deliver soups"
    for seat in range(2):
        np.testing.assert_array_equal(reward(frames[:-1, :, seat], frames[1:, :, seat]), team)
    # Noisy imagined frames read the same.
    noisy = frames + np.random.default_rng(0).normal(0, 0.1, frames.shape).astype(np.float32)
    np.testing.assert_array_equal(reward(noisy[:-1, :, 0], noisy[1:, :, 0]), team)
    # trajectory_return over windows of 32 from full planes of s0.
    s0 = encode_lossless(lay, states[100], 400)[:, 1]
    fut = np.moveaxis(frames[101:133, :, 1], 0, 1)
    np.testing.assert_array_equal(reward.trajectory_return(s0, fut), team[100:132].sum(axis=0))


def test_shaping_is_off_by_default_and_counts_potting(rollouts):
    lay, states, _, results = rollouts
    frames = np.stack([dynamic_planes(encode_lossless(lay, s, 400)[:, 0]) for s in states])
    shaped = PlaneReward(lay, RewardConfig(shaping_weight=0.5))
    plain = PlaneReward(lay)
    ev = np.stack([r.events for r in results])
    potted = ev[..., EVENT_INDEX["potting_onion"]].sum(-1) + ev[..., EVENT_INDEX["potting_tomato"]].sum(-1)
    shaping = shaped.shaping(frames[:-1], frames[1:])
    assert (shaping >= 3 * potted).all() and shaping.sum() > 0
    np.testing.assert_allclose(shaped(frames[:-1], frames[1:]), plain(frames[:-1], frames[1:]) + 0.5 * shaping)


def test_inverse_dynamics_recovers_real_transitions(rollouts):
    lay, states, actions, _ = rollouts
    d = InverseDynamics(lay)
    same = total = 0
    for t in range(0, 400, 5):
        for b in range(12):
            seat = (t + b) % 2
            s, nxt = states[t].select(b), states[t + 1].select(b)
            target = dynamic_planes(encode_lossless(lay, nxt, 400)[0, seat])
            inf = d(s, target, ego_seat=seat)
            assert inf.distance == 0
            assert inf.successor.equal(nxt)[0], "D's action must produce the real next state"
            assert actions[t, b, 1 - seat] in d.consistent_partner_actions(s, nxt, seat)
            same += inf.ego_action == actions[t, b, seat]
            total += 1
    assert same / total > 0.7


def test_inverse_dynamics_ties_and_noise():
    lay = load_layout("counter_circuit")
    d = InverseDynamics(lay)
    s = EngineState.initial(lay)
    here = dynamic_planes(encode_lossless(lay, s, 400)[0, 0])
    here_next = here.copy()
    inf = d(s, here_next, ego_seat=0)      # nothing should change: STAY wins the tie
    assert inf.ego_action == Action.STAY and inf.partner_action == Action.STAY
    moved = s.copy()
    step(lay, moved, np.array([[Action.EAST, Action.WEST]]))
    target = dynamic_planes(encode_lossless(lay, moved, 400)[0, 1])
    noisy = target + np.random.default_rng(1).normal(0, 0.15, target.shape)
    inf = d(s, noisy, ego_seat=1)
    assert (inf.ego_action, inf.partner_action) == (Action.WEST, Action.EAST)


def test_ground_plan_follows_a_real_trajectory(rollouts):
    lay, states, actions, _ = rollouts
    d = InverseDynamics(lay)
    b, seat, t0, h = 3, 1, 150, 16
    future = np.stack([dynamic_planes(encode_lossless(lay, states[t0 + k].select(b), 400)[0, seat])
                       for k in range(1, h + 1)])
    plan = d.ground_plan(states[t0].select(b), future, ego_seat=seat)
    assert plan.ego_actions.shape == (h,) and (plan.distances == 0).all()
    real = EngineState.stack([states[t0 + k].select(b) for k in range(1, h + 1)])
    assert plan.states.equal(real).all()


def test_ground_batch_is_ground_plan_with_the_plan_actions(rollouts):
    lay, states, actions, _ = rollouts
    d = InverseDynamics(lay, margin=None)
    seat, t0, h = 0, 150, 12
    rng = np.random.default_rng(0)
    # Trajectory 0: a real future with its real ego actions; 1-3: noisy frames, random plans.
    real = np.stack([dynamic_planes(encode_lossless(lay, states[t0 + k].select(3), 400)[0, seat])
                     for k in range(1, h + 1)])
    futures = np.stack([real] + [real + rng.normal(0, 0.6, real.shape) for _ in range(3)]).astype(np.float32)
    plans = np.concatenate([actions[t0:t0 + h, 3, seat][None], rng.integers(6, size=(3, h))])
    grounded = d.ground_batch(states[t0].select(3), futures, seat, plans)
    assert grounded.shape == futures.shape
    np.testing.assert_array_equal(grounded[0], real)                  # the real future is reproduced
    for n in range(4):
        one = d.ground_plan(states[t0].select(3), futures[n], seat, plan=plans[n])
        np.testing.assert_array_equal(one.ego_actions, plans[n])
        frames = dynamic_planes(encode_lossless(lay, one.states, 400)[:, seat])
        np.testing.assert_array_equal(grounded[n], frames)
    with pytest.raises(ValueError, match="do not cover"):
        d.ground_batch(states[t0].select(3), futures, seat, plans[:2])


PARTNERS = [PartnerEntry("scripted_dish_runner", 7), PartnerEntry("scripted_noisy", 2),
            PartnerEntry("sp_s0_init", 4), PartnerEntry("bc_train", 0)]


def _history(layout: str, partner: str, steps: int, seed: int):
    """One real game of scripted_onion_first (seat 0) with ``partner`` (seat 1)."""
    ego = registry.load("scripted_onion_first", layout, seed=seed)
    other = registry.load(partner, layout, agent="player_1", seed=seed + 1)
    vec = OvercookedVectorEnv(1, layout=layout, encode_obs=False)
    vec.reset()
    for p in (ego, other):
        p.reset()
    out = []
    for _ in range(steps):
        a = np.array([[ego.act_batch(encode(vec.layout, vec.state, ego.obs_type, 400)[:, 0])[0],
                       other.act_batch(encode(vec.layout, vec.state, other.obs_type, 400)[:, 1])[0]]])
        before = vec.state.copy()
        vec.step(a)
        out.append((before, vec.state.copy(), a[0]))
    return out


@pytest.mark.parametrize("true_index", [0, 2, 3])
def test_partner_posterior_concentrates_on_the_generator(true_index):
    layout = "counter_circuit"
    inf = PartnerInference(layout, PARTNERS, InferenceConfig(window=60, top_k=2))
    np.testing.assert_allclose(inf.posterior(), 0.25)
    for s, nxt, a in _history(layout, PARTNERS[true_index].name, 60, seed=true_index):
        if true_index == 3:
            inf.update(s, int(a[1]), ego_seat=0)                            # action given
        else:
            inf.update_transition(s, nxt, ego_seat=0, ego_action=int(a[0]))  # action recovered
    post = inf.posterior()
    assert post[true_index] > 0.9, (PARTNERS[true_index].name, post)
    assert inf.map_partner() == PARTNERS[true_index].partner_id
    ids, weights = inf.mix()
    assert ids[0] == PARTNERS[true_index].partner_id and len(ids) == 2 and np.isclose(weights.sum(), 1)
    inf.reset()
    assert inf.num_observations == 0


def test_background_inference_scores_what_the_planner_would_and_forgets_on_reset():
    layout = "counter_circuit"
    history = _history(layout, PARTNERS[2].name, 30, seed=2)
    direct = PartnerInference(layout, PARTNERS, InferenceConfig(window=60, top_k=2))
    background = BackgroundInference(PartnerInference(layout, PARTNERS, InferenceConfig(window=60, top_k=2)))
    try:
        assert background.mix() is None
        for s, nxt, _ in history:
            direct.update_transition(s, nxt, ego_seat=0)
            background.submit(s, nxt, ego_seat=0)
        assert background.drain()
        ids, weights = background.mix()
        np.testing.assert_array_equal(ids, direct.mix()[0])
        np.testing.assert_allclose(weights, direct.mix()[1])
        np.testing.assert_allclose(background.inference.posterior(), direct.posterior())
        for s, nxt, _ in history:            # a new episode starts while these are still queued
            background.submit(s, nxt, ego_seat=0)
        background.reset()
        assert background.mix() is None
        for s, nxt, _ in history[:3]:
            background.submit(s, nxt, ego_seat=0)
        assert background.drain()
        assert background.inference.num_observations == 3      # none of the old episode's steps
    finally:
        background.close()
    assert not background._thread.is_alive()


def test_partner_inference_refuses_the_proxy():
    with pytest.raises(ValueError, match="held-out"):
        PartnerInference("counter_circuit", [PartnerEntry("human_proxy", 0)])


def test_a_tie_goes_to_the_plans_own_action_when_given():
    dist = np.full((6, 6), 9)
    dist[int(Action.STAY)] = 2          # STAY and INTERACT explain the frame equally well ...
    dist[int(Action.INTERACT)] = 2
    dist[int(Action.NORTH)] = 3         # ... NORTH is worse
    assert InverseDynamics._pick_ego(dist) == int(Action.STAY)                        # "do less" first
    assert InverseDynamics._pick_ego(dist, prior=int(Action.INTERACT)) == int(Action.INTERACT)
    assert InverseDynamics._pick_ego(dist, prior=int(Action.NORTH)) == int(Action.STAY)   # not tied: ignored
    assert InverseDynamics._pick_ego(dist, prior=int(Action.NORTH), margin=1) == int(Action.NORTH)
    dist[int(Action.EAST)] = 20         # far worse than the best, yet margin None keeps the plan
    assert InverseDynamics._pick_ego(dist, prior=int(Action.EAST), margin=None) == int(Action.EAST)
    assert InverseDynamics._pick_ego(dist, margin=None) == int(Action.STAY)            # no prior: argmin
    with pytest.raises(ValueError, match="margin"):
        InverseDynamics("counter_circuit", margin=-1)


def test_pickup_shaping_pays_only_real_pickups_and_only_when_useful(rollouts):
    lay, states, _, results = rollouts
    frames = np.stack([dynamic_planes(encode_lossless(lay, s, 400)[:, 0]) for s in states])
    ev = np.stack([r.events for r in results]).sum(axis=2)                       # (T, B, E) over players
    held = np.stack([s.held for s in states])                                    # (T+1, B, 2)
    got = (held[:-1] == Obj.NONE)                                                # (the engine logs no event
    dish_ev = (got & (held[1:] == Obj.DISH)).sum(-1)                             # for a tomato from its
    ingredient_ev = (got & np.isin(held[1:], (Obj.ONION, Obj.TOMATO))).sum(-1)   # dispenser, as the reference)
    base = PlaneReward(lay, RewardConfig(shaping_weight=1.0)).shaping(frames[:-1], frames[1:])
    dish = PlaneReward(lay, RewardConfig(shaping_weight=1.0, dish_pickup=3.0)).shaping(frames[:-1], frames[1:]) - base
    ingredient = PlaneReward(lay, RewardConfig(shaping_weight=1.0, ingredient_pickup=1.0)).shaping(
        frames[:-1], frames[1:]) - base
    assert dish.sum() > 0 and ingredient.sum() > 0
    assert (dish <= 3 * dish_ev).all() and (ingredient <= ingredient_ev).all()   # never without a pickup
    assert (dish < 3 * dish_ev).any(), "a dish picked up with no soup in any pot is not paid"
    # the reference's 'useful dish pickup' (no dish on a counter, fewer dishes held than non-empty
    # pots) and ours (fewer dishes held than pots holding a soup) agree on most pickups
    useful = ev[..., EVENT_INDEX["useful_dish_pickup"]]
    both = ((dish > 0) == (useful > 0))[dish_ev > 0]
    assert both.mean() > 0.5


def test_discounted_sum_weights_step_k_by_the_discount_to_the_k():
    from dizco_agent.planning.reward import discounted_sum
    r = np.array([[1.0, 2.0, 4.0], [0.0, 0.0, 8.0]], np.float32)
    np.testing.assert_allclose(discounted_sum(r), [7.0, 8.0])
    np.testing.assert_allclose(discounted_sum(r, 0.5), [3.0, 2.0])
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="discount"):
            discounted_sum(r, bad)
