"""Scripted partners: valid and reproducible actions, recognisably different styles, real scores."""
from __future__ import annotations

import numpy as np
import pytest

from baselines.evaluate import play_pair
from baselines.policy import Policy, PolicyBase
from baselines.scripted import SCRIPTED_STYLES, ScriptedPolicy, scripted_policy
from dizco_envs.overcooked.constants import EVENT_INDEX, NUM_ACTIONS, Action
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv

LAYOUTS = ["counter_circuit", "multi_strategy"]
HORIZON = 400
KITCHENS = 3


def _play(layout: str, style: str, partner: str = "onion_first", steps: int = HORIZON, seed: int = 0):
    """(actions (T, B, 2), events summed over time and kitchens (2, E), team score per kitchen)."""
    vec = OvercookedVectorEnv(KITCHENS, layout=layout, horizon=HORIZON, track_events=True, encode_obs=False)
    vec.reset(seed=seed)
    players = [scripted_policy(style, layout, seed), scripted_policy(partner, layout, seed + 1)]
    actions, events, score = [], np.zeros((2, len(EVENT_INDEX))), np.zeros(KITCHENS)
    for _ in range(steps):
        obs = encode(vec.layout, vec.state, ObsType.LOSSLESS, HORIZON)
        joint = np.stack([p.act_batch(obs[:, seat]) for seat, p in enumerate(players)], axis=1)
        _, rewards, _, _, info = vec.step(joint)
        actions.append(joint)
        events += info["events"].sum(axis=0)
        score += rewards
    return np.array(actions), events, score


@pytest.fixture(scope="module")
def plays():
    """One 400-step game of every style (seat 0) with onion_first, on both layouts."""
    return {(layout, style): _play(layout, style) for layout in LAYOUTS for style in SCRIPTED_STYLES}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_every_style_acts_validly(plays, layout):
    for style in SCRIPTED_STYLES:
        actions, _, _ = plays[layout, style]
        assert actions.dtype == np.int64 and actions.min() >= 0 and actions.max() < NUM_ACTIONS, style
        policy = scripted_policy(style, layout)
        assert isinstance(policy, Policy) and policy.obs_type is ObsType.LOSSLESS
        assert policy.name == f"scripted_{style}"
        obs = encode(policy.layout, OvercookedVectorEnv(1, layout=layout).state, ObsType.LOSSLESS, HORIZON)[0, 0]
        assert policy.obs_shape == obs.shape and 0 <= policy.act(obs) < NUM_ACTIONS


@pytest.mark.parametrize("style", ["noisy", "lazy", "counter_passer"])
def test_deterministic_given_the_seed(style):
    first, _, _ = _play("counter_circuit", style, steps=120, seed=3)
    again, _, _ = _play("counter_circuit", style, steps=120, seed=3)
    other, _, _ = _play("counter_circuit", style, steps=120, seed=4)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_seed_method_restarts_the_random_stream():
    layout = "multi_strategy"
    policy = scripted_policy("noisy", layout)
    obs = encode(policy.layout, OvercookedVectorEnv(4, layout=layout).state, ObsType.LOSSLESS, HORIZON)[:, 0]
    runs = []
    for _ in range(2):
        policy.seed(11)
        policy.reset()
        runs.append([policy.act_batch(obs) for _ in range(20)])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_unknown_style_names_the_valid_ones():
    with pytest.raises(ValueError, match="valid styles: .*onion_first.*counter_passer"):
        scripted_policy("chef_boyardee", "counter_circuit")
    assert isinstance(scripted_policy("lazy", "counter_circuit", seed=2), ScriptedPolicy)


def test_styles_play_differently(plays):
    """Different action histories on multi_strategy, and each style's signature behaviour."""
    layout = "multi_strategy"
    ego = {style: plays[layout, style] for style in SCRIPTED_STYLES}
    hist = {s: np.bincount(a[:, :, 0].ravel(), minlength=NUM_ACTIONS) for s, (a, _, _) in ego.items()}
    # A yielding variant only differs from its base where a partner gets stuck beside it, which
    # onion_first does not on this layout (its own test sets that up).
    names = [s for s in SCRIPTED_STYLES if not SCRIPTED_STYLES[s].yields]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not np.array_equal(hist[a], hist[b]), (a, b)

    def ev(style, name):
        return ego[style][1][0, EVENT_INDEX[name]]

    stay = {s: h[Action.STAY] / h.sum() for s, h in hist.items()}
    assert stay["lazy"] > 0.4 and stay["lazy"] > 2 * stay["onion_first"]
    assert ev("tomato_first", "potting_tomato") > ev("tomato_first", "potting_onion")
    assert ev("onion_first", "potting_onion") > 0 and ev("onion_first", "potting_tomato") == 0
    assert ev("dish_runner", "dish_pickup") > 1.5 * ev("onion_first", "dish_pickup")
    passed = ev("counter_passer", "onion_drop") + ev("counter_passer", "dish_drop")
    assert passed > 5 * KITCHENS and ev("onion_first", "onion_drop") <= KITCHENS
    noisy_random = hist["noisy"][Action.INTERACT] / hist["noisy"].sum()
    assert noisy_random > hist["onion_first"][Action.INTERACT] / hist["onion_first"].sum()


@pytest.mark.parametrize("layout", LAYOUTS)
def test_onion_first_self_play_delivers(layout):
    result = play_pair(layout, scripted_policy("onion_first", layout), scripted_policy("onion_first", layout),
                       episodes=2, seed=0, horizon=HORIZON)
    assert min(result.returns) > 0, result


