"""LockBreaker: a lock is both players still side by side for K ticks; the break is the free
move that ends farthest from the partner; and DizcoPolicy plays it instead of its plan."""
from __future__ import annotations

import pytest

from dizco_agent.config import PlannerConfig
from dizco_agent.lock_breaker import LockBreaker
from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.layouts import layout_from_grid, load_layout
from dizco_envs.overcooked.lossless import encode_lossless
from dizco_envs.overcooked.state import EngineState

from .test_policy import _tiny_agent


def _state(layout, ego, partner):
    s = EngineState.initial(layout)
    s.pos[0] = [layout.cell(*ego), layout.cell(*partner)]
    return s


def test_a_lock_of_k_ticks_is_broken_by_the_move_farthest_from_the_partner():
    # Multi-strategy's left corridor: the ego on (1, 1), the partner on (1, 2) below it. Of the
    # ego's moves only east ((2, 1), two steps from the partner) is free: north and west are walls.
    lay = load_layout("multi_strategy")
    breaker = LockBreaker(lay, steps=3)
    s = _state(lay, (1, 1), (1, 2))
    assert [breaker.observe(s) for _ in range(3)] == [None, None, None]   # still for 0, 1, 2 ticks
    assert breaker.observe(s) == int(Action.EAST)
    assert breaker.breaks == 1
    assert breaker.observe(s) is None          # the count starts again after a break


def test_no_break_apart_or_while_either_player_moves():
    lay = load_layout("multi_strategy")
    breaker = LockBreaker(lay, steps=2)
    apart = _state(lay, (1, 1), (4, 3))
    assert all(breaker.observe(apart) is None for _ in range(10))
    side_by_side, partner_moved = _state(lay, (1, 1), (1, 2)), _state(lay, (1, 1), (1, 3))
    for _ in range(5):             # the partner comes and goes: never two still ticks side by side
        assert breaker.observe(side_by_side) is None
        assert breaker.observe(partner_moved) is None
    assert breaker.breaks == 0
    busy = _state(lay, (1, 1), (1, 2))
    for k in range(6):             # the partner stays put but picks up and puts down: busy, not locked
        busy.held[0, 1] = k % 2
        assert breaker.observe(busy) is None
    assert breaker.breaks == 0


def test_a_partner_turning_on_its_cell_is_still_locked():
    # The bc_train partner in multi-strategy's 75-step lock kept its cell and turned by turns:
    # facing does not count, so the lock is seen and broken.
    lay = load_layout("multi_strategy")
    breaker = LockBreaker(lay, steps=3)
    s = _state(lay, (1, 1), (1, 2))
    actions = []
    for k in range(4):
        s.facing[0, 1] = k % 4
        actions.append(breaker.observe(s))
    assert actions == [None, None, None, int(Action.EAST)]


def test_a_dead_end_with_the_partner_at_its_mouth_has_nothing_to_yield_to():
    lay = layout_from_grid("dead_end", ["XXXXX", "XX XX", "D 2 S", "X1  X", "XXPOX"], [["onion"] * 3])
    breaker = LockBreaker(lay, steps=1)
    s = _state(lay, (2, 1), (2, 2))           # (2, 1) is open only to the south, where the partner is
    assert [breaker.observe(s) for _ in range(4)] == [None] * 4
    assert breaker.breaks == 0


def test_ties_are_drawn_from_the_seed():
    # The ego in an open floor with the partner north of it: south, east and west all end two
    # steps from the partner. The seed picks among them, and only among them.
    lay = layout_from_grid("open", ["XXXPXXX", "X  2  X", "D     S", "X  1  X", "XXXOXXX"], [["onion"] * 3])
    s = _state(lay, (2, 2), (2, 1))
    breaks = []
    for k in range(12):
        b = LockBreaker(lay, steps=1, seed=k)
        assert b.observe(s) is None           # the first tick is never a lock
        breaks.append(b.observe(s))
    assert set(breaks) == {int(Action.SOUTH), int(Action.EAST), int(Action.WEST)}
    again = LockBreaker(lay, steps=1, seed=3)
    again.observe(s)
    assert again.observe(s) == breaks[3]      # the same seed, the same choice


def test_a_hold_keeps_the_ego_aside_until_the_partner_moves():
    lay = load_layout("multi_strategy")
    breaker = LockBreaker(lay, steps=1, hold=3)
    locked = _state(lay, (1, 1), (1, 2))
    assert breaker.observe(locked) is None and breaker.observe(locked) == int(Action.EAST)
    aside = _state(lay, (2, 1), (1, 2))                       # the ego stepped east, the partner stayed
    assert [breaker.observe(aside) for _ in range(3)] == [int(Action.STAY)] * 3
    assert breaker.observe(aside) is None                     # the hold is over: the plans again
    # The partner moving on ends the hold at once.
    breaker = LockBreaker(lay, steps=1, hold=3)
    breaker.observe(locked), breaker.observe(locked)
    assert breaker.observe(_state(lay, (2, 1), (1, 1))) is None
    assert LockBreaker(lay, steps=1).hold == 0                # no hold unless asked


def test_bad_steps_are_refused():
    with pytest.raises(ValueError, match="at least 1 tick"):
        LockBreaker(load_layout("multi_strategy"), steps=0)
    with pytest.raises(ValueError, match="unlock_steps"):
        PlannerConfig(unlock_steps=0)
    with pytest.raises(ValueError, match="hold"):
        LockBreaker(load_layout("multi_strategy"), steps=1, hold=-1)
    with pytest.raises(ValueError, match="unlock_hold"):
        PlannerConfig(unlock_steps=6, unlock_hold=-1)


@pytest.mark.parametrize("unlock_steps", [None, 3])
def test_the_policy_plays_the_break_instead_of_its_plan(unlock_steps):
    agent = _tiny_agent("multi_strategy", unlock_steps=unlock_steps, plan_steps=1)
    lay = agent.layout
    obs = encode_lossless(lay, _state(lay, (1, 1), (1, 2)), agent.horizon)[0, 0]
    agent.reset()
    actions = [agent.act(obs) for _ in range(4)]       # the same state four ticks running: a lock
    planned = agent.last_search.actions[0]
    if unlock_steps is None:
        assert agent.lock_breaker is None and actions[3] == planned
    else:
        assert actions[3] == int(Action.EAST) and agent.lock_breaker.breaks == 1
