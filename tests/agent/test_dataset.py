"""The DiZCo dataset: generation (sharded, resumable, proxy-free) and the training windows."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dizco_agent.config import DataConfig
from dizco_agent.dataset import (
    PAD_ACTION, dynamic_planes, full_planes, generate, main, rollout_partner,
)
from dizco_agent.windows import WindowDataset
from dizco_envs.overcooked import encode_lossless, load_layout, step
from dizco_envs.overcooked.decode import decode_lossless

LAYOUT = "counter_circuit"
PARTNERS = ["scripted_lazy", "sp_s0_init", "bc_train"]   # scripted, PPO (lossless) and BC (featurized)
CFG = DataConfig(layout=LAYOUT, expert="scripted_onion_first", episodes_per_partner=4, episodes_per_shard=3,
                 horizon=60, seed=0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    import torch
    threads = torch.get_num_threads()
    torch.set_num_threads(1)    # tiny MLPs: extra threads only contend with other processes
    try:
        folder = tmp_path_factory.mktemp("data")
        summary = generate(CFG, out=folder, partners=PARTNERS, progress=False)
    finally:
        torch.set_num_threads(threads)
    return folder, summary


def test_shards_summary_and_resume(data):
    folder, summary = data
    names = sorted(p.name for p in folder.glob("*.npz"))
    assert names == [f"p{i:03d}_s{k:03d}.npz" for i in range(3) for k in range(2)]
    assert not list(folder.glob("*.tmp"))
    assert summary["episodes"] == 12 and summary["steps"] == 12 * 60
    assert [p["partner"] for p in summary["partners"]] == PARTNERS
    assert all(p["episodes"] == 4 for p in summary["partners"])
    assert json.loads((folder / "summary.json").read_text())["episodes"] == 12
    # Resume: nothing left to do; a lost shard is rebuilt bit-identically (seeded per partner).
    before = dict(np.load(folder / "p001_s001.npz"))
    (folder / "p001_s001.npz").unlink()
    again = generate(CFG, out=folder, partners=PARTNERS, progress=False)
    assert again["generated_steps"] == 4 * 60
    after = dict(np.load(folder / "p001_s001.npz"))
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k], err_msg=k)
    assert generate(CFG, out=folder, partners=PARTNERS, progress=False)["generated_steps"] == 0
    with pytest.raises(ValueError, match="another config"):
        generate(DataConfig(**{**CFG.__dict__, "horizon": 50}), out=folder, partners=PARTNERS, progress=False)


def test_the_human_proxy_never_enters(tmp_path):
    with pytest.raises(AssertionError, match="held-out"):
        generate(CFG, out=tmp_path, partners=["scripted_lazy", "human_proxy"], progress=False)
    with pytest.raises(AssertionError, match="held-out"):
        rollout_partner(DataConfig(**{**CFG.__dict__, "expert": "human_proxy"}), "scripted_lazy", 0)


def test_recorded_transitions_follow_the_engine(data):
    """Decode each recorded ego view, replay (ego, partner) in the engine: the next frame and reward match."""
    folder, _ = data
    lay = load_layout(LAYOUT)
    for path in sorted(folder.glob("*.npz")):
        z = np.load(path)
        assert z["planes"].dtype == np.uint8 and z["planes"].shape[1:] == (61, 20, lay.width, lay.height)
        assert list(z["ego_seat"]) == [int(e) % 2 for e in z["episode"]]
        np.testing.assert_array_equal(z["timestep"][0], np.arange(61))
        e, t = np.meshgrid(np.arange(len(z["episode"])), np.arange(60), indexing="ij")
        e, t = e.ravel(), t.ravel()
        s = decode_lossless(lay, full_planes(lay, z["planes"][e, t]), timestep=t)
        result = step(lay, s, np.stack([z["ego_action"][e, t], z["partner_action"][e, t]], axis=1))
        np.testing.assert_array_equal(dynamic_planes(encode_lossless(lay, s, CFG.horizon)[:, 0]),
                                      z["planes"][e, t + 1], err_msg=path.name)
        np.testing.assert_array_equal(result.team_reward, z["reward"][e, t])


def test_plane_formats_round_trip():
    lay = load_layout("multi_strategy")
    from dizco_envs.overcooked import EngineState
    full = encode_lossless(lay, EngineState.initial(lay, 2), 400)[:, 1]
    dyn = dynamic_planes(full)
    assert dyn.shape == (2, 20, lay.width, lay.height)
    np.testing.assert_array_equal(full_planes(lay, dyn), full)


def test_windows(data):
    folder, _ = data
    ds = WindowDataset(folder, horizon=8, history=3)
    raw = [np.load(p) for p in sorted(folder.glob("*.npz"))]
    planes = np.concatenate([z["planes"] for z in raw])
    reward = np.concatenate([z["reward"] for z in raw])
    actions = np.concatenate([z["ego_action"] for z in raw])
    assert len(ds) == 12 * 60 and ds.num_episodes == 12
    lay = ds.layout
    item = ds[0]
    assert item["state"].shape == (lay.width, lay.height, 26) and item["state"].dtype == np.float32
    assert item["history"].shape == (4, lay.width, lay.height, 26)
    assert item["future"].shape == (8, 20, lay.width, lay.height) and item["ego_actions"].shape == (8,)
    assert isinstance(item["partner_id"], int) and isinstance(item["rtg"], float)
    for h in item["history"]:                       # episode start: the first state repeats
        np.testing.assert_array_equal(h, item["state"])
    i = 60 * 5 + 20                                 # episode 5, t = 20
    item = ds[i]
    np.testing.assert_array_equal(item["future"], planes[5, 21:29])
    np.testing.assert_array_equal(dynamic_planes(item["history"]), planes[5, 17:21])
    np.testing.assert_array_equal(item["ego_actions"], actions[5, 20:28])
    assert item["rtg"] == reward[5, 20:].sum() and item["mask"].all()
    assert item["partner_id"] == 1
    end = ds[60 * 5 + 57]                           # 3 steps left: the final state repeats
    assert end["mask"].tolist() == [True] * 3 + [False] * 5
    np.testing.assert_array_equal(end["future"][3:], np.repeat(planes[5, 60:61], 5, axis=0))
    assert (end["ego_actions"][3:] == PAD_ACTION).all() and (end["rewards"][3:] == 0).all()
    batch = ds.batch(np.array([0, i, 60 * 5 + 57]))
    np.testing.assert_array_equal(batch["future"][1], item["future"])
    assert len(WindowDataset(folder, horizon=8, history=3, pad_end=False)) == 12 * 53


def test_split_by_episode(data):
    folder, _ = data
    ds = WindowDataset(folder, horizon=4, history=1)
    train, held = ds.split(0.25, seed=3)
    assert len(train) + len(held) == len(ds)
    assert held.num_episodes == 3 and sorted(np.unique(held.partner_ids)) == [0, 1, 2]
    assert sorted(np.unique(train.partner_ids)) == [0, 1, 2]
    again, _ = ds.split(0.25, seed=3)
    np.testing.assert_array_equal(again.batch(np.arange(50))["future"], train.batch(np.arange(50))["future"])


def test_cli_prints_the_summary(tmp_path, capsys):
    import torch
    threads = torch.get_num_threads()   # main sets the process's torch threads; put them back
    try:
        rc = main(["--layout", "multi_strategy", "--expert", "scripted_onion_first", "--partners", "scripted_noisy",
                   "--episodes-per-partner", "2", "--episodes-per-shard", "2", "--horizon", "20",
                   "--out", str(tmp_path), "--no-progress"])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0
    out = capsys.readouterr().out
    assert "scripted_noisy" in out and "2 episodes" in out


def test_concat_joins_episodes_and_refuses_other_window_shapes(data):
    folder, _ = data
    ds = WindowDataset(folder, horizon=4, history=1)
    train, held = ds.split(0.25, seed=3)
    both = WindowDataset.concat([train, held])
    assert both.num_episodes == ds.num_episodes and len(both) == len(ds)
    np.testing.assert_array_equal(both.batch(np.arange(len(train)))["future"],
                                  train.batch(np.arange(len(train)))["future"])
    with pytest.raises(ValueError, match="differ in layout, episode length or window shape"):
        WindowDataset.concat([train, WindowDataset(folder, horizon=5, history=1)])


def test_ego_epsilon_plays_random_steps_and_keeps_the_experts_labels(tmp_path):
    cfg = DataConfig(**{**CFG.__dict__, "ego_epsilon": 0.5, "episodes_per_partner": 2, "episodes_per_shard": 2})
    generate(cfg, out=tmp_path, partners=["scripted_lazy"], progress=False)
    z = np.load(tmp_path / "p000_s000.npz")
    played, label, expert = z["ego_action"], z["ego_label"], z["ego_expert"]
    assert label.shape == played.shape and (label < 6).all()          # the expert labelled every step
    np.testing.assert_array_equal(played[expert], label[expert])       # its own steps are its choice
    assert 0.35 < (~expert).mean() < 0.65                              # about half were random
    assert (played[~expert] != label[~expert]).mean() > 0.6            # and mostly another action
    # The world model sees what was played, the proposer (expert_labels) what the expert chose.
    w = WindowDataset(tmp_path, horizon=8, history=0)
    wl = WindowDataset(tmp_path, horizon=8, history=0, expert_labels=True)
    assert len(w) == len(wl) > 0
    np.testing.assert_array_equal(w[0]["ego_actions"], played[0, :8])
    np.testing.assert_array_equal(wl[0]["ego_actions"], label[0, :8])
    # Plain data keeps its format: no label arrays.
    generate(CFG, out=tmp_path / "plain", partners=["scripted_lazy"], progress=False)
    assert "ego_label" not in np.load(tmp_path / "plain" / "p000_s000.npz").files
    with pytest.raises(ValueError, match="ego_epsilon"):
        DataConfig(ego_epsilon=1.5)


def test_a_folder_written_before_a_new_config_field_still_resumes(tmp_path):
    generate(CFG, out=tmp_path, partners=["scripted_lazy"], progress=False)
    doc = json.loads((tmp_path / "config.json").read_text())
    del doc["config"]["ego_epsilon"]                                    # as written by an older version
    (tmp_path / "config.json").write_text(json.dumps(doc))
    assert generate(CFG, out=tmp_path, partners=["scripted_lazy"], progress=False)["generated_steps"] == 0
