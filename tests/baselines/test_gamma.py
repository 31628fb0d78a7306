"""GAMMA baseline: chunk data, the VAE, the sampled partner, checkpoints, and the human test split rule."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines import gamma, gamma_data as gd, gamma_policy
from baselines.neural import CheckpointError
from dizco_envs.sb3_vec import PartnerVecEnv

torch.set_num_threads(1)
CC_SHAPE = (8, 5, 26)   # counter_circuit lossless planes
TINY = dict(latent_dim=2, hidden=16, enc_hidden=8)


@pytest.fixture
def tmp_dirs(tmp_path, monkeypatch):
    monkeypatch.setattr(gamma, "CHECKPOINTS", tmp_path / "checkpoints")
    monkeypatch.chdir(tmp_path)   # runs/ is relative to the working directory
    return tmp_path


def _synthetic(n: int = 32, length: int = 20, shape=CC_SHAPE, names=("a", "b"), layout="counter_circuit",
               seed: int = 0) -> gd.Chunks:
    """Two kinds of player: 'a' acts by the ego x-position, 'b' always interacts; z must tell them apart."""
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, length, *shape), np.uint8)
    x = rng.integers(shape[0], size=(n, length))
    y = rng.integers(shape[1], size=(n, length))
    obs[np.arange(n)[:, None], np.arange(length)[None], x, y, 0] = 1
    source = (np.arange(n) % len(names)).astype(np.int16)
    actions = np.where(source[:, None] == 0, x % 4, 5).astype(np.int8)
    return gd.Chunks(obs, actions, source, source.copy(), tuple(names), {"kind": "population", "layout": layout})


def test_collected_chunks_have_the_documented_shapes():
    cfg = gd.DataConfig(names=("scripted_onion_first", "bc_train"), episodes_per_pair=2, cross_partners=1,
                        horizon=100, chunk_len=50)
    chunks = gd.collect_population(cfg, progress=False)
    pairs = chunks.meta["pairs"]
    assert len(pairs) == 4 and ["bc_train", "bc_train"] in pairs and len(chunks) == 4 * 2 * 2 * 2
    assert chunks.obs.shape == (32, 50, *CC_SHAPE) and chunks.obs.dtype == np.uint8
    assert chunks.actions.shape == (32, 50) and ((chunks.actions >= 0) & (chunks.actions < 6)).all()
    assert chunks.obs[..., 0].reshape(32 * 50, -1).sum(1).tolist() == [1] * 1600   # one ego per view
    assert set(chunks.summary()["chunks_per_source"]) == {"scripted_onion_first", "bc_train"}
    with pytest.raises(ValueError, match="held-out partners"):
        gd.collect_population(gd.DataConfig(names=("bc_train", "human_proxy")), progress=False)
    assert "human_proxy" not in gd.population_names("counter_circuit")
    o, a = gd.cut(np.zeros((130, 2)), np.zeros(130), 50)
    assert o.shape == (2, 50, 2) and a.shape == (2, 50)   # the short tail is dropped


def test_human_chunks_come_from_the_train_split_only(tmp_dirs, monkeypatch):
    with pytest.raises(ValueError, match="held-out human proxy"):
        gd.human_chunks("counter_circuit", split="test")
    splits = []
    real = gd.load_games
    monkeypatch.setattr(gd, "load_games", lambda layout, split: splits.append(split) or real(layout, split))
    gd.build_data(gd.DataConfig(names=("scripted_lazy",), episodes_per_pair=2, cross_partners=0, horizon=100))
    assert splits == ["train"]
    hum = gd.load_chunks(gd.data_dir("counter_circuit") / gd.HUMAN_FILE, "counter_circuit")
    games = real("counter_circuit", "train")
    assert hum.meta["split"] == "train" and len(hum) == sum(2 * (g.num_steps // 100) for g in games)
    assert hum.obs.shape[1:] == (100, *CC_SHAPE)
    # A chunk file that claims the test split is refused on load.
    bad = gd.Chunks(hum.obs[:2], hum.actions[:2], hum.source[:2], hum.partner[:2], hum.names,
                    hum.meta | {"split": "test"})
    with pytest.raises(ValueError, match="held-out human proxy"):
        gd.load_chunks(gd.save_chunks(bad, tmp_dirs / "bad.npz"))
    pop = gd.load_chunks(gd.data_dir("counter_circuit") / gd.POPULATION_FILE, "counter_circuit")
    assert len(pop) == 4 and pop.names == ("scripted_lazy",)
    with pytest.raises(ValueError, match="not 'multi_strategy'"):
        gd.load_chunks(gd.data_dir("counter_circuit") / gd.POPULATION_FILE, "multi_strategy")


def test_encode_decode_shapes():
    model = gamma.GammaVAE(CC_SHAPE, latent_dim=8, hidden=32, enc_hidden=16)
    data = _synthetic(n=3, length=7)
    obs, act = gamma._tensors(data, np.arange(3))
    mu, logvar = model.encode(obs, act)
    assert mu.shape == logvar.shape == (3, 8)
    assert model.logits(obs[:, 0], mu).shape == (3, 6)
    loss, ce, kl = gamma.vae_loss(model, obs, act, beta=0.05)
    assert loss.shape == () and kl.item() >= 0 and ce.item() > 0


def test_vae_loss_decreases_on_a_tiny_dataset():
    torch.manual_seed(0)
    data = _synthetic(n=32, length=20)
    model = gamma.GammaVAE(CC_SHAPE, latent_dim=2, hidden=32, enc_hidden=16)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    obs, act = gamma._tensors(data, np.arange(len(data)))
    before = gamma.evaluate(model, data)
    for _ in range(100):
        loss, _, _ = gamma.vae_loss(model, obs, act, beta=0.01)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = gamma.evaluate(model, data)
    assert after["ce_posterior"] < 0.5 * before["ce_posterior"], (before, after)
    # The two kinds of player are told apart only through z: the posterior beats a prior draw.
    assert after["ce_posterior"] < 0.5 * after["ce_prior"], after
    # ... yet a prior draw decodes a confident player (one kind or the other), not a uniform policy.
    assert before["entropy_prior"] > 0.9 * np.log(6) and after["entropy_prior"] < 0.5 * np.log(6), (before, after)


def _export(tmp_dirs, name="gamma_vae", bank=None, layout="counter_circuit", shape=CC_SHAPE):
    torch.manual_seed(1)
    model = gamma.GammaVAE(shape, **TINY)
    meta = {"name": name, "layout": layout, "kind": gamma.KIND, "obs_type": "lossless", "obs_shape": list(shape),
            "config": TINY, "format_version": gamma.FORMAT_VERSION}
    return model, gamma.save_vae(model, meta, gamma.CHECKPOINTS / layout / name, bank)


def test_checkpoint_round_trip_and_layout_mismatch(tmp_dirs):
    model, stem = _export(tmp_dirs)
    loaded, meta, bank = gamma.load_vae(stem, layout="counter_circuit")
    assert bank is None and meta["name"] == "gamma_vae"
    obs, z = torch.rand(5, *CC_SHAPE), torch.randn(5, 2)
    with torch.no_grad():
        assert torch.allclose(model.logits(obs, z), loaded.logits(obs, z), atol=2e-2)   # fp16 weights
    with pytest.raises(CheckpointError, match="trained on layout 'counter_circuit', not 'multi_strategy'"):
        gamma.load_vae(stem, layout="multi_strategy")
    with pytest.raises(CheckpointError, match="is missing"):
        gamma_policy.load_gamma_partner("gamma_vae_ha", "counter_circuit", 2)
    with pytest.raises(ValueError, match="unknown GAMMA model"):
        gamma_policy.load_gamma_partner("gamma_vea", "counter_circuit", 2)
    stem.with_suffix(".safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointError, match="corrupt"):
        gamma.load_vae(stem)


def test_probe_evaluates_each_shipped_vae_on_given_chunks(tmp_dirs):
    _export(tmp_dirs)
    path = gd.save_chunks(_synthetic(n=4, length=5), tmp_dirs / "chunks.npz")
    out = gamma.probe("counter_circuit", str(path))
    assert list(out) == ["gamma_vae"]      # gamma_vae_ha is not exported here
    assert 0.0 <= out["gamma_vae"]["entropy_prior"] <= np.log(6) + 1e-4 and out["gamma_vae"]["ce_prior"] > 0
    with pytest.raises(ValueError, match="has no human games; pass --chunks"):
        gamma.probe("multi_strategy")


def test_vae_partner_acts_and_resamples_z_at_episode_end(tmp_dirs):
    _export(tmp_dirs)
    partner = gamma_policy.load_gamma_partner("gamma_vae", "counter_circuit", num_kitchens=4, seed=0)
    env = PartnerVecEnv(4, partner=partner, horizon=5)
    env.reset()
    for _ in range(4):
        ego = np.random.default_rng(0).integers(6, size=4)
        env.step(ego)
        assert partner.policy.z.shape == (4, 2)
    z_before = partner.policy.z.clone()
    env.step(np.zeros(4, np.int64))   # the horizon: every kitchen's episode ends -> all new z
    assert (partner.policy.z != z_before).all()
    z_before = partner.policy.z.clone()
    partner.episode_end(np.array([True, False, False, True]))
    changed = (partner.policy.z != z_before).any(1).tolist()
    assert changed == [True, False, False, True]
    actions = partner.policy.act_batch(np.zeros((4, *CC_SHAPE), np.float32))
    assert actions.shape == (4,) and ((actions >= 0) & (actions < 6)).all()


def test_ha_partner_samples_from_the_stored_posteriors(tmp_dirs):
    mus = np.array([[5.0, 5.0], [-5.0, -5.0]], np.float32)
    _export(tmp_dirs, name="gamma_vae_ha", bank=(mus, np.full_like(mus, 1e-3)))
    partner = gamma_policy.load_gamma_partner("gamma_vae_ha", "counter_circuit", num_kitchens=64, seed=0)
    z = partner.policy.z.numpy()
    near = np.abs(np.abs(z) - 5.0).max()
    assert near < 0.05 and len({tuple(np.sign(r)) for r in z}) == 2


def test_train_resume_and_ha_end_to_end(tmp_dirs, capsys):
    gd.build_data(gd.DataConfig(names=("scripted_noisy",), episodes_per_pair=4, cross_partners=0, horizon=100))
    cfg = gamma.GammaVAEConfig(**TINY, steps=4, batch_chunks=2, eval_every=2, checkpoint_every=2, ha_steps=3)
    stem = gamma.train(cfg, progress=False)
    gamma.train(gamma.GammaVAEConfig(**{**cfg.__dict__, "steps": 6}), progress=False)
    assert "resuming gamma_vae at step 4" in capsys.readouterr().out
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["stats"]["steps"] == 6 and meta["z_prior"].startswith("standard normal")
    assert meta["command"].startswith("python -m baselines.gamma train --layout counter_circuit")
    assert (gd.data_dir("counter_circuit") / "gamma_vae_loss.png").exists()
    assert (gamma.CHECKPOINTS / "counter_circuit" / "curves" / "gamma_vae.png").exists()
    with pytest.raises(ValueError, match="other settings"):
        gamma.train(gamma.GammaVAEConfig(**{**cfg.__dict__, "beta": 0.1}), progress=False)
    ha = gamma.train(gamma.GammaVAEConfig(**{**cfg.__dict__, "ha": True}), progress=False)
    _, meta, bank = gamma.load_vae(ha, layout="counter_circuit")
    assert meta["data"]["human"]["split"] == "train" and len(bank[0]) == meta["data"]["human"]["chunks"]
    assert "--ha" in meta["command"] and "train split only" in meta["z_prior"]


def test_multi_strategy_ha_uses_the_human_like_partners(tmp_dirs):
    pop = _synthetic(n=12, length=10, shape=(6, 5, 26), names=("bc_train", "sp_s0", "scripted_lazy"),
                     layout="multi_strategy")
    gd.save_chunks(pop, gd.data_dir("multi_strategy") / gd.POPULATION_FILE)
    cfg = gamma.GammaVAEConfig(layout="multi_strategy", **TINY, steps=2, ha_steps=2, batch_chunks=2, eval_every=1)
    gamma.train(cfg, progress=False)
    _, meta, bank = gamma.load_vae(gamma.train(gamma.GammaVAEConfig(**{**cfg.__dict__, "ha": True}),
                                               progress=False), layout="multi_strategy")
    assert "has no human data" in meta["z_prior"] and len(bank[0]) == 8   # 8 of 12 chunks are bc / scripted


def test_ha_stand_ins_pick_which_human_like_partners_stand_in(tmp_dirs):
    pop = _synthetic(n=12, length=10, shape=(6, 5, 26), names=("bc_train", "sp_s0", "scripted_lazy"),
                     layout="multi_strategy")
    gd.save_chunks(pop, gd.data_dir("multi_strategy") / gd.POPULATION_FILE)
    sets, summary = gd.training_sets("multi_strategy", True, 0.25, 0, stand_ins=("bc_train",))
    names = {pop.names[s] for part in ("hum_train", "hum_val") for s in sets[part].source}
    assert names == {"bc_train"} and summary["human"]["chunks"] == 4     # every third chunk is bc_train's
    with pytest.raises(ValueError, match="not human-like partners"):
        gd.training_sets("multi_strategy", True, 0.25, 0, stand_ins=("sp_s0",))
    with pytest.raises(ValueError, match="has human data"):
        gd.training_sets("counter_circuit", True, 0.25, 0, stand_ins=("bc_train",))
