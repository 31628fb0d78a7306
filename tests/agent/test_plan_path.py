"""The dead-reckoned ego path against the engine, and the world model that takes it."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dizco_agent.config import WorldModelConfig
from dizco_agent.models.plan_path import ego_moves, plan_path_planes
from dizco_agent.models.world_model import NULL_ACTION, WorldModel
from dizco_envs.overcooked.constants import DIRECTION_DELTAS
from dizco_envs.overcooked.lossless import encode_lossless
from tests.agent.test_planning import LAYOUTS, rollout

H = 16


@pytest.mark.parametrize("layout", LAYOUTS)
def test_path_follows_the_engine_until_the_partner_is_in_the_way(layout):
    lay, states, actions, _ = rollout(layout, kitchens=8, steps=120, seed=3, noise=0.3)
    moves = ego_moves(lay)
    checked = blocked = 0
    for t in range(0, 120 - H, 13):
        for seat in range(2):
            state = torch.from_numpy(encode_lossless(lay, states[t], 400)[:, seat])
            plan = torch.from_numpy(actions[t:t + H, :, seat].T.astype(np.int64))
            path = plan_path_planes(state, plan, moves).numpy()                 # (B, H, W, Hg)
            assert (path.sum(axis=(2, 3)) == 1).all()
            for b in range(path.shape[0]):
                for k in range(H):
                    ego = lay.xy(states[t + k + 1].pos[b, seat])
                    cell = tuple(int(v) for v in np.argwhere(path[b, k])[0])
                    checked += 1
                    if cell != ego:
                        # Only the partner stops a legal move: it stood on, ended on or tried to
                        # enter that cell.
                        now = lay.xy(states[t + k].pos[b, 1 - seat])
                        a = int(actions[t + k, b, 1 - seat])
                        tried = tuple(np.add(now, DIRECTION_DELTAS[a])) if a < len(DIRECTION_DELTAS) else now
                        partner = {now, lay.xy(states[t + k + 1].pos[b, 1 - seat]), tried}
                        assert cell in partner
                        blocked += 1
                        break
    plans = 2 * 8 * len(range(0, 120 - H, 13))
    assert checked > 1000 and blocked < plans * 0.75      # most plans are checked through (or long)


def test_null_plan_gives_no_path_and_the_world_model_trains_with_it():
    cfg = replace(WorldModelConfig(), horizon=4, num_partners=3, hidden_channels=8, blocks=1, cond_dim=16,
                  path_planes=True)
    model = WorldModel(cfg)
    lay_planes = model.static_planes.expand(2, *model.static_planes.shape).clone()
    lay_planes[0, 1, 1, 0] = 1     # an ego on a floor cell of counter circuit
    lay_planes[1, 1, 1, 0] = 1
    plan = torch.tensor([[2, 2, 4, 1], [NULL_ACTION] * 4])
    cond = model.condition(lay_planes, plan, torch.tensor([0, 3]))
    assert cond["path"].shape == (2, 4, model.width, model.height)
    assert cond["path"][0].sum() == 4 and cond["path"][1].sum() == 0
    future = torch.zeros(2, 4, len(model.dynamic), model.width, model.height)
    batch = {"state": lay_planes, "future": future, "ego_actions": plan.clamp(max=5),
             "partner_id": torch.tensor([0, 1])}
    model.fit_normalizer([batch])
    loss = model.loss(batch)
    loss.backward()
    assert torch.isfinite(loss) and model.grid_net is not None
