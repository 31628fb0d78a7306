"""Algorithm 1 with stand-in models: the search finds the plan that really delivers."""
from __future__ import annotations

import numpy as np
import pytest

from baselines.policy import PolicyBase
from dizco_agent.config import Aggregate
from dizco_agent.planning.inverse_dynamics import InverseDynamics
from dizco_agent.planning.oracles import EngineImaginer, GoToOnionProposer, RandomProposer
from dizco_agent.planning.reward import PlaneReward
from dizco_agent.planning.search import PartnerCondition, choose, first_action_votes, search
from dizco_envs import overcooked_v0
from dizco_envs.overcooked import Action, load_layout
from dizco_envs.overcooked.lossless import encode_lossless
from dizco_envs.overcooked.state_dict import from_state_dict


class Stay(PolicyBase):
    name = "stay"

    def act_batch(self, obs):
        return np.full(len(obs), Action.STAY)


class FixedPlans:
    def __init__(self, plans):
        self.plans = np.asarray(plans)

    def propose(self, history, reward_to_go, n, seed, noise_head=None):
        return self.plans[:n]


def _soup_at_window_state():
    env = overcooked_v0.parallel_env()
    env.reset()
    d = env.state_dict()
    soup = {"name": "soup", "position": (6, 1), "_ingredients": [{"name": "onion", "position": (6, 1)}] * 3,
            "cooking_tick": 20, "cook_time": 20, "_cooking_tick": 20}
    # Player 0 one step north of the window cell's neighbour: (6, 1) facing north; the window is (7, 2).
    d["players"][0].update(position=(6, 1), orientation=(0, -1), held_object=soup)
    return from_state_dict(load_layout("counter_circuit"), d)


def test_choose_breaks_ties_by_the_plan_mean():
    returns = np.array([[0, 20, 0], [20, 20, 0], [0, 0, 0]])
    assert choose(returns) == (1, 0)


def test_choose_by_mean_prefers_the_reliable_plan_over_the_lucky_one():
    returns = np.array([[20, 0, 0], [10, 10, 10], [0, 10, 0]])
    assert choose(returns, Aggregate.MAX) == (0, 0)
    assert choose(returns, Aggregate.MEAN) == (1, 0)
    # equal means: the better best simulation, then the lower index; j is the row's argmax
    assert choose(np.array([[5, 5], [0, 10], [10, 0]]), "mean") == (1, 1)


def test_search_finds_the_delivering_plan_with_a_perfect_model():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    h = 8
    stay = [Action.STAY] * h
    wander = [Action.WEST] * h
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * (h - 3)   # to (6,2), face east
    proposer = FixedPlans([stay, wander, deliver])
    imaginer = EngineImaginer(layout, Stay())
    history = encode_lossless(layout, state, 400)[:, 0]
    result = search(state, 0, history, proposer, imaginer, PlaneReward(layout), InverseDynamics(layout),
                    num_candidates=3, sims_per_candidate=2, plan_steps=4, reward_to_go=150.0,
                    partner=PartnerCondition.unconditional())
    assert result.best[0] == 2
    assert result.returns[2].tolist() == [20.0, 20.0] and result.returns[:2].max() == 0
    # The grounded actions reproduce the delivery in the real engine.
    env = overcooked_v0.parallel_env()
    from dizco_envs.overcooked.state_dict import to_state_dict
    env.reset(options={"state": to_state_dict(layout, state)})
    total = 0.0
    for a in result.actions:
        _, r, *_ = env.step({"player_0": int(a), "player_1": int(Action.STAY)})
        total += r["player_0"]
    assert total == 20.0


class PlanBlindImaginer:
    """A world model that ignores the plan: every candidate imagines candidate ``source``'s real future."""

    def __init__(self, engine: EngineImaginer, source: int):
        self.engine, self.source = engine, source

    def imagine(self, state, plans, partner, sims, seed):
        futures = self.engine.imagine(state, plans, partner, sims, seed)
        return np.repeat(futures[self.source:self.source + 1], len(plans), axis=0)


def test_grounded_scores_credit_only_the_plan_that_really_delivers():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    h = 8
    stay = [Action.STAY] * h
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * (h - 3)
    imaginer = PlanBlindImaginer(EngineImaginer(layout, Stay()), source=1)   # all imagine the delivery
    history = encode_lossless(layout, state, 400)[:, 0]
    kw = dict(num_candidates=2, sims_per_candidate=1, plan_steps=4, reward_to_go=150.0,
              partner=PartnerCondition.unconditional())
    args = (state, 0, history, FixedPlans([stay, deliver]), imaginer, PlaneReward(layout), InverseDynamics(layout))
    blind = search(*args, **kw)
    assert blind.returns[:, 0].tolist() == [20.0, 20.0] and blind.best[0] == 0    # the tie goes to "stay"
    grounded = search(*args, **kw, score_grounded=True)
    assert grounded.returns[:, 0].tolist() == [0.0, 20.0] and grounded.best[0] == 1