@pytest.mark.parametrize("layout", LAYOUTS)
def test_competent_styles_score_with_onion_first(plays, layout):
    for style in ("onion_first", "tomato_first", "dish_runner", "counter_passer"):
        _, _, score = plays[layout, style]
        assert score.mean() >= 60, (style, score)


class _StandStill(PolicyBase):
    name = "stand_still"

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        return np.full(len(observations), Action.STAY, np.int64)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_cooks_alone_round_a_partner_that_never_moves(layout):
    """The still partner stands on the only cell of a dispenser: the cook must use another one."""
    result = play_pair(layout, _StandStill(), scripted_policy("onion_first", layout), episodes=1, horizon=HORIZON)
    assert result.returns[0] >= 40, result


def test_overridden_moves_are_not_taken_for_collisions():
    """A DAgger expert plans a kitchen another controller plays: told that its move was replaced
    by STAY, it plans the same move again instead of stepping aside as after a collision."""
    layout = "counter_circuit"
    vec = OvercookedVectorEnv(16, layout=layout)
    vec.reset(seed=0)
    lay = vec.layout
    warm = scripted_policy("noisy", layout)
    for _ in range(6):                      # scattered kitchens a few steps in
        a = warm.act_batch(encode(lay, vec.state, ObsType.LOSSLESS, HORIZON)[:, 0])
        vec.step(np.stack([a, np.full(16, int(Action.STAY))], axis=1))
    obs = encode(lay, vec.state, ObsType.LOSSLESS, HORIZON)[:, 0]
    cells = vec.state.pos[:, 0]

    def moves(actions: np.ndarray) -> np.ndarray:
        return (actions < int(Action.STAY)) & (lay.move_table[cells, np.minimum(actions, 3)] != cells)

    policy = scripted_policy("onion_first", layout)
    first = policy.act_batch(obs)
    moved = moves(first)
    assert moved.sum() >= 3
    policy.overridden(np.full(16, int(Action.STAY)), np.arange(16))
    np.testing.assert_array_equal(policy.act_batch(obs)[moved], first[moved])   # same state, same plan
    aside = []
    for seed in range(4):                   # without the override the still ego looks collided
        other = scripted_policy("onion_first", layout)
        other.seed(seed)
        start = other.act_batch(obs)
        aside.append((other.act_batch(obs) != start)[moved].any())
    assert all(aside)


@pytest.mark.parametrize("style", ["onion_first", "counter_passer"])
def test_steady_styles_wait_a_fixed_time_for_a_blocking_partner(style, monkeypatch):
    """A steady style is its plain style but for the wait when blocked: STEADY_WAIT steps, never a
    random draw (the plain one draws every wait from its random stream)."""
    from baselines import scripted
    steady = SCRIPTED_STYLES[f"{style}_steady"]
    assert steady.steady and not SCRIPTED_STYLES[style].steady
    assert steady.passes_items == SCRIPTED_STYLES[style].passes_items
    assert steady.priorities == SCRIPTED_STYLES[style].priorities
    waits: dict[str, list[int]] = {}
    blocked = scripted.ScriptedPolicy._blocked

    def spy(self, s, b, target):
        action = blocked(self, s, b, target)
        if self._memory.blocked_steps[b] == 1:      # a wait has just started: its length is set
            waits.setdefault(self.style.name, []).append(int(self._memory.patience[b]))
        return action
    monkeypatch.setattr(scripted.ScriptedPolicy, "_blocked", spy)
    for name in (style, f"{style}_steady"):
        _play("counter_circuit", name, partner="dish_runner", seed=1)
    assert waits[f"{style}_steady"] and set(waits[f"{style}_steady"]) == {scripted.STEADY_WAIT}
    assert len(set(waits[style])) > 1     # the plain style's waits vary


def test_yielding_style_steps_out_of_a_stuck_partners_way():
    """Counter circuit's right corridor: the ego holds a soup on (6, 1), the partner stands on the
    serving window's only access cell (6, 2) and keeps walking north into the ego. Unless its random
    step aside happens to free the corridor, the plain counter passer then waits for the window for
    good (STAY); the yielding one steps aside (west, the only free move) and lets the partner through."""
    from baselines import scripted
    style = SCRIPTED_STYLES["counter_passer_yielding"]
    assert style.yields and not SCRIPTED_STYLES["counter_passer"].yields
    assert style.passes_items and style.priorities == SCRIPTED_STYLES["counter_passer"].priorities
    through: dict[str, list[bool]] = {}
    for name in ("counter_passer", "counter_passer_yielding"):
        for seed in range(4):
            vec = OvercookedVectorEnv(1, layout="counter_circuit", horizon=HORIZON, encode_obs=False)
            vec.reset(seed=seed)
            lay, s = vec.layout, vec.state
            s.pos[0] = [lay.cell(6, 1), lay.cell(6, 2)]
            s.held[0] = [scripted.Obj.SOUP, scripted.Obj.ONION]
            s.held_ings[0, 0, :] = scripted.Obj.ONION
            ego = scripted_policy(name, "counter_circuit", seed)
            moves = []
            for _ in range(3 * scripted.PARKED_STEPS):
                obs = encode(lay, vec.state, ObsType.LOSSLESS, HORIZON)[:, 0]
                moves.append(int(ego.act_batch(obs)[0]))
                vec.step(np.array([[moves[-1], int(Action.NORTH)]]))
            through.setdefault(name, []).append(int(vec.state.pos[0, 1]) != lay.cell(6, 2))
            if not through[name][-1]:
                assert moves[-scripted.PARKED_STEPS:] == [int(Action.STAY)] * scripted.PARKED_STEPS
    assert all(through["counter_passer_yielding"])
    assert not all(through["counter_passer"])
