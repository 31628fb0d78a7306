"""DAgger data: the learner/expert schedule, the shards, the masked proposer loss, and a round."""
from __future__ import annotations

import argparse
import json
import shlex
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from baselines import config_cli
from baselines.registry import PartnerEntry
from dizco_agent import train_models
from dizco_agent.config import DataConfig, PlannerConfig
from dizco_agent.dagger import DaggerConfig, ProposerLearner, generate_dagger
from dizco_agent.dataset import NO_LABEL
from dizco_agent.models.diffusion import EDM
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.train import CheckpointError
from dizco_agent.windows import WindowDataset

from .model_stubs import tiny_proposer
from .test_train_models import tiny_workspace

PARTNERS = [PartnerEntry("scripted_onion_first", 0), PartnerEntry("scripted_lazy", 1)]


class CountingModel:
    """Stands in for the proposer: plan k of a call is the constant action (call number % 4)."""

    def __init__(self):
        self.cfg, self.device, self.calls, self.batches = SimpleNamespace(history=2), torch.device("cpu"), 0, []

    def sample(self, history, rtg, n_samples, sampler_cfg, guidance, generator):
        self.batches.append(np.asarray(history).shape)
        self.calls += 1
        return torch.full((len(history), 32), self.calls % 4, dtype=torch.long)


@pytest.mark.parametrize("cfg", [
    DaggerConfig(label_every_step=False, learner_max_steps=20, seed=2, learner="some/stem"),
    DataConfig(layout="multi_strategy", episodes_per_partner=2, expert="scripted_onion_first"),
])
def test_data_configs_round_trip_through_their_flags(cfg):
    parser = argparse.ArgumentParser()
    config_cli.add_flags(parser, type(cfg))
    line = config_cli.command_line(["prog"], cfg)
    assert config_cli.from_args(type(cfg), parser.parse_args(shlex.split(line)[1:])) == cfg


def test_learner_schedule_alternates_and_replans_every_plan_steps():
    cfg = DaggerConfig(learner_min_steps=3, learner_max_steps=5, expert_steps=4)
    model = CountingModel()
    learner = ProposerLearner(model, cfg, PlannerConfig(plan_steps=2))
    learner.begin(6, seed=0)
    played = []
    for t in range(60):
        actions, p = learner.step(np.full((6, 8, 5, 26), t, np.float32))
        assert (actions[~p] == 4).all()                       # STAY where the expert plays
        played.append(p)
    played = np.array(played).T                               # (rows, T)
    for row in played:
        runs = np.split(row, np.flatnonzero(np.diff(row.astype(int))) + 1)[1:-1]   # whole segments
        for seg in runs:
            assert (3 <= len(seg) <= 5) if seg[0] else len(seg) == 4
    assert 0.3 < played.mean() < 0.7
    assert all(shape[1:] == (3, 8, 5, 26) for shape in model.batches)   # N + 1 = 3 states per row
    assert learner.history[0, -1, 0, 0, 0] == 59 and learner.history[0, 0, 0, 0, 0] == 57
    with pytest.raises(ValueError, match="learner steps"):
        ProposerLearner(model, DaggerConfig(learner_min_steps=5, learner_max_steps=3))


def test_learner_keeps_replanning_every_two_steps_whatever_the_planner_default():
    """The shipped DAgger data were made re-planning every 2 steps; the data command must still do so."""
    learner = ProposerLearner(CountingModel(), DaggerConfig(learner_min_steps=40, learner_max_steps=40))
    assert learner.describe()["plan_steps"] == 2 != PlannerConfig().plan_steps
    learner.begin(16, seed=0)
    _, played = learner.step(np.zeros((16, 8, 5, 26), np.float32))
    kept = np.flatnonzero(played & learner.learner_turn)     # learner rows whose turn goes on
    assert kept.size and all(len(learner.queue[row]) == 1 for row in kept)   # 2 planned, 1 played


def test_learner_plan_steps_sets_how_often_the_learner_replans():
    learner = ProposerLearner(CountingModel(), DaggerConfig(learner_min_steps=40, learner_max_steps=40,
                                                            learner_plan_steps=1))
    assert learner.describe()["plan_steps"] == 1
    learner.begin(16, seed=0)
    _, played = learner.step(np.zeros((16, 8, 5, 26), np.float32))
    kept = np.flatnonzero(played & learner.learner_turn)
    assert kept.size and all(len(learner.queue[row]) == 0 for row in kept)   # 1 planned, 1 played
    with pytest.raises(ValueError, match="learner_plan_steps"):
        ProposerLearner(CountingModel(), DaggerConfig(learner_plan_steps=0))


def test_weighted_loss_counts_only_labelled_steps():
    edm, x0 = EDM(0.5), torch.randn(3, 32, 6)
    def net(x, c, cond):  # per step: no step sees another
        return x * 0.3
    weight = torch.zeros(3, 32, 1)
    weight[:, :10] = 1
    other = x0.clone()
    other[:, 10:] += 5.0                                       # change only unlabelled targets
    losses = []
    for x in (x0, other, x0):
        torch.manual_seed(1)
        losses.append(edm.loss(net, x, None, weight=weight if len(losses) < 2 else torch.ones(3, 32, 1)))
    torch.manual_seed(1)
    plain = edm.loss(net, x0, None)
    assert torch.allclose(losses[0], losses[1]) and torch.allclose(losses[2], plain)
    assert not torch.allclose(losses[0], plain)


