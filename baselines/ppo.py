"""PPO for Overcooked with Stable-Baselines3 on the batched engine, readable top to bottom.

    python -m baselines.ppo --layout counter_circuit --seed 0 --name sp_s0
    python -m baselines.ppo --layout counter_circuit --partners fcp_pool --name fcp

Self-play (no ``--partners``) puts both seats of every kitchen in the vector (one shared policy).
With ``--partners P`` the learner plays one seat (alternating each episode) against partners
drawn, per kitchen and episode, from the population P (``baselines.populations``).
The standard shaped reward is annealed linearly to 0 over ``shaping_frac`` of training.

Resumable: the SB3 model and progress are saved atomically to ``runs/<layout>/<name>/`` every
``checkpoint_every`` steps; rerunning the same command continues from there. Actors are
exported to ``baselines/checkpoints/<layout>/`` at the fractions in ``snapshots`` (FCP uses
init / mid / final), each recording the command and config that made it.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from dizco_envs.sb3_vec import PartnerVecEnv, SelfPlayVecEnv

from . import config_cli
from .neural import ActorMeta, MlpActor, save_actor

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
RUNS = Path("runs")
# The progress log's clock column: seconds since the epoch when the rollout ended (not elapsed
# time, which ``wall_seconds`` derives). Logs before the rename called it "wall_s".
UNIX_TIME = "unix_time"


@dataclass(frozen=True)
class PPOConfig:
    layout: str = "counter_circuit"
    name: str = "sp_s0"
    seed: int = 0
    partners: str = ""                 # population name; empty = self-play
    entropy_pool: str = ""             # MEP stage 1: population whose mean policy the bonus is against
    entropy_alpha: float = 0.01        # MEP population-entropy coefficient
    # MEP stage 1: the bonus weight rises 0 -> entropy_alpha as the shaped reward anneals out, so a
    # member learns to cook before it is paid to differ from the members that already do.
    entropy_ramp: bool = False
    # MEP stage 1 trained jointly (baselines.mep_joint): the members, this one included, that learn
    # together in rounds of round_steps samples, each rewarded against all members' current policies.
    entropy_peers: tuple[str, ...] = ()
    round_steps: int = 500_000
    prioritized_beta: float = 0.0      # MEP stage 2: > 0 samples partners by rank(1/return)**beta
    xp_min_pool: str = ""              # CoMeDi: earlier members whose cross-play score is minimised
    xp_coef: float = 0.5               # CoMeDi cross-play penalty weight
    total_steps: int = 2_000_000       # learner samples (self-play: 2 per kitchen step)
    horizon: int = 400
    num_kitchens: int = 32
    n_steps: int = 200                 # rollout length per slot (half an episode)
    batch_size: int = 3200
    n_epochs: int = 4
    learning_rate: float = 5e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    hidden: tuple[int, ...] = (128, 128)
    shaping_frac: float = 0.5          # shaped-reward weight goes 1 -> 0 over this fraction
    snapshots: tuple[float, ...] = (0.0, 0.5, 1.0)
    checkpoint_every: int = 200_000
    torch_threads: int = 1
    init_from: str = ""                # shipped actor whose weights start the policy (value net starts fresh)
    kind: str = "ppo"


def export_actor(model: PPO, cfg: PPOConfig, tag: str, stats: dict, stem: Path | None = None) -> Path:
    """Copy the SB3 policy's actor (flatten -> policy MLP -> action head) into a shippable MlpActor.

    ``stem``: write there instead of the shipped checkpoints (a joint MEP member's round snapshot).
    """
    obs_shape = tuple(model.observation_space.shape)
    actor = MlpActor(int(np.prod(obs_shape)), cfg.hidden, activation="tanh")
    with torch.no_grad():
        for sb3, ours in _paired_layers(model, actor):
            ours.weight.copy_(sb3.weight)
            ours.bias.copy_(sb3.bias)
    name = cfg.name if tag == "final" else f"{cfg.name}_{tag}"
    meta = ActorMeta(name=name, layout=cfg.layout, obs_type="lossless", obs_shape=obs_shape, hidden=cfg.hidden,
                     activation="tanh", kind=cfg.kind, command=command_line(cfg),
                     config=asdict(cfg), stats=stats)
    stem = CHECKPOINTS / cfg.layout / name if stem is None else stem
    save_actor(actor, meta, stem)
    return stem


def init_actor_weights(model: PPO, cfg: PPOConfig) -> None:
    """Start the SB3 policy from the shipped actor ``cfg.init_from`` (the inverse of ``export_actor``).

    A warm start lets a best response keep a competent policy's skills while it adapts to a new
    partner pool; the critic is left at its random init and learns from the first rollouts.
    """
    from .neural import CheckpointError, load_actor
    actor, meta = load_actor(CHECKPOINTS / cfg.layout / cfg.init_from, layout=cfg.layout)
    if tuple(meta.hidden) != tuple(cfg.hidden) or tuple(meta.obs_shape) != tuple(model.observation_space.shape):
        raise CheckpointError(f"--init-from {cfg.init_from!r} has hidden {tuple(meta.hidden)} / "
                              f"obs {tuple(meta.obs_shape)}; "
                              f"this run has hidden {tuple(cfg.hidden)} / obs {tuple(model.observation_space.shape)}")
    with torch.no_grad():
        for sb3, ours in _paired_layers(model, actor):
            sb3.weight.copy_(ours.weight.float())
            sb3.bias.copy_(ours.bias.float())


def _paired_layers(model: PPO, actor: MlpActor) -> list[tuple[torch.nn.Linear, torch.nn.Linear]]:
    """(SB3 layer, MlpActor layer) pairs: the policy MLP's linears, then the action head."""
    policy = model.policy
    sb3 = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [policy.action_net]
    ours = [m for m in actor.body if isinstance(m, torch.nn.Linear)] + [actor.head]
    return list(zip(sb3, ours))


def command_line(cfg: PPOConfig) -> str:
    return config_cli.command_line(["python", "-m", "baselines.ppo"], cfg, always=("layout", "name"))


class Progress(BaseCallback):
    """Anneals shaping, logs episode returns, checkpoints, and exports snapshots."""

    def __init__(self, cfg: PPOConfig, run_dir: Path, done_snapshots: set[str]):
        super().__init__()
        self.cfg, self.run_dir, self.done_snapshots = cfg, run_dir, done_snapshots
        self.returns: list[float] = []
        self.last_ckpt = 0
        self.log = run_dir / "progress.csv"
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm
        self.bar = tqdm(total=self.cfg.total_steps, initial=self.num_timesteps, unit="step",
                        desc=f"{self.cfg.layout}/{self.cfg.name}", mininterval=5)
        self.last_ckpt = self.num_timesteps

    def _on_step(self) -> bool:
        t = self.num_timesteps
        frac = t / self.cfg.total_steps
        self.training_env.set_attr("shaped_coef", max(0.0, 1.0 - frac / max(self.cfg.shaping_frac, 1e-9)))
        infos = self.locals["infos"]
        for info in infos:
            if "episode" in info:
                self.returns.append(info["episode"]["r"])
        partner = getattr(self.training_env, "partner", None)
        if hasattr(partner, "record") and any("episode" in i for i in infos):
            done = np.array(["episode" in i for i in infos])
            partner.record(np.array([i.get("episode", {}).get("r", 0.0) for i in infos]), done)
        self.bar.update(t - self.bar.n)
        for f in self.cfg.snapshots:
            tag = {0.0: "init", 1.0: "final"}.get(f, "mid" if f == 0.5 else f"p{int(f * 100)}")
            if tag not in self.done_snapshots and frac >= f and tag != "final":
                export_actor(self.model, self.cfg, tag, {"timesteps": t, "mean_return": self.mean_return()})
                self.done_snapshots.add(tag)
        if t - self.last_ckpt >= self.cfg.checkpoint_every:
            self.save()
        return True

    def mean_return(self) -> float:
        # Self-play reports each episode once per seat; the mean is unaffected.
        return float(np.mean(self.returns[-64:])) if self.returns else 0.0

    def _on_rollout_end(self) -> None:
        partner = getattr(self.training_env, "partner", None)
        if hasattr(partner, "update_weights"):
            partner.update_weights()
        new_file = not self.log.exists()
        with self.log.open("a", newline="") as f:
            w = csv.writer(f)
            if new_file:
                w.writerow(["timesteps", "mean_sparse_return", "shaped_coef", UNIX_TIME])
            w.writerow([self.num_timesteps, round(self.mean_return(), 3),
                        round(self.training_env.get_attr("shaped_coef")[0], 4), round(time.time(), 1)])

    def save(self) -> None:
        tmp = self.run_dir / "model.tmp.zip"
        self.model.save(tmp)
        os.replace(tmp, self.run_dir / "model.zip")
        state = {"timesteps": self.num_timesteps, "snapshots": sorted(self.done_snapshots)}
        (self.run_dir / "state.tmp.json").write_text(json.dumps(state))
        os.replace(self.run_dir / "state.tmp.json", self.run_dir / "state.json")
        self.last_ckpt = self.num_timesteps

    def _on_training_end(self) -> None:
        self.bar.close()


def make_env(cfg: PPOConfig, entropy_members: list | None = None):
    """The training VecEnv of ``cfg``; ``entropy_members``: a joint MEP member's peers this round."""
    from .populations import load_population_partner, pool_members
    if cfg.xp_min_pool:
        from .comedi import CrossPlayMinVecEnv
        earlier = pool_members(cfg.xp_min_pool, cfg.layout, before=cfg.name)
        return CrossPlayMinVecEnv(cfg.num_kitchens, earlier, layout=cfg.layout, horizon=cfg.horizon,
                                  xp_coef=cfg.xp_coef, seed=cfg.seed)
    if not cfg.partners:
        env = SelfPlayVecEnv(cfg.num_kitchens, layout=cfg.layout, horizon=cfg.horizon)
        if cfg.entropy_pool or cfg.entropy_peers:
            from .mep import PopulationEntropyBonus
            if cfg.entropy_peers:
                if entropy_members is None:
                    raise ValueError("a joint MEP member (--entropy-peers) trains through baselines.mep_joint")
                members = entropy_members
            else:
                members = pool_members(cfg.entropy_pool, cfg.layout, before=cfg.name)
            return PopulationEntropyBonus(env, members, cfg.entropy_alpha, ramp=cfg.entropy_ramp)
        return env
    if cfg.partners in ("gamma_vae", "gamma_vae_ha"):   # GAMMA: partners sampled from the generative model
        from .gamma_policy import load_gamma_partner
        partner = load_gamma_partner(cfg.partners, cfg.layout, cfg.num_kitchens, seed=cfg.seed)
    elif cfg.prioritized_beta > 0:
        from .mep import PrioritizedPartner
        partner = PrioritizedPartner(pool_members(cfg.partners, cfg.layout), cfg.num_kitchens, seed=cfg.seed,
                                     beta=cfg.prioritized_beta)
    else:
        partner = load_population_partner(cfg.partners, cfg.layout, cfg.num_kitchens, seed=cfg.seed)
    return PartnerVecEnv(cfg.num_kitchens, partner=partner, layout=cfg.layout, horizon=cfg.horizon)


def train(cfg: PPOConfig, until: int | None = None, entropy_members: list | None = None,
          current: Path | None = None, workers: int = 1) -> Path:
    """Train (or resume) ``cfg`` and export its final actor.

    A joint MEP member (``entropy_peers``) trains its whole population (``baselines.mep_joint``,
    ``workers`` processes), which calls back here one member and round at a time: ``until`` stops
    at that many samples, ``entropy_members`` are the peers, and the actor is written to ``current``.
    """
    if cfg.entropy_pool and cfg.entropy_peers:
        raise ValueError("--entropy-pool (members trained in order) and --entropy-peers (trained jointly) "
                         "exclude each other")
    if cfg.entropy_peers and until is None:
        from .mep_joint import train_jointly
        return train_jointly(cfg, workers=workers)
    torch.set_num_threads(cfg.torch_threads)
    run_dir = RUNS / cfg.layout / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    env = make_env(cfg, entropy_members)
    done: set[str] = set()
    if (run_dir / "model.zip").exists() and (run_dir / "state.json").exists():
        state = json.loads((run_dir / "state.json").read_text())
        model = PPO.load(run_dir / "model.zip", env=env, device="cpu")
        done = set(state["snapshots"])
        print(f"resuming {cfg.name} at {model.num_timesteps} steps")
    else:
        model = PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                    learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                    clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, seed=cfg.seed,
                    policy_kwargs={"net_arch": list(cfg.hidden)}, device="cpu", verbose=0)
        if cfg.init_from:
            init_actor_weights(model, cfg)
    if hasattr(env, "set_learner"):
        env.set_learner(model.policy)
    callback = Progress(cfg, run_dir, done)
    callback.init_callback(model)   # so saving works even when nothing is left to train
    target = cfg.total_steps if until is None else min(until, cfg.total_steps)
    remaining = target - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=callback, reset_num_timesteps=False)
    callback.save()
    if model.num_timesteps < cfg.total_steps:
        return _export_current(model, cfg, current) if current is not None else run_dir
    if (run_dir / "progress.csv").exists():
        # The learning curve ships beside the checkpoint: runs/ is scratch space, not shipped.
        curves = CHECKPOINTS / cfg.layout / "curves"
        curves.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run_dir / "progress.csv", curves / f"{cfg.name}.csv")
        plot_curve(run_dir / "progress.csv", curves / f"{cfg.name}.png", cfg.name)
    stem = export_actor(model, cfg, "final", {"timesteps": model.num_timesteps,
                                              "mean_return": final_return(run_dir / "progress.csv"),
                                              "wall_s": wall_seconds(run_dir / "progress.csv")})
    if current is not None:
        _export_current(model, cfg, current)   # last: its existence marks the round (and run) done
    return stem


