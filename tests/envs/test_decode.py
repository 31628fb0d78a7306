"""decode_lossless inverts encode_lossless (up to ingredient order and timestep), even through noise,
and flags planes that describe no kitchen."""
from __future__ import annotations

import numpy as np
import pytest

from dizco_envs.overcooked import EngineState, Obj, Terrain, encode_lossless, load_layout, step
from dizco_envs.overcooked.decode import DecodeError, decode_lossless, decode_lossless_checked
from dizco_envs.overcooked.lossless import CHANNELS

from .rollout_policies import goal_directed_actions

LAYOUTS = ["counter_circuit", "multi_strategy"]
HORIZON = 400
KITCHENS = 6
STEPS = 250
NOISE_STD = 0.05
CH = {name: i for i, name in enumerate(CHANNELS)}


def _rollout_states(layout_name: str) -> EngineState:
    """States visited by random and goal-directed players (every step of several kitchens)."""
    layout = load_layout(layout_name)
    rng = np.random.default_rng(7)
    states = []
    for policy in ("random", "goal"):
        s = EngineState.initial(layout, KITCHENS)
        for _ in range(STEPS):
            if policy == "random":
                actions = rng.integers(6, size=(KITCHENS, 2))
            else:
                actions = goal_directed_actions(layout, s, rng, noise=0.2)
            step(layout, s, actions)
            states.append(s.copy())
    return EngineState.stack(states)


@pytest.fixture(scope="module", params=LAYOUTS)
def rollout(request):
    layout = load_layout(request.param)
    states = _rollout_states(request.param)
    return layout, states, encode_lossless(layout, states, HORIZON)


def canonical(s: EngineState) -> EngineState:
    """Soup slots rewritten onions first (the planes do not keep the order), timestep 0."""
    s = s.copy()
    k = np.arange(3)
    for slots in (s.ings, s.held_ings):
        onions = (slots == Obj.ONION).sum(-1, keepdims=True)
        both = onions + (slots == Obj.TOMATO).sum(-1, keepdims=True)
        slots[:] = np.where(k < onions, Obj.ONION, np.where(k < both, Obj.TOMATO, Obj.NONE))
    s.timestep[:] = 0
    return s


def swap_players(s: EngineState) -> EngineState:
    s = s.copy()
    for name in ("pos", "facing", "held", "held_ings", "held_tick"):
        a = getattr(s, name)
        a[:] = a[:, ::-1].copy()
    return s


def test_rollouts_cover_interesting_states(rollout):
    layout, s, _ = rollout
    pots, counters = layout.pot_cells, layout.counter_cells
    assert (s.held == Obj.SOUP).any(), "no held soup"
    assert (s.obj[:, counters] != Obj.NONE).any(), "nothing on counters"
    assert (s.tick[:, pots] >= 0).any() and ((s.obj[:, pots] == Obj.SOUP) & (s.tick[:, pots] < 0)).any()


@pytest.mark.parametrize("ego", [0, 1])
def test_decode_inverts_encode(rollout, ego):
    layout, s, planes = rollout
    out = decode_lossless_checked(layout, planes[:, ego])
    assert out.valid.all(), [r for r in out.reasons if r][:3]
    want = canonical(s if ego == 0 else swap_players(s))
    same = canonical(out.state).equal(want)
    assert same.all(), f"{(~same).sum()} of {len(same)} states differ, first row {np.flatnonzero(~same)[0]}"


@pytest.mark.parametrize("ego", [0, 1])
def test_noisy_planes_decode_exactly(rollout, ego):
    layout, s, planes = rollout
    rng = np.random.default_rng(ego)
    noisy = planes[:, ego] + rng.normal(0.0, NOISE_STD, planes[:, ego].shape)
    out = decode_lossless_checked(layout, noisy)
    assert out.valid.all(), [r for r in out.reasons if r][:3]
    want = canonical(s if ego == 0 else swap_players(s))
    assert canonical(out.state).equal(want).all()


def test_timestep_and_urgency():
    layout = load_layout("counter_circuit")
    s = EngineState.initial(layout, 2)
    s.timestep[:] = [5, HORIZON - 10]
    out = decode_lossless_checked(layout, encode_lossless(layout, s, HORIZON)[:, 0], timestep=[5, 390])
    assert list(out.state.timestep) == [5, 390]
    assert list(out.urgent) == [False, True]
    assert list(decode_lossless(layout, encode_lossless(layout, s, HORIZON)[:, 0]).timestep) == [0, 0]


def _corrupt(layout, planes: np.ndarray, how: str) -> None:
    """Break one row of planes in a named way (in place)."""
    ego = planes[..., CH["player_i_loc"]].reshape(-1).argmax()
    ex, ey = divmod(int(ego), layout.height)
    partner = divmod(int(planes[..., CH["player_j_loc"]].reshape(-1).argmax()), layout.height)
    serve = layout.xy(np.flatnonzero(layout.terrain == Terrain.SERVING)[0])
    counter = layout.xy(layout.counter_cells[0])
    free_floor = next(layout.xy(c) for c in np.flatnonzero(layout.terrain == Terrain.FLOOR)
                      if c != ego and layout.xy(c) != partner)
    if how == "same_cell":
        planes[..., CH["player_j_loc"]] = 0
        planes[ex, ey, CH["player_j_loc"]] = 1
    elif how == "off_floor":
        planes[..., CH["player_i_loc"]] = 0
        planes[counter + (CH["player_i_loc"],)] = 1
    elif how == "too_many":
        planes[layout.xy(layout.pot_cells[0]) + (CH["onions_in_pot"],)] = 4
    elif how == "on_serving":
        planes[serve + (CH["onions"],)] = 1
    elif how == "on_floor":
        planes[free_floor + (CH["dishes"],)] = 1
    elif how == "no_ego":
        planes[..., CH["player_i_loc"]] = 0
    elif how == "map":
        planes[counter + (CH["counter_loc"],)] = 0
    elif how == "two_objects":
        planes[counter + (CH["onions"],)] = 1
        planes[counter + (CH["dishes"],)] = 1


@pytest.mark.parametrize("how, words", [
    ("same_cell", "both players"), ("off_floor", "off the floor"), ("too_many", "more than 3 ingredients"),
    ("on_serving", "off counters and pots"), ("on_floor", "on the floor with nobody"),
    ("no_ego", "ego location plane lights 0"), ("map", "map planes differ"), ("two_objects", "more than one object"),
])
def test_invalid_planes_are_flagged(how, words):
    layout = load_layout("counter_circuit")
    planes = encode_lossless(layout, EngineState.initial(layout, 3), HORIZON)[:, 0].copy()
    _corrupt(layout, planes[1], how)
    out = decode_lossless_checked(layout, planes)
    assert list(out.valid) == [True, False, True]
    assert words in out.reasons[1], out.reasons[1]
    assert out.reasons[0] == out.reasons[2] == ""
    with pytest.raises(DecodeError, match="row 1"):
        decode_lossless(layout, planes)


def test_wrong_shape_is_rejected():
    layout = load_layout("multi_strategy")
    with pytest.raises(ValueError, match="shape"):
        decode_lossless(layout, np.zeros((1, 8, 5, 26)))
