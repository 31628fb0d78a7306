"""The model-free baseline of Fig. 6: SB3 PPO on vehicle_0 of the two-vehicle merge.

Trained only on N = 2 (vehicle 1 on the ramp half of the time, vehicle_0 on a random lane and
speed, a highway neighbour at 15..30 m/s: the scenes of the expert data) and
evaluated zero-shot on N = 2..8 like the world model. The observation is the Kinematics
(V, 7) block, whose size does not depend on N, so the same network runs on any road.
Hyper-parameters follow highway-env's SB3 PPO example (two 256-unit layers, lr 5e-4, gamma
0.8, batch 64, 10 epochs).

    python -m dizco_agent.driving.ppo --steps 100000 --out dizco_agent/driving/models/ppo_merge_n2.zip
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from baselines.config_cli import module_command
from dizco_envs import highway_merge_v0
from dizco_envs.atomic_file import atomic_write, atomic_write_json
from dizco_envs.highway.scenario import MergeConfig
from dizco_envs.highway_merge_v0 import HighwayMergeParallelEnv, agent_index

from .dataset import ExpertDataConfig

DEFAULT_PPO = Path(__file__).resolve().parent / "models" / "ppo_merge_n2.zip"


def train_ppo(out: str | Path, steps: int = 100_000, seed: int = 0, n_envs: int = 4, ramp_vehicle: float = 0.5,
              traffic_speed: tuple[float, float] = ExpertDataConfig.traffic_speed,
              target_speeds: tuple[float, ...] = ExpertDataConfig.target_speeds, progress: bool = True,
              chunk: int = 10_000, threads: int = 1,
              command: str = "python -m dizco_agent.driving.ppo"):
    """Train and save (``out``, an SB3 ``.zip``); returns the model.

    Resumable: every ``chunk`` env steps the model is written atomically to ``OUT.partial.zip``;
    a rerun with the same ``out`` continues from it (the rollout RNG then differs from an
    uninterrupted run, the schedule and step count do not), and the finished model replaces it.
    ``OUT.json`` beside it records the command, config, steps and final training return.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(threads)
    start = time.time()
    out = Path(out)
    partial = out.with_name(out.stem + ".partial.zip")
    vec = make_vec_env(lambda: highway_merge_v0.single_agent_env(n_vehicles=2, ramp_vehicle=ramp_vehicle,
                                                                 randomize_ego=True, traffic_speed=traffic_speed,
                                                                 target_speeds=target_speeds),
                       n_envs=n_envs, seed=seed)
    if partial.exists():
        model = PPO.load(str(partial), env=vec, device="cpu")
        print(f"resuming {partial} at {model.num_timesteps} env steps", file=sys.stderr)
    else:
        batch = 64
        model = PPO("MlpPolicy", vec, policy_kwargs={"net_arch": {"pi": [256, 256], "vf": [256, 256]}},
                    n_steps=batch * 12 // n_envs, batch_size=batch, n_epochs=10, learning_rate=5e-4, gamma=0.8,
                    seed=seed, device="cpu", verbose=0)
    try:                    # SB3's progress bar needs the optional ``rich`` package
        import rich  # noqa: F401
    except ImportError:
        progress = False
    while model.num_timesteps < steps:
        model.learn(total_timesteps=min(chunk, steps - model.num_timesteps), reset_num_timesteps=False,
                    progress_bar=progress)
        atomic_write(partial, lambda tmp: _save(model, tmp))
        print(f"{model.num_timesteps} env steps, mean episode return {_recent_return(model):.2f}"
              f" over the last {len(model.ep_info_buffer)} episodes", file=sys.stderr)
    atomic_write(out, lambda tmp: _save(model, tmp))
    partial.unlink(missing_ok=True)
    final = _recent_return(model)
    record = {"command": command,
              "config": {"steps": steps, "seed": seed, "n_envs": n_envs, "ramp_vehicle": ramp_vehicle,
                         "traffic_speed": list(traffic_speed), "target_speeds": list(target_speeds),
                         "n_vehicles": 2, "randomize_ego": True},
              "timesteps": int(model.num_timesteps), "final_mean_return": None if np.isnan(final) else round(final, 3),
              "wall_s_this_run": round(time.time() - start, 1)}
    atomic_write_json(out.with_suffix(".json"), record)
    return model


def _recent_return(model) -> float:
    """Mean return of SB3's buffer of recent episodes (NaN before the first one ends)."""
    returns = [info["r"] for info in model.ep_info_buffer]
    return float(np.mean(returns)) if returns else float("nan")


def _save(model, path: str) -> None:
    # a file object, not a path: SB3 appends ".zip" to a path that lacks it (the temp file does)
    with open(path, "wb") as f:
        model.save(f)


class PPODriver:
    """A saved PPO policy as a driver: ``act(env, agent)`` on the agent's Kinematics observation."""

    name = "ppo"

    def __init__(self, path: str | Path = DEFAULT_PPO):
        from stable_baselines3 import PPO
        if not Path(path).exists():
            raise FileNotFoundError(f"no PPO model at {path} (train one: python -m dizco_agent.driving.ppo)")
        self.model = PPO.load(str(path), device="cpu")

    def reset(self) -> None:
        pass

    def act(self, env: HighwayMergeParallelEnv, agent: str) -> int:
        obs = env.scenario.observe(agent_index(agent))
        if obs.shape != self.model.observation_space.shape:
            raise ValueError(f"PPO model observes {self.model.observation_space.shape}, the env gives {obs.shape} "
                             "(observed_vehicles must match training)")
        action, _ = self.model.predict(obs, deterministic=True)
        return int(np.asarray(action).item())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dizco_agent.driving.ppo", description="Train the PPO driving baseline.")
    p.add_argument("--out", default=str(DEFAULT_PPO), help="SB3 .zip to write")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--chunk", type=int, default=10_000, help="env steps between resumable checkpoints")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--target-speeds", type=float, nargs="+", default=list(ExpertDataConfig.target_speeds), metavar="V",
                   help="m/s grid of FASTER / SLOWER (merge-v0: 20 25 30)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.steps < 1:
        print("error: --steps must be positive", file=sys.stderr)
        return 2
    command = module_command("dizco_agent.driving.ppo", argv)
    try:
        MergeConfig(target_speeds=tuple(a.target_speeds))                       # validates the grid
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    train_ppo(a.out, a.steps, a.seed, a.n_envs, target_speeds=tuple(a.target_speeds), progress=not a.no_progress,
              chunk=a.chunk, threads=a.threads, command=command)
    print(f"saved {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
