"""The BC human models: the dataset, training, the shipped checkpoints and how BCPolicy acts.

Training runs on two games for a few epochs only, so the whole file stays well under 30 s.
"""
from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.bc import (
    CHECKPOINTS, BCConfig, BCPolicy, as_saved, build_dataset, is_evaluation_only, loss_and_accuracy, train_bc,
)
from baselines.evaluate import play_pair
from baselines.neural import ActorMeta, CheckpointError, MlpActor, load_actor
from dizco_envs.human_data import load_games
from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.featurize import featurize
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.state import EngineState
from dizco_envs.overcooked.state_dict import from_state_dict

LAYOUTS = ("counter_circuit", "multi_strategy")
NAMES = ("bc_train", "human_proxy")
FAST = BCConfig(epochs=3, seed=0)




@pytest.fixture(scope="module")
def two_games():
    return load_games("counter_circuit", "train")[:2]


@pytest.fixture(scope="module")
def data(two_games):
    return build_dataset(two_games)


def test_dataset_has_both_players_of_every_step(two_games, data):
    x, y = data
    steps = sum(g.num_steps for g in two_games)
    assert x.shape == (2 * steps, 96) and y.shape == (2 * steps,)
    assert x.dtype == np.float32 and set(np.unique(y)) <= set(range(6))
    g = two_games[0]
    layout = load_layout("counter_circuit")
    t = 37
    feats = featurize(layout, from_state_dict(layout, g.states[t]))[0]
    np.testing.assert_array_equal(x[2 * t:2 * t + 2], feats)          # rows: player 0, player 1
    np.testing.assert_array_equal(y[2 * t:2 * t + 2], g.joint_actions[t])


def test_training_lowers_the_loss_and_beats_chance(data):
    x, y = data
    res = train_bc(FAST, x, y, progress=False)
    assert len(res.history) == FAST.epochs and 1 <= res.best_epoch <= FAST.epochs
    best = res.history[res.best_epoch - 1]
    assert best["train_loss"] < res.initial_loss - 0.3
    assert best["val_loss"] < res.initial_loss - 0.3
    assert best["val_acc"] > 1 / 6 + 0.15
    assert res.num_train + res.num_val == len(y) and abs(res.num_val - 0.15 * len(y)) <= 1
    # The returned weights are the best epoch's, not the last one's.
    assert loss_and_accuracy(res.actor, x, y)[0] == pytest.approx(
        (best["train_loss"] * res.num_train + best["val_loss"] * res.num_val) / len(y), rel=1e-4)


def test_training_is_deterministic_given_a_seed(data):
    x, y = data[0][:1200], data[1][:1200]
    cfg = dataclasses.replace(FAST, epochs=2)
    a, b = (train_bc(cfg, x, y, progress=False).actor.state_dict() for _ in range(2))
    c = train_bc(dataclasses.replace(cfg, seed=1), x, y, progress=False).actor.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("name", NAMES)
def test_shipped_checkpoints_load_for_their_layout(layout, name):
    actor, meta = load_actor(CHECKPOINTS / layout / name, layout=layout)
    assert (meta.kind, meta.obs_type, meta.obs_shape, meta.hidden, meta.activation) == \
        ("bc", "featurized", (96,), (64, 64), "relu")
    assert meta.config["split"] == {"bc_train": "train", "human_proxy": "test"}[name]
    assert meta.command.startswith("python -m baselines.bc")
    for key in ("train_accuracy", "val_accuracy", "held_out_accuracy", "epochs", "samples"):
        assert key in meta.stats
    assert meta.stats["val_accuracy"] > 0.4 and meta.stats["held_out_accuracy"] > 0.4
    assert ("transfer" in meta.stats) == (layout != "counter_circuit")
    assert is_evaluation_only(meta) == (name == "human_proxy")
    other = next(lay for lay in LAYOUTS if lay != layout)
    with pytest.raises(CheckpointError, match="trained on layout"):
        load_actor(CHECKPOINTS / layout / name, layout=other)