class ShownPlansImaginer:
    """A world model that imagines the real future of ``shown[i]`` for candidate i, whatever its plan."""

    def __init__(self, engine: EngineImaginer, shown):
        self.engine, self.shown = engine, np.asarray(shown)

    def imagine(self, state, plans, partner, sims, seed):
        return self.engine.imagine(state, self.shown[: len(plans)], partner, sims, seed)


def test_frame_tiebreak_ranks_grounded_ties_by_their_imagined_frames():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    stay = [Action.STAY] * 8
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * 5
    # Both candidates stay (neither really delivers); candidate 1's imagined future shows a delivery.
    imaginer = ShownPlansImaginer(EngineImaginer(layout, Stay()), [stay, deliver])
    history = encode_lossless(layout, state, 400)[:, 0]
    kw = dict(num_candidates=2, sims_per_candidate=2, plan_steps=4, reward_to_go=150.0,
              partner=PartnerCondition.unconditional(), score_grounded=True)
    args = (state, 0, history, FixedPlans([stay, stay]), imaginer, PlaneReward(layout), InverseDynamics(layout))
    plain = search(*args, **kw)
    assert plain.returns.max() == 0 and plain.best == (0, 0)                 # the tie goes to candidate 0
    broken = search(*args, **kw, frame_tiebreak=True)
    np.testing.assert_array_equal(broken.returns, plain.returns)             # still scored grounded
    assert broken.best == (1, 0)
    # a grounded difference still wins over the frames: candidate 1 now really delivers
    real = search(state, 0, history, FixedPlans([stay, deliver]), ShownPlansImaginer(
        EngineImaginer(layout, Stay()), [deliver, stay]), PlaneReward(layout), InverseDynamics(layout), **kw,
        frame_tiebreak=True)
    assert real.returns[:, 0].tolist() == [0.0, 20.0] and real.best == (1, 0)


def test_vote_tiebreak_plays_the_first_action_most_candidates_share():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    stay = [Action.STAY] * 8
    north, east = [Action.NORTH] + [Action.STAY] * 7, [Action.EAST] + [Action.STAY] * 7
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * 5
    assert first_action_votes(np.array([stay, north, east, north]), 2).tolist() == [[1, 1], [2, 2], [1, 1], [2, 2]]
    history = encode_lossless(layout, state, 400)[:, 0]
    kw = dict(num_candidates=4, sims_per_candidate=2, plan_steps=4, reward_to_go=150.0,
              partner=PartnerCondition.unconditional(), score_grounded=True)
    imaginer = EngineImaginer(layout, Stay())
    args = (state, 0, history, FixedPlans([stay, east, north, north]), imaginer, PlaneReward(layout),
            InverseDynamics(layout))
    plain = search(*args, **kw)
    assert plain.returns.max() == 0 and plain.best == (0, 0)              # all tie: candidate 0
    voted = search(*args, **kw, vote_tiebreak=True)
    np.testing.assert_array_equal(voted.returns, plain.returns)
    assert voted.best == (2, 0) and voted.actions[0] == Action.NORTH      # the first of the two norths
    # a grounded difference still wins over the vote: the lone delivering plan
    real = search(state, 0, history, FixedPlans([north, north, deliver, north]), imaginer, PlaneReward(layout),
                  InverseDynamics(layout), **kw, vote_tiebreak=True)
    assert real.best[0] == 2 and real.returns[2].max() == 20.0
    with pytest.raises(ValueError, match="pick one"):
        search(*args, **kw, vote_tiebreak=True, frame_tiebreak=True)


def test_choose_consults_the_tiebreak_only_between_ties():
    returns = np.array([[0, 0], [0, 0], [5, 0]])
    frames = np.array([[1, 9], [3, 3], [0, 0]])
    assert choose(returns, tiebreak=frames) == (2, 0)                        # a real difference wins
    assert choose(returns[:2], tiebreak=frames[:2]) == (0, 1)                # best frame score, its sim
    assert choose(returns[:2], "mean", tiebreak=frames[:2]) == (0, 1)        # means 5 vs 3
    assert choose(returns[:2]) == (0, 0)


def test_grounding_a_prefix_scores_the_rest_of_the_trajectory_on_its_imagined_frames():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    stay = [Action.STAY] * 8
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * 5    # delivers at step 3
    imaginer = PlanBlindImaginer(EngineImaginer(layout, Stay()), source=1)   # all imagine the delivery
    history = encode_lossless(layout, state, 400)[:, 0]
    kw = dict(num_candidates=2, sims_per_candidate=1, plan_steps=4, reward_to_go=150.0,
              partner=PartnerCondition.unconditional(), score_grounded=True)
    args = (state, 0, history, FixedPlans([stay, deliver]), imaginer, PlaneReward(layout), InverseDynamics(layout))
    # Grounding 2 steps leaves the imagined delivery in the tail: both plans are credited with it.
    assert search(*args, **kw, grounded_steps=2).returns[:, 0].tolist() == [20.0, 20.0]
    # Grounding 3 covers it: only the plan that really delivers keeps it; k >= H is all grounded.
    for k in (3, 8, 100):
        assert search(*args, **kw, grounded_steps=k).returns[:, 0].tolist() == [0.0, 20.0]


