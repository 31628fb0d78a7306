"""The diffusion core: net shapes, EDM sampler, guidance arithmetic, overfitting, export and resume.

Models here are tiny (a few 10k parameters) so the whole file runs in well under a minute on
one core; the synthetic windows follow the real dataset's keys and shapes.
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from dizco_agent.config import DYNAMIC_CHANNELS, ProposerConfig, SamplerConfig, WorldModelConfig
from dizco_agent.models.diffusion import EDM, Condition, drop_ids, guided, karras_sigmas, sample
from dizco_agent.models.nets import TemporalUNet
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import NULL_ACTION, WorldModel
from dizco_agent.train import (
    CheckpointError, TrainConfig, export_model, latest_checkpoint, load_model, train,
)
from dizco_envs.overcooked.constants import Terrain
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import STATIC, base_planes

LAYOUTS = {"counter_circuit": (8, 5), "multi_strategy": (6, 5)}
H = 32


def tiny_wm(layout: str = "counter_circuit", **kw) -> WorldModelConfig:
    base = dict(layout=layout, num_partners=3, hidden_channels=16, blocks=2, cond_dim=32, action_embed=4,
                batch_size=8, lr=2e-3, train_steps=10)
    return WorldModelConfig(**{**base, **kw})


def tiny_proposer(layout: str = "counter_circuit", **kw) -> ProposerConfig:
    base = dict(layout=layout, history=2, base_channels=16, cond_dim=32, state_embed=16, batch_size=8,
                lr=2e-3, train_steps=10)
    return ProposerConfig(**{**base, **kw})




class SyntheticWindows:
    """Windows with the real dataset's keys: the ego walks its plan on the layout's floor, the
    partner walks a pattern set by its id, and a pot's cook timer counts down (range 0-20)."""

    def __init__(self, layout: str, n: int, num_partners: int = 3, history: int = 2, seed: int = 0):
        lay = load_layout(layout)
        w, h = lay.width, lay.height
        rng = np.random.default_rng(seed)
        floor = np.flatnonzero(lay.terrain == Terrain.FLOOR)
        pot = lay.pot_cells[0]
        static = base_planes(lay)
        dyn = list(DYNAMIC_CHANNELS)

        def planes(ego: int, partner: int, timer: int) -> np.ndarray:
            p = static.copy()
            p[ego, 0] = p[partner, 1] = 1
            p[ego, 2] = p[partner, 6] = 1             # both face north
            p[pot, 16], p[pot, 20] = 3, timer
            return p.reshape(w, h, -1)

        self.items = []
        for _ in range(n):
            actions = rng.integers(0, 5, H)
            pid = int(rng.integers(num_partners))
            ego, partner, timer = int(rng.choice(floor)), int(rng.choice(floor)), int(rng.integers(H // 2, 21))
            state = planes(ego, partner, timer)
            frames = []
            for k in range(H):
                ego = int(lay.move_table[ego, actions[k]])
                partner = int(lay.move_table[partner, (pid + k) % 4])
                timer = max(timer - 1, 0)
                frames.append(planes(ego, partner, timer)[..., dyn].transpose(2, 0, 1))
            self.items.append({
                "state": state.astype(np.float32),
                "history": np.stack([state] * (history + 1)).astype(np.float32),
                "future": np.stack(frames).astype(np.float32),
                "ego_actions": actions.astype(np.int64),
                "partner_id": pid,
                "rtg": float(rng.uniform(0, 200)),
            })

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.items[i]


def _batch(ds, n):
    return {k: torch.as_tensor(np.stack([np.asarray(ds[i][k]) for i in range(n)])) for k in ds[0]}


# ---------------------------------------------------------------- shapes


@pytest.mark.parametrize("layout", LAYOUTS)
def test_world_model_shapes(layout):
    w, h = LAYOUTS[layout]
    cfg = tiny_wm(layout)
    wm = WorldModel(cfg)
    ds = SyntheticWindows(layout, 4)
    batch = _batch(ds, 4)
    assert batch["future"].shape == (4, H, len(DYNAMIC_CHANNELS), w, h)
    wm.fit_normalizer([batch])
    loss = wm.loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    x = wm.sample(batch["state"], batch["ego_actions"], batch["partner_id"], SamplerConfig(steps=2),
                  {"actions": 1.0, "partner": 0.5}, torch.Generator().manual_seed(0))
    assert x.shape == (4, H, len(DYNAMIC_CHANNELS), w, h)
    planes = wm.decode_planes(x)
    assert planes.shape == (4, H, w, h, 26)
    static = torch.from_numpy(base_planes(load_layout(layout)).reshape(w, h, 26).copy())[..., STATIC]
    assert torch.equal(planes[..., STATIC], static.expand_as(planes[..., STATIC]))
    assert torch.equal(planes, planes.round())
    assert (planes[..., 20] >= 0).all() and (planes[..., 20] <= 20).all()
    # Unguided, and with actions / partner dropped.
    assert wm.sample(batch["state"], None, None, SamplerConfig(steps=1)).shape == x.shape


@pytest.mark.parametrize("layout", LAYOUTS)
def test_proposer_shapes(layout):
    w, h = LAYOUTS[layout]
    pr = ActionProposer(tiny_proposer(layout))
    batch = _batch(SyntheticWindows(layout, 3), 3)
    assert batch["history"].shape == (3, 3, w, h, 26)
    pr.fit_normalizer([batch])
    assert torch.isfinite(pr.loss(batch))
    plans = pr.sample(batch["history"], batch["rtg"], 5, SamplerConfig(steps=2), guidance=1.5)
    assert plans.shape == (15, H) and plans.dtype == torch.int64
    assert plans.min() >= 0 and plans.max() < 6
    assert pr.sample(batch["history"][:1], 150.0, 2, SamplerConfig(steps=1)).shape == (2, H)


def test_default_configs_build_and_run():
    wm, pr = WorldModel(WorldModelConfig()), ActionProposer(ProposerConfig())
    state = wm.static_planes.expand(2, 8, 5, 26)
    x = wm.sample(state, torch.zeros(2, H, dtype=torch.long), torch.tensor([0, 27]), SamplerConfig(steps=1))
    assert x.shape == (2, H, 20, 8, 5)
    assert pr.sample(torch.zeros(1, 5, 8, 5, 26), 150.0, 3, SamplerConfig(steps=1), 1.5).shape == (3, H)


def test_normalizer_fits_the_range_over_batches_of_any_leading_shape():
    from dizco_agent.models.nets import Normalizer
    norm = Normalizer(3)
    norm.fit([torch.tensor([[[0.0, 5.0, 2.0], [1.0, 1.0, 1.0]]]), torch.tensor([[3.0, -1.0, 2.0]])])
    assert norm.lo.tolist() == [0.0, -1.0, 1.0] and norm.hi.tolist() == [3.0, 5.0, 2.0]
    norm.fit([torch.full((2, 4, 3), 7.0)])                  # a constant channel keeps a width of one
    assert norm.lo.tolist() == [7.0] * 3 and norm.hi.tolist() == [8.0] * 3
    with pytest.raises(ValueError, match="at least one batch"):
        norm.fit([])


def test_unet_length_and_identity_start():
    net = TemporalUNet(6, 6, 8, base=8, mults=(1, 2, 4))
    assert net(torch.randn(2, 32, 6), torch.randn(2, 8)).shape == (2, 32, 6)
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(2, 30, 6), torch.randn(2, 8))


# ---------------------------------------------------------------- guidance and dropout


def _stub():
    """D(x, sigma | a, b) = a * x + b, recording the batch size of every call."""
    calls = []

    def denoise(x, sigma, cond):
        calls.append(x.shape[0])
        return cond["a"].view(-1, 1) * x + cond["b"].view(-1, 1) + 0 * sigma.view(-1, 1)
    return denoise, calls


def _cond(a, b, n=4):
    return Condition({"a": torch.full((n,), float(a)), "b": torch.full((n,), float(b))})


def test_guidance_arithmetic():
    denoise, calls = _stub()
    x, sigma = torch.randn(4, 3), torch.ones(4)
    u, c1, c2, c3 = _cond(1, 0), _cond(2, 1), _cond(-1, 3), _cond(0.5, -2)
    d_u, d1, d2, d3 = (denoise(x, sigma, c) for c in (u, c1, c2, c3))
    calls.clear()
    torch.testing.assert_close(guided(denoise, x, sigma, [u, c1], [1.0]), d1)       # eq. 2, w = 1
    torch.testing.assert_close(guided(denoise, x, sigma, [u, c1], [0.0]), d_u)      # w = 0
    torch.testing.assert_close(guided(denoise, x, sigma, [u, c1], [2.5]), d_u + 2.5 * (d1 - d_u))
    calls.clear()
    out = guided(denoise, x, sigma, [u, c1, c2, c3], [0.7, 1.3, -0.4])               # eq. 3
    torch.testing.assert_close(out, d_u + 0.7 * (d1 - d_u) + 1.3 * (d2 - d_u) - 0.4 * (d3 - d_u))
    assert calls == [16]                                      # all 4 variants in ONE batched forward
    with pytest.raises(ValueError, match="weights"):
        guided(denoise, x, sigma, [u, c1], [1.0, 2.0])


def test_world_model_guidance_variants_are_the_named_drops():
    torch.manual_seed(0)
    wm = WorldModel(tiny_wm()).eval()
    state = wm.static_planes.expand(2, 8, 5, 26)
    acts, partner = torch.randint(0, 6, (2, H)), torch.tensor([1, 2])
    x, sigma = torch.randn(2, H, 20, 8, 5), torch.full((2,), 0.7)
    cfg = SamplerConfig(steps=1, sigma_max=0.7, sigma_min=0.7)   # one Euler step to 0 returns D itself
    def g():
        return torch.Generator().manual_seed(0)
    x0 = sample(lambda xx, s: xx, x.shape, cfg, g())          # the noise sample() starts from
    assert torch.allclose(x0, torch.randn(x.shape, generator=g()) * 0.7)
    composed = wm.sample(state, acts, partner, cfg, {"actions": 1.5, "partner": 0.5}, g())
    d_x0 = {k: wm.denoise(x0, sigma, wm.condition(state, *ap)) for k, ap in
            {"a": (acts, None), "p": (None, partner), "u": (None, None)}.items()}
    expected = d_x0["u"] + 1.5 * (d_x0["a"] - d_x0["u"]) + 0.5 * (d_x0["p"] - d_x0["u"])
    origin = wm.current_frame(state)                          # samples are s_t + the denoised change
    torch.testing.assert_close(composed, origin + expected, atol=1e-5, rtol=1e-4)
    plain = wm.sample(state, acts, partner, cfg, None, g())
    torch.testing.assert_close(plain, origin + wm.denoise(x0, sigma, wm.condition(state, acts, partner)),
                               atol=1e-5, rtol=1e-4)
    assert not torch.allclose(d_x0["a"], d_x0["u"])            # the conditions do change the output
    with pytest.raises(ValueError, match="unknown guidance"):
        wm.sample(state, acts, partner, cfg, {"reward": 1.0})


def test_condition_dropout_rate_and_whole_rows():
    torch.manual_seed(0)
    ids = torch.randint(0, 6, (4000, H))
    dropped = drop_ids(ids, 0.1, NULL_ACTION)
    rows = (dropped == NULL_ACTION).all(1)
    assert 0.08 < rows.float().mean() < 0.12
    assert torch.equal(dropped[~rows], ids[~rows])            # a plan is dropped whole or not at all
    assert torch.equal(drop_ids(ids, 0.0, NULL_ACTION), ids)


# ---------------------------------------------------------------- EDM and the sampler


def test_karras_sigmas():
    s = karras_sigmas(SamplerConfig(steps=4))
    assert s.shape == (5,) and s[-1] == 0
    torch.testing.assert_close(s[[0, 3]], torch.tensor([80.0, 0.002]))
    assert (s[:-1] > s[1:]).all()


@pytest.mark.parametrize("solver", ["euler", "heun"])
def test_sampler_maps_noise_to_the_single_data_point(solver):
    point = torch.tensor([0.3, -1.2, 2.0])
    out = sample(lambda x, s: point.expand_as(x), (64, 3), SamplerConfig(steps=4, solver=solver),
                 torch.Generator().manual_seed(0))
    torch.testing.assert_close(out, point.expand(64, 3))


def test_sampler_on_a_gaussian_recovers_mean_and_std():
    """With the exact denoiser of N(mu, s^2), D = mu + s^2 / (s^2 + sigma^2) (x - mu), the
    probability-flow ODE carries N(0, sigma_max^2) to N(mu, s^2)."""
    mu, sd = 1.5, 0.4
    def denoise(x, s):
        return mu + sd ** 2 / (sd ** 2 + s.view(-1, 1) ** 2) * (x - mu)
    out = sample(denoise, (8192, 1), SamplerConfig(steps=24, solver="heun"), torch.Generator().manual_seed(0))
    assert abs(out.mean().item() - mu) < 0.02 and abs(out.std().item() / sd - 1) < 0.05


def test_edm_preconditioning_is_unit_variance():
    edm = EDM(sigma_data=0.5)
    sigma = torch.tensor([0.01, 0.5, 10.0])
    c_skip, c_out, c_in, _ = edm.scalings(sigma)
    # The net's input c_in (x0 + sigma n) and target (x0 - c_skip x) / c_out have unit variance.
    torch.testing.assert_close(c_in ** 2 * (0.25 + sigma ** 2), torch.ones(3))
    torch.testing.assert_close(((1 - c_skip) ** 2 * 0.25 + c_skip ** 2 * sigma ** 2) / c_out ** 2, torch.ones(3))


# ---------------------------------------------------------------- training, export, resume


QUIET = TrainConfig(progress=False, warmup_steps=10, log_every=20, checkpoint_every=10_000)


def _denoising_error(wm: WorldModel, batch, sigma: float = 1.0) -> float:
    """Mean squared error of D(x0 + sigma n) against x0 on the training windows (fixed noise)."""
    g = torch.Generator().manual_seed(1)
    x0 = wm.normalize_future(batch["future"]) - wm.current_frame(batch["state"])
    cond = wm.condition(batch["state"], batch["ego_actions"], batch["partner_id"])
    with torch.no_grad():
        noisy = x0 + sigma * torch.randn(x0.shape, generator=g)
        return (wm.denoise(noisy, torch.full((x0.shape[0],), sigma), cond) - x0).pow(2).mean().item()


def test_tiny_world_model_overfits(tmp_path):
    """The EDM loss mixes all noise levels (at small sigma it stays high until x0 is known to
    within sigma), so the check uses the denoising error at sigma = 1 and sampled frames."""
    ds = SyntheticWindows("counter_circuit", 4)
    batch = _batch(ds, 4)
    cfg = tiny_wm(train_steps=400, batch_size=8, lr=3e-3, cond_dropout=0.0)
    torch.manual_seed(cfg.seed)
    untrained = WorldModel(cfg)
    untrained.fit_normalizer([batch])
    wm = train("world_model", cfg, ds, tmp_path, QUIET)
    before, after = _denoising_error(untrained, batch), _denoising_error(wm, batch)
    assert after < before / 5, (before, after)
    losses = json.loads(latest_checkpoint(tmp_path).with_suffix(".json").read_text())["losses"]
    assert losses[-1][1] < losses[0][1] / 2.5, losses
    planes = wm.decode_planes(wm.sample(batch["state"], batch["ego_actions"], batch["partner_id"],
                                        SamplerConfig(), generator=torch.Generator().manual_seed(0)))
    truth = batch["future"].permute(0, 1, 3, 4, 2)
    wrong_cells = (planes[..., list(DYNAMIC_CHANNELS)] != truth).any(-1).sum((-1, -2)).float().mean()
    assert wrong_cells < 6, wrong_cells                          # of 40 cells per frame; untrained ~20
    assert (tmp_path / "loss.png").stat().st_size > 1000


def test_export_round_trip_and_mismatches(tmp_path):
    torch.manual_seed(0)
    ds = SyntheticWindows("multi_strategy", 8)
    wm = WorldModel(tiny_wm("multi_strategy"))
    wm.fit_normalizer([_batch(ds, 8)])
    stem = export_model(wm, "world_model", tmp_path / "wm", command="test")
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["layout"] == "multi_strategy" and meta["grid"] == [6, 5] and meta["dtype"] in ("float16", "float32")
    assert meta["normalizer"]["hi"][20] == 20 and meta["command"] == "test"
    loaded, _ = load_model(stem, kind="world_model", layout="multi_strategy", config=wm.cfg)
    torch.testing.assert_close(loaded.probe_sample(), wm.probe_sample(), atol=0.02, rtol=0)
    assert torch.equal(loaded.normalizer.hi, wm.normalizer.hi)

    with pytest.raises(CheckpointError, match="layout"):
        load_model(stem, layout="counter_circuit")
    with pytest.raises(CheckpointError, match="not a 'proposer'"):
        load_model(stem, kind="proposer")
    with pytest.raises(CheckpointError, match="hidden_channels"):
        load_model(stem, config=replace(wm.cfg, hidden_channels=32))
    with pytest.raises(CheckpointError, match="missing"):
        load_model(tmp_path / "nothing")
    data = stem.with_suffix(".safetensors").read_bytes()
    stem.with_suffix(".safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_model(stem)
    stem.with_suffix(".json").write_text("{not json")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_model(stem)

    pr = ActionProposer(tiny_proposer())
    p_stem = export_model(pr, "proposer", tmp_path / "proposer", command="test")
    p_loaded, _ = load_model(p_stem, kind="proposer")
    torch.testing.assert_close(p_loaded.probe_sample(), pr.probe_sample(), atol=0.02, rtol=0)


def test_training_resumes_exactly(tmp_path):
    ds = SyntheticWindows("counter_circuit", 6)
    cfg = tiny_proposer(train_steps=6)
    loop = replace(QUIET, checkpoint_every=3, log_every=3)
    straight = train("proposer", cfg, ds, tmp_path / "a", loop)
    train("proposer", replace(cfg, train_steps=3), ds, tmp_path / "b", loop)    # interrupted after 3
    assert latest_checkpoint(tmp_path / "b").name == "step_00000003"
    resumed = train("proposer", cfg, ds, tmp_path / "b", loop)
    for (k, v), w in zip(straight.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(v, w), k
    meta = json.loads(latest_checkpoint(tmp_path / "b").with_suffix(".json").read_text())
    assert meta["step"] == 6 and len(meta["losses"]) == 2 and meta["kind"] == "proposer"
    assert len(list((tmp_path / "b" / "checkpoints").glob("*.json"))) == 2     # older ones pruned
    with pytest.raises(CheckpointError, match="another model"):
        train("proposer", replace(cfg, base_channels=8), ds, tmp_path / "b", loop)


def test_bf16_training_and_sampling_run(tmp_path):
    ds = SyntheticWindows("multi_strategy", 4)
    wm = train("world_model", tiny_wm("multi_strategy", train_steps=2), ds, tmp_path, replace(QUIET, bf16=True))
    batch = _batch(ds, 2)
    x = wm.sample(batch["state"], batch["ego_actions"], batch["partner_id"], SamplerConfig(steps=2, bf16=True),
                  {"actions": 1.0, "partner": 1.0})
    assert x.dtype == torch.float32 and torch.isfinite(x).all()


def test_resume_accepts_a_checkpoint_older_than_a_new_default_field(tmp_path):
    ds = SyntheticWindows("counter_circuit", 4)
    cfg = tiny_wm(train_steps=2)
    loop = replace(QUIET, checkpoint_every=2)
    train("world_model", cfg, ds, tmp_path, loop)
    meta_path = latest_checkpoint(tmp_path).with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    del meta["config"]["path_planes"]                    # as written before the field existed
    meta_path.write_text(json.dumps(meta))
    train("world_model", replace(cfg, train_steps=3), ds, tmp_path, loop)      # extends: same run
    assert latest_checkpoint(tmp_path).name == "step_00000003"
    with pytest.raises(CheckpointError, match="another model"):
        train("world_model", replace(cfg, train_steps=4, path_planes=True), ds, tmp_path, loop)


def test_proposer_widened_history_starts_as_its_source_and_trains(tmp_path):
    torch.manual_seed(0)
    short = ActionProposer(tiny_proposer(history=2))
    short.fit_normalizer([_batch(SyntheticWindows("counter_circuit", 4, history=2), 4)])
    wide = ActionProposer(tiny_proposer(history=4))
    wide.load_shorter_history(short)
    recent = _batch(SyntheticWindows("counter_circuit", 3, history=2), 3)["history"]
    older = torch.rand(3, 2, *recent.shape[2:]) * 3            # anything: its weights start at zero
    x = torch.randn(3, H, 6)
    sigma = torch.full((3,), 1.3)

    def denoised(model, history):
        return model.denoise(x, sigma, Condition({"hist": model.embed_history(history),
                                                  "rtg": model.embed_rtg(None, 3)}))
    with torch.no_grad():
        torch.testing.assert_close(denoised(wide, torch.cat([older, recent], 1)), denoised(short, recent))
    with pytest.raises(ValueError, match="longer"):
        short.load_shorter_history(wide)
    with pytest.raises(ValueError, match="more than history"):
        ActionProposer(tiny_proposer(history=4, cond_dim=64)).load_shorter_history(short)

    # train(init=...) accepts the shorter-history source for a proposer, and nothing else differing.
    stem = export_model(short, "proposer", tmp_path / "short", command="test")
    ds = SyntheticWindows("counter_circuit", 6, history=4)
    trained = train("proposer", tiny_proposer(history=4, train_steps=2), ds, tmp_path / "wide", QUIET, init=stem)
    assert trained.cfg.history == 4 and trained.history_proj[0].weight.shape[1] == 5 * 16
    with pytest.raises(CheckpointError, match="another config"):
        train("proposer", tiny_proposer(history=4, base_channels=8, train_steps=2), ds, tmp_path / "c", QUIET,
              init=stem)
    with pytest.raises(CheckpointError, match="another config"):
        train("proposer", tiny_proposer(history=1, train_steps=2), SyntheticWindows("counter_circuit", 6, history=1),
              tmp_path / "d", QUIET, init=stem)
