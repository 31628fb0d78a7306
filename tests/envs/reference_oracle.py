"""The reference dynamics (PyPI ``overcooked`` 0.2.1, old_dynamics=True) wrapped for differential tests."""
from __future__ import annotations

import numpy as np
import pytest

from dizco_envs.overcooked import Layout

overcooked = pytest.importorskip("overcooked", reason="the reference oracle is a dev dependency")
from overcooked.mdp.actions import Action as RefAction  # noqa: E402
from overcooked.mdp.overcooked_mdp import OvercookedGridworld, OvercookedState  # noqa: E402


class ReferenceKitchen:
    """One reference MDP for a layout; steps reference states by our action ids."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self.mdp = OvercookedGridworld.from_grid(
            list(layout.grid),
            base_layout_params={
                "old_dynamics": True,
                "start_all_orders": [{"ingredients": ["onion"] * no + ["tomato"] * nt} for no, nt in layout.orders],
                "layout_name": layout.name,
            },
        )

    def start_state(self) -> OvercookedState:
        return self.mdp.get_standard_start_state()

    def step(self, state: OvercookedState, joint: tuple[int, int]):
        # Recipe is configured globally by the reference; reconfigure in case another layout ran.
        self.mdp._configure_recipes(self.mdp.start_all_orders, 3)
        ref_joint = tuple(RefAction.INDEX_TO_ACTION[a] for a in joint)
        return self.mdp.get_state_transition(state, ref_joint)

    def lossless(self, state: OvercookedState, horizon: int) -> np.ndarray:
        return np.stack(self.mdp.lossless_state_encoding(state, horizon=horizon))


def canonical(d: dict) -> dict:
    """A state dict with tuples turned into lists, for comparing ours with the reference's."""
    def conv(v):
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.integer):
            return int(v)
        return v
    out = conv(d)
    out["objects"] = sorted(out["objects"], key=lambda o: (o["position"][1], o["position"][0]))
    return out
