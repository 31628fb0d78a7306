"""The diffusion core: net shapes, EDM sampler and guidance arithmetic.

Models here are tiny (a few 10k parameters) so the whole file runs in seconds on one core.
"""
from __future__ import annotations

import pytest
import torch

from dizco_agent.config import DYNAMIC_CHANNELS, ProposerConfig, SamplerConfig, WorldModelConfig
from dizco_agent.models.diffusion import EDM, Condition, drop_ids, guided, karras_sigmas, sample
from dizco_agent.models.nets import TemporalUNet
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import NULL_ACTION, WorldModel
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import STATIC, base_planes
from tests.agent.model_stubs import H, LAYOUTS, SyntheticWindows, batch_of, tiny_proposer, tiny_wm


# ---------------------------------------------------------------- shapes


@pytest.mark.parametrize("layout", LAYOUTS)
def test_world_model_shapes(layout):
    w, h = LAYOUTS[layout]
    cfg = tiny_wm(layout)
    wm = WorldModel(cfg)
    ds = SyntheticWindows(layout, 4)
    batch = batch_of(ds, 4)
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
    batch = batch_of(SyntheticWindows(layout, 3), 3)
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


def _one_step_setup(wm: WorldModel):
    """A batch of 2 and a sampler whose single Euler step to 0 returns D itself: (state, plan,
    partner ids, a noise-shaped tensor, sigma, the sampler config, a fresh seeded generator)."""
    state = wm.static_planes.expand(2, 8, 5, 26)
    acts, partner = torch.randint(0, 6, (2, H)), torch.tensor([1, 2])
    x, sigma = torch.randn(2, H, 20, 8, 5), torch.full((2,), 0.7)
    cfg = SamplerConfig(steps=1, sigma_max=0.7, sigma_min=0.7)
    return state, acts, partner, x, sigma, cfg, lambda: torch.Generator().manual_seed(0)


def test_world_model_guidance_variants_are_the_named_drops():
    torch.manual_seed(0)
    wm = WorldModel(tiny_wm()).eval()
    state, acts, partner, x, sigma, cfg, g = _one_step_setup(wm)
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


def test_world_model_joint_guidance_is_one_condition_of_both():
    torch.manual_seed(0)
    wm = WorldModel(tiny_wm()).eval()
    with torch.no_grad():   # fresh, the zero-initialised layers make the net additive in its conditions
        for p in wm.parameters():
            p.add_(0.1 * torch.randn_like(p))
    state, acts, partner, x, sigma, cfg, g = _one_step_setup(wm)
    x0 = torch.randn(x.shape, generator=g()) * 0.7
    origin = wm.current_frame(state)
    d_both = wm.denoise(x0, sigma, wm.condition(state, acts, partner))
    d_u = wm.denoise(x0, sigma, wm.condition(state, None, None))
    joint = wm.sample(state, acts, partner, cfg, {"actions": 2.0, "partner": 2.0}, g(), joint=True)
    torch.testing.assert_close(joint, origin + d_u + 2.0 * (d_both - d_u), atol=1e-5, rtol=1e-4)
    at_one = wm.sample(state, acts, partner, cfg, {"actions": 1.0, "partner": 1.0}, g(), joint=True)
    torch.testing.assert_close(at_one, wm.sample(state, acts, partner, cfg, None, g()), atol=1e-5, rtol=1e-4)
    composed = wm.sample(state, acts, partner, cfg, {"actions": 1.0, "partner": 1.0}, g())
    assert not torch.allclose(composed, at_one, atol=1e-4)      # eq. 3 is not the joint condition
    # With one guided condition there is nothing to join: the same as eq. 2.
    one = wm.sample(state, acts, partner, cfg, {"actions": 1.5}, g(), joint=True)
    torch.testing.assert_close(one, wm.sample(state, acts, partner, cfg, {"actions": 1.5}, g()))
    with pytest.raises(ValueError, match="one weight"):
        wm.sample(state, acts, partner, cfg, {"actions": 1.0, "partner": 2.0}, g(), joint=True)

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
