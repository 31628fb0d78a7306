"""PPO on the batched engine: a tiny run improves over random; export, load and resume work."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from baselines import neural, ppo
from baselines.neural import CheckpointError, load_actor
from dizco_envs.sb3_vec import SelfPlayVecEnv


def _shaped_return(act, episodes=32, horizon=100, seed=0):
    env = SelfPlayVecEnv(episodes, horizon=horizon, shaped_coef=1.0)
    rng = np.random.default_rng(seed)
    obs = env.reset()
    total = 0.0
    for _ in range(horizon):
        obs, r, _, _ = env.step(act(obs, rng))
        total += r.sum()
    return total / env.num_envs


def test_ppo_smoke_improves_over_random(ppo_dirs):
    torch.manual_seed(0)
    cfg = ppo.PPOConfig(name="smoke", total_steps=240_000, num_kitchens=16, n_steps=100, batch_size=800,
                        learning_rate=3e-4, hidden=(64, 64), shaping_frac=10.0, horizon=100,
                        snapshots=(1.0,), checkpoint_every=10**9)
    stem = ppo.train(cfg)
    actor, meta = load_actor(stem, layout="counter_circuit")
    policy = neural.NeuralPolicy(actor, meta, stochastic=True, seed=0)
    random = _shaped_return(lambda obs, rng: rng.integers(6, size=len(obs)))
    trained = _shaped_return(lambda obs, rng: policy.act_batch(obs))
    assert trained > 2 * random + 0.5, (trained, random)
    assert meta.command.startswith("python -m baselines.ppo") and meta.config["total_steps"] == 240_000


def test_resume_continues_from_checkpoint(ppo_dirs):
    cfg = ppo.PPOConfig(name="resume", total_steps=2_000, num_kitchens=2, n_steps=50, batch_size=200,
                        hidden=(16,), snapshots=(1.0,), checkpoint_every=10**9)
    ppo.train(cfg)
    state = json.loads((ppo_dirs / "runs" / "counter_circuit" / "resume" / "state.json").read_text())
    assert state["timesteps"] >= 2_000
    ppo.train(replace(cfg, total_steps=4_000))
    state = json.loads((ppo_dirs / "runs" / "counter_circuit" / "resume" / "state.json").read_text())
    assert state["timesteps"] >= 4_000


def test_export_matches_sb3_policy(ppo_dirs):
    from stable_baselines3 import PPO
    cfg = ppo.PPOConfig(name="export", hidden=(32, 32))
    env = SelfPlayVecEnv(2)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=1)
    stem = ppo.export_actor(model, cfg, "final", {})
    actor, _ = load_actor(stem)
    obs = env.reset()
    with torch.no_grad():
        want = model.policy.get_distribution(torch.as_tensor(obs)).distribution.logits
        got = torch.log_softmax(actor(torch.as_tensor(obs)), -1)
    assert torch.allclose(want, got, atol=2e-2)   # fp16 weights


def test_init_from_starts_the_policy_at_a_shipped_actor(ppo_dirs):
    from stable_baselines3 import PPO
    env = SelfPlayVecEnv(2)
    source = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=1)
    with torch.no_grad():   # SB3 initialises the action head near zero: make the teacher's logits distinct
        source.policy.action_net.weight.normal_(0.0, 1.0)
    ppo.export_actor(source, ppo.PPOConfig(name="teacher", hidden=(32, 32)), "final", {})
    cfg = ppo.PPOConfig(name="student", hidden=(32, 32), init_from="teacher")
    fresh = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu", seed=2)
    obs = torch.as_tensor(env.reset())
    def logits(m):
        return m.policy.get_distribution(obs).distribution.logits.detach()
    assert not torch.allclose(logits(fresh), logits(source), atol=2e-2)
    ppo.init_actor_weights(fresh, cfg)
    assert torch.allclose(logits(fresh), logits(source), atol=2e-2)   # fp16 round trip
    with pytest.raises(CheckpointError, match="hidden"):
        ppo.init_actor_weights(fresh, replace(cfg, hidden=(64,)))


def test_checkpoint_errors(ppo_dirs):
    from stable_baselines3 import PPO
    cfg = ppo.PPOConfig(name="bad", hidden=(8,))
    model = PPO("MlpPolicy", SelfPlayVecEnv(1), policy_kwargs={"net_arch": [8]}, device="cpu")
    stem = ppo.export_actor(model, cfg, "final", {})
    with pytest.raises(CheckpointError, match="trained on layout 'counter_circuit', not 'multi_strategy'"):
        load_actor(stem, layout="multi_strategy")
    stem.with_suffix(".safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_actor(stem)
    with pytest.raises(CheckpointError, match="missing"):
        load_actor(stem.parent / "nothing_here")


@pytest.mark.parametrize("column", [ppo.UNIX_TIME, "wall_s"])
def test_wall_seconds_is_the_span_of_the_logs_clock(tmp_path, column):
    """The log's clock column is a Unix time; the recorded wall time is its last minus first row
    (logs written before the column was renamed read the same)."""
    log = tmp_path / "progress.csv"
    log.write_text(f"timesteps,mean_sparse_return,shaped_coef,{column}\n"
                   "100,0.0,1.0,1797000000.0\n200,5.0,0.5,1797000090.5\n")
    assert ppo.wall_seconds(log) == 90.5
    assert ppo.final_return(log) == 5.0
