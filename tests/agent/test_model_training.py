"""The diffusion models in training: a tiny one overfits, export round-trips, resume is exact."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from dizco_agent.config import DYNAMIC_CHANNELS, SamplerConfig
from dizco_agent.models.diffusion import Condition
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.world_model import WorldModel
from dizco_agent.train import (
    CheckpointError, TrainConfig, export_model, latest_checkpoint, load_model, run_platforms, train,
    training_platform,
)
from tests.agent.model_stubs import H, SyntheticWindows, batch_of, tiny_proposer, tiny_wm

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
    batch = batch_of(ds, 4)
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
    wm.fit_normalizer([batch_of(ds, 8)])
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


def test_checkpoints_record_each_platform_a_run_was_trained_on(tmp_path):
    ds = SyntheticWindows("counter_circuit", 6)
    cfg = tiny_proposer(train_steps=2)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        train("proposer", cfg, ds, tmp_path, QUIET)
        assert run_platforms(tmp_path) == [training_platform("cpu")]
        first = run_platforms(tmp_path)[0]
        assert first["torch"] == torch.__version__ and first["torch_threads"] == 1 and first["cpu"]
        torch.set_num_threads(2)                     # resumed with other kernels: both are kept
        train("proposer", replace(cfg, train_steps=4), ds, tmp_path, QUIET)
        assert [p["torch_threads"] for p in run_platforms(tmp_path)] == [1, 2]
        train("proposer", replace(cfg, train_steps=5), ds, tmp_path, QUIET)   # same platform: no repeat
        assert len(run_platforms(tmp_path)) == 2
    finally:
        torch.set_num_threads(threads)
    assert run_platforms(tmp_path / "none") == []


def test_bf16_training_and_sampling_run(tmp_path):
    ds = SyntheticWindows("multi_strategy", 4)
    wm = train("world_model", tiny_wm("multi_strategy", train_steps=2), ds, tmp_path, replace(QUIET, bf16=True))
    batch = batch_of(ds, 2)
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
    short.fit_normalizer([batch_of(SyntheticWindows("counter_circuit", 4, history=2), 4)])
    wide = ActionProposer(tiny_proposer(history=4))
    wide.load_shorter_history(short)
    recent = batch_of(SyntheticWindows("counter_circuit", 3, history=2), 3)["history"]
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