def _export_current(model: PPO, cfg: PPOConfig, stem: Path) -> Path:
    return export_actor(model, cfg, "current", {"timesteps": model.num_timesteps}, stem=stem)


def final_return(csv_path: Path) -> float | None:
    """The last logged mean episode return (what the learning curve ends at)."""
    if not csv_path.exists():
        return None
    rows = list(csv.DictReader(csv_path.open()))
    return float(rows[-1]["mean_sparse_return"]) if rows else None


def wall_seconds(csv_path: Path) -> float | None:
    """Training wall time from the progress log (first to last rollout; pauses between resumes count)."""
    if not csv_path.exists():
        return None
    rows = list(csv.DictReader(csv_path.open()))
    if len(rows) < 2:
        return 0.0
    column = UNIX_TIME if UNIX_TIME in rows[0] else "wall_s"    # logs written before the rename
    return round(float(rows[-1][column]) - float(rows[0][column]), 1)


def plot_curve(csv_path: Path, png: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = list(csv.DictReader(csv_path.open()))
    t = [int(r["timesteps"]) for r in rows]
    r = [float(r["mean_sparse_return"]) for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(t, r)
    ax.set_xlabel("learner samples")
    ax.set_ylabel("episode sparse return")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    config_cli.add_flags(parser, PPOConfig)
    return parser


def parse_args(argv: list[str] | None = None) -> PPOConfig:
    return config_cli.from_args(PPOConfig, _parser().parse_args(argv))


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    # Not a config field: how many processes train a joint MEP population's members of a round.
    parser.add_argument("--workers", type=int, default=1,
                        help="processes for the members of a round of a jointly trained MEP population")
    args = parser.parse_args(argv)
    stem = train(config_cli.from_args(PPOConfig, args), workers=args.workers)
    print(f"exported {stem}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