def test_proposer_loss_reads_the_label_mask():
    model = ActionProposer(tiny_proposer())
    b = 4
    batch = {"history": torch.rand(b, 3, 8, 5, 26), "rtg": torch.full((b,), 50.0),
             "ego_actions": torch.randint(6, (b, 32))}
    results = []
    for mask in (None, torch.ones(b, 32, dtype=torch.bool), torch.arange(32).expand(b, 32) < 3):
        torch.manual_seed(0)
        results.append(model.loss(batch if mask is None else {**batch, "label_mask": mask}))
    assert torch.equal(results[0], results[1])                 # all labelled: the loss of expert data
    assert not torch.allclose(results[0], results[2])


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    tiny_workspace(tmp_path, monkeypatch, PARTNERS, "data")
    assert train_models.main(["--layout", "counter_circuit", "--model", "proposer", "--steps", "2",
                              "--data", "data", "--run-dir", "runs/p0"]) == 0
    return tmp_path


def test_dagger_round(workspace):
    learner = str(workspace / "ckpt" / "counter_circuit" / "proposer")
    cfg = DaggerConfig(expert="scripted_counter_passer", learner=learner, episodes_per_partner=2, horizon=60,
                       learner_min_steps=4, learner_max_steps=8, expert_steps=8)
    generate_dagger(cfg, workspace / "dagger1", partners=PARTNERS, progress=False)
    shards = sorted((workspace / "dagger1").glob("p*.npz"))
    with np.load(shards[0]) as z:
        expert, label, played = z["ego_expert"], z["ego_label"], z["ego_action"]
        assert expert.shape == (2, 60) and 0.2 < expert.mean() < 0.9
        assert (label != NO_LABEL).all()                       # the expert labels every state
        np.testing.assert_array_equal(label[expert], played[expert])
        assert json.loads(str(z["meta"]))["learner"]["dagger"]["expert_steps"] == 8
    doc = json.loads((workspace / "dagger1" / "dagger.json").read_text())
    assert len(doc["learner_sha256"]) == 64 and "dizco_agent.train_models" in doc["learner_command"]
    with pytest.raises(ValueError, match="another learner or schedule"):
        generate_dagger(replace(cfg, expert_steps=9), workspace / "dagger1", partners=PARTNERS, progress=False)

    windows = WindowDataset(workspace / "dagger1", horizon=32, history=4, expert_labels=True)
    assert len(windows) == 4 * 60                              # every step starts a window
    batch = windows.batch(np.arange(len(windows)))
    assert batch["label_mask"].all()
    e, t = np.divmod(np.arange(len(windows)), 60)
    np.testing.assert_array_equal(batch["ego_actions"][:, 0], windows._arrays["ego_label"][e, t])
    world = WindowDataset(workspace / "dagger1", horizon=32, history=0).batch(np.arange(len(windows)))
    np.testing.assert_array_equal(world["ego_actions"][:, 0], windows._arrays["ego_action"][e, t])   # played

    # Labels on the expert's own steps only: windows start there, and the plan's other steps are masked.
    own = replace(cfg, label_every_step=False)
    generate_dagger(own, workspace / "dagger_own", partners=PARTNERS, progress=False)
    steps = sum(np.load(f)["ego_expert"].sum() for f in sorted((workspace / "dagger_own").glob("p*.npz")))
    only_own = WindowDataset(workspace / "dagger_own", horizon=32, history=4, expert_labels=True)
    assert len(only_own) == steps
    mask = only_own.batch(np.arange(len(only_own)))["label_mask"]
    assert mask[:, 0].all() and not mask.all()
    assert WindowDataset(workspace / "data", expert_labels=True).batch(np.arange(50))["label_mask"].all()

    # The next round: both folders, fine-tuned from the learner; each folder keeps its own held-out split.
    args = ["--layout", "counter_circuit", "--model", "proposer", "--steps", "2", "--run-dir", "runs/p1",
            "--data", "data", str(workspace / "dagger1"), "--init", learner]
    assert train_models.main(args) == 0
    meta = json.loads((workspace / "ckpt" / "counter_circuit" / "proposer.json").read_text())
    assert "--init" in meta["command"] and "dagger1" in meta["command"]
    both = train_models.training_windows("counter_circuit", 32, 4, ["data", str(workspace / "dagger1")], True)
    alone = train_models.training_windows("counter_circuit", 32, 4, ["data"], True)
    assert both.num_episodes == alone.num_episodes + 2         # 4 DAgger episodes, 1 held out per partner
    assert train_models.main(["--layout", "counter_circuit", "--model", "world_model", "--steps", "1",
                              "--data", "data", "--run-dir", "runs/w"]) == 0
    wm = str(train_models.CHECKPOINTS / "counter_circuit" / "world_model")
    with pytest.raises(CheckpointError, match="is a 'world_model', not a 'proposer'"):
        train_models.main(args[:-3] + ["--init", wm, "--run-dir", "runs/p2"])