def test_the_layout_copies_hold_the_same_network():
    a, _ = load_actor(CHECKPOINTS / "counter_circuit" / "human_proxy")
    b, _ = load_actor(CHECKPOINTS / "multi_strategy" / "human_proxy")
    assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_corrupt_weights_file_raises_checkpoint_error(tmp_path: Path, damage: str):
    for suffix in (".json", ".safetensors"):
        shutil.copy(CHECKPOINTS / "counter_circuit" / f"bc_train{suffix}", tmp_path / f"bc_train{suffix}")
    weights = tmp_path / "bc_train.safetensors"
    blob = weights.read_bytes()
    weights.write_bytes(b"\x00\xffnot a safetensors file" * 40 if damage == "garbage" else blob[:len(blob) // 2])
    with pytest.raises(CheckpointError):
        load_actor(tmp_path / "bc_train", layout="counter_circuit")


def _observations(layout: str, k: int) -> np.ndarray:
    lay = load_layout(layout)
    return featurize(lay, EngineState.initial(lay, k))[:, 0]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_bc_policy_acts_validly_and_rejects_wrong_shapes(layout):
    policy = BCPolicy.load(layout, "human_proxy", seed=0)
    obs = _observations(layout, 5)
    actions = policy.act_batch(obs)
    assert actions.shape == (5,) and actions.dtype.kind == "i" and np.all((actions >= 0) & (actions < 6))
    policy.reset()
    assert 0 <= policy.act(obs[0]) < 6
    with pytest.raises(ValueError, match=r"expected a featurized observation of shape \(96,\)"):
        policy.act_batch(np.zeros((3, 95), np.float32))
    with pytest.raises(ValueError, match=r"shape \(96,\)"):
        policy.act(np.zeros((8, 5, 26), np.float32))


def test_bc_policy_refuses_a_non_featurized_actor():
    meta = ActorMeta("ppo", "counter_circuit", "lossless", (8, 5, 26), (8,), "tanh", "ppo")
    with pytest.raises(CheckpointError, match="featurized"):
        BCPolicy(MlpActor(8 * 5 * 26, (8,)), meta)


def test_bc_play_is_deterministic_given_a_seed():
    def actions(seed: int) -> np.ndarray:
        return BCPolicy.load("counter_circuit", "bc_train", seed=seed).act_batch(_observations("counter_circuit", 64))

    def returns(seed: int) -> tuple[float, ...]:
        a, b = BCPolicy.load("counter_circuit", "bc_train"), BCPolicy.load("counter_circuit", "human_proxy")
        return play_pair("counter_circuit", a, b, episodes=2, seed=seed, horizon=200).returns

    np.testing.assert_array_equal(actions(3), actions(3))
    assert not np.array_equal(actions(3), actions(4))
    assert returns(3) == returns(3)


def _stay_lover() -> BCPolicy:
    """A net that always prefers STAY, then EAST: the unstuck rule is then easy to see."""
    actor = MlpActor(96, (4,), activation="relu")
    with torch.no_grad():
        actor.head.weight.zero_()
        actor.head.bias.copy_(torch.tensor([0.0, 0.0, 1.0, 0.0, 10.0, 0.0]))
    meta = ActorMeta("stay", "counter_circuit", "featurized", (96,), (4,), "relu", "bc")
    return BCPolicy(as_saved(actor), meta, stochastic=False)


def test_unstuck_removes_the_last_actions_of_a_player_that_has_not_moved():
    policy = _stay_lover()
    still = _observations("counter_circuit", 2)
    moving = still.copy()
    seq = []
    for t in range(6):
        moving[1, 94] = t % 2 + 1              # row 1's own x changes every step: never stuck
        seq.append(policy.act_batch(np.where(np.arange(2)[:, None] == 0, still, moving)))
    seq = np.array(seq)
    stay, east = int(Action.STAY), int(Action.EAST)
    # Row 0: a full history (4 steps) is needed; then STAY, its last 3 actions, is ruled out.
    assert seq[:4, 0].tolist() == [stay] * 4 and seq[4, 0] == east
    assert seq[5, 0] not in (stay, east)       # now STAY and EAST are both among the last 3
    assert seq[:, 1].tolist() == [stay] * 6
    policy.reset_rows(np.array([0]))           # kitchen 0 restarted: its history is gone, row 1's kept
    assert policy.act_batch(still)[0] == stay
    policy.reset()
    policy.reset_rows(np.array([0]))           # harmless before any step
    assert [int(policy.act_batch(still[:1])[0]) for _ in range(5)] == [stay] * 4 + [east]
    off = _stay_lover()
    off.unstuck = False
    assert [int(off.act_batch(still[:1])[0]) for _ in range(6)] == [stay] * 6
