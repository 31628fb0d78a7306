"""Our engine against the reference package, step by step: states, rewards, events, encodings."""
from __future__ import annotations

import numpy as np
import pytest

from dizco_envs.overcooked import (
    EngineState, encode_lossless, from_state_dict, load_layout, step, to_state_dict,
)
from dizco_envs.overcooked.constants import EVENT_TYPES

from .reference_oracle import ReferenceKitchen, canonical
from .rollout_policies import goal_directed_actions

LAYOUTS = ["counter_circuit", "multi_strategy"]
HORIZON = 400


def _rollout_and_compare(layout_name: str, policy: str, seed: int, steps: int, check_lossless_every: int) -> dict:
    layout = load_layout(layout_name)
    ref = ReferenceKitchen(layout)
    rng = np.random.default_rng(seed)
    ours = EngineState.initial(layout)
    ref_state = ref.start_state()
    assert canonical(to_state_dict(layout, ours)) == canonical(ref_state.to_dict())
    counts = {"deliveries": 0, "pottings": 0, "collisions": 0}
    for t in range(steps):
        if policy == "random":
            joint = rng.integers(6, size=(1, 2))
        else:
            joint = goal_directed_actions(layout, ours, rng)
        before = ours.pos.copy()
        result = step(layout, ours, joint, track_events=True)
        ref_state, info = ref.step(ref_state, tuple(int(a) for a in joint[0]))
        ours_d, ref_d = canonical(to_state_dict(layout, ours)), canonical(ref_state.to_dict())
        assert ours_d == ref_d, f"{layout_name} {policy} seed {seed} step {t}: state differs after {joint[0]}"
        assert list(result.sparse[0]) == list(info["sparse_reward_by_agent"]), f"step {t}: sparse reward"
        assert list(result.shaped[0]) == list(info["shaped_reward_by_agent"]), f"step {t}: shaped reward"
        for k, name in enumerate(EVENT_TYPES):
            assert list(result.events[0, :, k]) == info["event_infos"][name], f"step {t}: event {name}"
        if t % check_lossless_every == 0:
            np.testing.assert_array_equal(encode_lossless(layout, ours, HORIZON)[0], ref.lossless(ref_state, HORIZON),
                                          err_msg=f"step {t}: lossless encoding")
        # Round trip through the dict format keeps the state exactly.
        assert from_state_dict(layout, ref_state.to_dict()).equal(ours)[0]
        counts["deliveries"] += int(info["event_infos"]["soup_delivery"][0] or info["event_infos"]["soup_delivery"][1])
        counts["pottings"] += int(result.shaped[0].sum() > 0)
        counts["collisions"] += int((joint[0] < 4).all() and (ours.pos == before).all())
    return counts


@pytest.mark.parametrize("layout_name", LAYOUTS)
@pytest.mark.parametrize("seed", [0, 1])
def test_random_rollouts_match_reference(layout_name, seed):
    _rollout_and_compare(layout_name, "random", seed, steps=400, check_lossless_every=7)


@pytest.mark.parametrize("layout_name", LAYOUTS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_goal_directed_rollouts_match_reference(layout_name, seed):
    counts = _rollout_and_compare(layout_name, "goal", seed, steps=400, check_lossless_every=5)
    # The rollouts must exercise the interesting rules, or the comparison proves little.
    assert counts["pottings"] > 10 and counts["deliveries"] >= 1, counts


@pytest.mark.parametrize("layout_name", LAYOUTS)
def test_random_states_match_reference(layout_name):
    """Arbitrary kitchens (items everywhere, pots in every phase), each stepped a few times."""
    from dizco_envs.overcooked.state_dict import from_state_dict as ours_from
    from overcooked.mdp.overcooked_mdp import OvercookedState

    from .random_states import random_state_dict

    layout = load_layout(layout_name)
    ref = ReferenceKitchen(layout)
    rng = np.random.default_rng(7)
    for k in range(300):
        d = random_state_dict(layout, rng, timestep=int(rng.integers(0, 390)))
        ours = ours_from(layout, d)
        ref_state = OvercookedState.from_dict(d)
        for t in range(4):
            # Interacting often is the point: most random states sit next to something.
            joint = rng.choice(6, size=(1, 2), p=[0.1, 0.1, 0.1, 0.1, 0.1, 0.5])
            result = step(layout, ours, joint, track_events=True)
            ref_state, info = ref.step(ref_state, tuple(int(a) for a in joint[0]))
            assert canonical(to_state_dict(layout, ours)) == canonical(ref_state.to_dict()), (k, t, d, joint)
            assert list(result.sparse[0]) == list(info["sparse_reward_by_agent"])
            assert list(result.shaped[0]) == list(info["shaped_reward_by_agent"])
            for e, name in enumerate(EVENT_TYPES):
                assert list(result.events[0, :, e]) == info["event_infos"][name], (k, t, name)
            np.testing.assert_array_equal(encode_lossless(layout, ours, HORIZON)[0], ref.lossless(ref_state, HORIZON))
