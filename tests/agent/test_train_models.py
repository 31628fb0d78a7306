"""End to end: a tiny dataset, a few training steps of both models, export, and planning with them."""
from __future__ import annotations

import pytest
import torch

from baselines.registry import PartnerEntry
from dizco_agent import train_models
from dizco_agent.config import DataConfig
from dizco_agent.dataset import generate
from dizco_agent.policy import DizcoPolicy
from dizco_agent.train import load_model
from dizco_envs import overcooked_v0

PARTNERS = [PartnerEntry("scripted_onion_first", 0), PartnerEntry("scripted_dish_runner", 1)]


def tiny_workspace(tmp_path, monkeypatch, partners: list[PartnerEntry], data: str):
    """tmp_path as the working directory, checkpoints under tmp_path/ckpt, ``partners`` as the
    population and a tiny scripted-expert dataset in tmp_path/``data``."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(train_models, "CHECKPOINTS", tmp_path / "ckpt")
    monkeypatch.setattr(train_models, "training_population", lambda layout: partners)
    cfg = DataConfig(expert="scripted_counter_passer", episodes_per_partner=2, episodes_per_shard=2, horizon=60)
    generate(cfg, out=tmp_path / data, partners=partners, progress=False)
    return tmp_path


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    return tiny_workspace(tmp_path, monkeypatch, PARTNERS, "runs/counter_circuit/data")


def test_train_export_and_plan(workspace):
    for model in ("world_model", "proposer"):
        assert train_models.main(["--layout", "counter_circuit", "--model", model, "--steps", "3"]) == 0
    agent = DizcoPolicy.from_pretrained("counter_circuit", root=workspace / "ckpt", num_candidates=2,
                                        sims_per_candidate=2, partner_mode="unconditional", synchronous=True)
    env = overcooked_v0.parallel_env(horizon=10)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        a = agent.act(obs["player_0"])
        obs, *_ = env.step({"player_0": a, "player_1": 4})
    assert agent.runtime.stats.plans >= 1
    meta = (workspace / "ckpt" / "counter_circuit" / "world_model.json").read_text()
    assert "python -m dizco_agent.train_models" in meta and '"num_partners": 2' in meta


def test_export_elsewhere_leaves_the_shipped_model_alone(workspace):
    args = ["--layout", "counter_circuit", "--model", "proposer", "--steps", "2"]
    assert train_models.main(args) == 0
    shipped = (workspace / "ckpt" / "counter_circuit" / "proposer.safetensors").read_bytes()
    assert train_models.main(args + ["--steps", "3", "--export", "runs/exp/proposer_3"]) == 0
    assert (workspace / "ckpt" / "counter_circuit" / "proposer.safetensors").read_bytes() == shipped
    _, meta = load_model(workspace / "runs" / "exp" / "proposer_3", kind="proposer", layout="counter_circuit")
    assert meta["config"]["train_steps"] == 3 and "--export runs/exp/proposer_3" in meta["command"]
    assert meta["platforms"] and meta["platforms"][0]["torch"] == torch.__version__


def test_missing_dataset_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(train_models, "training_population", lambda layout: PARTNERS)
    with pytest.raises(FileNotFoundError, match="dizco data dizco --layout counter_circuit"):
        train_models.main(["--layout", "counter_circuit", "--model", "proposer", "--steps", "1"])


def test_path_planes_world_model_trains_in_its_own_run_dir(workspace):
    args = ["--layout", "counter_circuit", "--model", "world_model", "--steps", "2"]
    assert train_models.main(args) == 0
    with pytest.raises(Exception, match="another model"):           # same run dir, other config
        train_models.main(args + ["--path-planes"])
    assert train_models.main(args + ["--path-planes", "--run-dir", "runs/wm_path"]) == 0
    meta = (workspace / "ckpt" / "counter_circuit" / "world_model.json").read_text()
    assert '"path_planes": true' in meta and "--path-planes" in meta
    with pytest.raises(SystemExit):
        train_models.main(["--model", "proposer", "--path-planes"])


def test_proposer_trains_on_another_experts_dataset(workspace):
    cfg = DataConfig(expert="scripted_dish_runner", episodes_per_partner=2, episodes_per_shard=2, horizon=60)
    other = workspace / "runs" / "counter_circuit" / "data_dish_runner"
    generate(cfg, out=other, partners=PARTNERS, progress=False)
    args = ["--layout", "counter_circuit", "--model", "proposer", "--steps", "2", "--run-dir", "runs/p_dish"]
    assert train_models.main(args + ["--data", str(other)]) == 0
    meta = (workspace / "ckpt" / "counter_circuit" / "proposer.json").read_text()
    assert f"--data {other}" in meta                                  # the command names its dataset
    with pytest.raises(FileNotFoundError, match="--out"):
        train_models.main(args + ["--data", str(workspace / "runs" / "nowhere")])
    with pytest.raises(ValueError, match="not 'multi_strategy'"):     # a folder of the wrong layout
        train_models.main(["--layout", "multi_strategy", "--model", "proposer", "--steps", "1",
                           "--data", str(other), "--run-dir", "runs/p_ms"])


def test_shipped_proposer_alone_replans_every_step_unless_told(workspace):
    from dizco_agent.planning.proposer_only import PROPOSER_ONLY_PLAN_STEPS, ProposerOnlyPolicy
    assert train_models.main(["--layout", "counter_circuit", "--model", "proposer", "--steps", "2"]) == 0
    root = workspace / "ckpt"
    for overrides, every in (({}, PROPOSER_ONLY_PLAN_STEPS), ({"plan_steps": 3}, 3)):
        agent = ProposerOnlyPolicy.from_pretrained("counter_circuit", root=root, synchronous=True, **overrides)
        obs, _ = (env := overcooked_v0.parallel_env(horizon=6)).reset(seed=0)
        for _ in range(6):
            obs, *_ = env.step({"player_0": agent.act(obs["player_0"]), "player_1": 4})
        assert agent.planner_cfg.plan_steps == every and agent.runtime.stats.plans == -(-6 // every)


def test_value_model_learns_its_targets_and_plans(workspace, monkeypatch):
    import numpy as np
    import torch

    from dizco_agent.config import ValueConfig
    from dizco_agent.models.value import ValueModel
    from dizco_agent.train import load_model
    from dizco_agent.train_models import training_windows
    windows = training_windows("counter_circuit", 32, 0, None)
    batch = {k: torch.as_tensor(v) for k, v in windows.batch(np.arange(min(64, len(windows)))).items()
             if isinstance(v, np.ndarray)}
    # the target is the window's team reward plus the potting / soup pick-up shaping
    fresh = ValueModel(ValueConfig())
    target = fresh.targets(batch)
    team = (batch["rewards"] * batch["mask"]).sum(1)
    assert (target >= team - 1e-4).all() and target.sum() > team.sum()
    # a small net fits them on one batch (Adam, 150 steps) far better than their mean
    torch.manual_seed(0)
    small = ValueModel(ValueConfig(hidden_channels=16, blocks=1))
    small.fit_normalizer([batch])
    opt = torch.optim.Adam(small.parameters(), lr=3e-3)
    for _ in range(150):
        opt.zero_grad()
        small.loss(batch).backward()
        opt.step()
    with torch.no_grad():
        fitted = ((small(batch["state"]) - target) ** 2).mean()
    assert fitted < 0.5 * ((target - target.mean()) ** 2).mean()
    # the command trains, exports (with its command) and the planner uses it
    for model in ("world_model", "proposer", "value"):
        assert train_models.main(["--layout", "counter_circuit", "--model", model, "--steps", "2"]) == 0
    value, meta = load_model(workspace / "ckpt" / "counter_circuit" / "value", kind="value", layout="counter_circuit")
    assert "--model value" in meta["command"]
    with pytest.raises(ValueError, match="states"):
        value(torch.zeros(2, 6, 5, 26))
    agent = DizcoPolicy.from_pretrained("counter_circuit", root=workspace / "ckpt", num_candidates=2,
                                        sims_per_candidate=1, partner_mode="unconditional", synchronous=True,
                                        value_steps=4)
    obs, _ = overcooked_v0.parallel_env(horizon=10).reset(seed=0)
    agent.act(obs["player_0"])
    assert agent.last_search.returns.shape == (2, 1) and np.isfinite(agent.last_search.returns).all()
    from benchmarks import value_accuracy
    monkeypatch.setattr(value_accuracy, "CHECKPOINTS", workspace / "ckpt")
    acc = value_accuracy.value_accuracy("counter_circuit", "runs/counter_circuit/data", windows=50)
    assert acc["windows"] == 50 and acc["r2"] <= 1 and acc["rmse"] >= 0 and "--model value" in acc["model_command"]
    (workspace / "ckpt" / "counter_circuit" / "value.json").unlink()
    with pytest.raises(FileNotFoundError, match="--model value"):
        DizcoPolicy.from_pretrained("counter_circuit", root=workspace / "ckpt", value_steps=4)