def test_heuristic_and_random_proposers_make_valid_plans():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    history = encode_lossless(layout, state, 400)[:, 0]
    for proposer in (GoToOnionProposer(layout, horizon=16), RandomProposer(horizon=16)):
        plans = proposer.propose(history, 150.0, 4, seed=0)
        assert plans.shape == (4, 16) and plans.min() >= 0 and plans.max() < 6


def test_a_warm_plan_is_candidate_zero_and_wins_ties():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    h = 8
    stay, wander = [Action.STAY] * h, [Action.WEST] * h
    deliver = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * (h - 3)
    history = encode_lossless(layout, state, 400)[:, 0]
    args = (state, 0, history)
    kw = dict(imaginer=EngineImaginer(layout, Stay()), reward=PlaneReward(layout), inverse=InverseDynamics(layout),
              num_candidates=2, sims_per_candidate=1, plan_steps=2, reward_to_go=150.0,
              partner=PartnerCondition.unconditional())
    # the warm plan delivers, the proposer's do not: it is chosen, as row 0 of I + 1 plans
    found = search(*args, proposer=FixedPlans([stay, wander]), warm=np.array(deliver), **kw)
    assert found.plans.shape == (3, h) and found.best == (0, 0) and found.returns[0, 0] == 20.0
    # all tie at 0 (nothing delivers): the warm plan keeps the ego on its course
    tie = search(*args, proposer=FixedPlans([stay, deliver[::-1]]), warm=np.array(wander), **kw)
    assert tie.returns.max() == 0 and tie.best == (0, 0)
    np.testing.assert_array_equal(tie.actions, wander[:2])
    with pytest.raises(ValueError, match="warm plan of shape"):
        search(*args, proposer=FixedPlans([stay, wander]), warm=np.array(deliver[:4]), **kw)


def test_a_discount_prefers_the_plan_that_delivers_sooner():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    late = [Action.STAY] * 3 + [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * 2   # at step 6
    soon = [Action.SOUTH, Action.EAST, Action.INTERACT] + [Action.STAY] * 5                       # at step 3
    history = encode_lossless(layout, state, 400)[:, 0]
    kw = dict(num_candidates=2, sims_per_candidate=1, plan_steps=4, reward_to_go=150.0,
              partner=PartnerCondition.unconditional(), score_grounded=True)
    args = (state, 0, history, FixedPlans([late, soon]), EngineImaginer(layout, Stay()), PlaneReward(layout),
            InverseDynamics(layout))
    plain = search(*args, **kw)
    assert plain.returns[:, 0].tolist() == [20.0, 20.0] and plain.best == (0, 0)     # a tie: candidate 0
    discounted = search(*args, **kw, discount=0.9)
    # the delivery is the reward of transition k = 5 (late) and k = 2 (soon): 20 * 0.9 ** k
    np.testing.assert_allclose(discounted.returns[:, 0], [20 * 0.9 ** 5, 20 * 0.9 ** 2], rtol=1e-6)
    assert discounted.best == (1, 0)
    # the imagined tail of a grounded prefix is discounted from where it starts
    tail = search(*args, **kw, discount=0.9, grounded_steps=2)
    np.testing.assert_allclose(tail.returns[:, 0], discounted.returns[:, 0], rtol=1e-6)


def test_a_value_at_the_end_of_the_grounded_prefix_ranks_plans_that_deliver_nothing_yet():
    layout = load_layout("counter_circuit")
    state = _soup_at_window_state()
    stay = [Action.STAY] * 8
    step_south = [Action.SOUTH] + [Action.STAY] * 7                   # one step towards the window
    history = encode_lossless(layout, state, 400)[:, 0]
    seen = []

    def value(frames):                      # stand-in V: 1 where the ego stands on row 2
        seen.append(frames.shape)
        ego = frames[:, 0].reshape(len(frames), -1).argmax(axis=1)
        return (ego % layout.height == 2).astype(np.float32)

    kw = dict(num_candidates=2, sims_per_candidate=1, plan_steps=1, reward_to_go=150.0,
              partner=PartnerCondition.unconditional(), score_grounded=True)
    args = (state, 0, history, FixedPlans([stay, step_south]), EngineImaginer(layout, Stay()), PlaneReward(layout),
            InverseDynamics(layout))
    assert search(*args, **kw).best == (0, 0)                          # a tie at 0: candidate 0
    valued = search(*args, **kw, value=value, value_steps=2)
    assert valued.returns[:, 0].tolist() == [0.0, 1.0] and valued.best == (1, 0)
    assert seen == [(2, 20, layout.width, layout.height)]              # V of the 2nd real successors, batched
    with pytest.raises(ValueError, match="value function"):
        search(*args, **kw, value_steps=2)
