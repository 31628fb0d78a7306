"""GAMMA-style baseline (Liang et al. 2024): a generative partner model, and partners sampled from it.

    python -m baselines.gamma data --layout counter_circuit          # chunks -> runs/<layout>/gamma/
    python -m baselines.gamma train --layout counter_circuit         # -> checkpoints/<layout>/gamma_vae.*
    python -m baselines.gamma train --layout counter_circuit --ha    # -> checkpoints/<layout>/gamma_vae_ha.*
    python -m baselines.gamma probe --layout counter_circuit         # CE and policy entropy, posterior vs prior z

The model is a VAE over 100-step chunks of one player's play (``gamma_data``): the encoder maps
each (lossless observation, one-hot action) pair through an MLP, mean-pools over the chunk and
gives (mu, logvar) of a latent z; the decoder is a policy pi(a | obs, z). The loss is action
cross-entropy per step plus beta * KL per chunk, beta warmed up from 0 so the decoder learns to
use z before the prior pulls the posteriors together (against posterior collapse).

GAMMA draws z ~ N(0, I) for every partner episode. GAMMA-HA fine-tunes the model on human TRAIN
chunks mixed 50/50 with population chunks and draws z from the aggregated posterior of those
human chunks (a stored chunk posterior picked at random, then sampled), steering partners
towards human-like play. Multi-Strategy has no human data, so there HA means the chunks of
human-like training partners (``--ha-stand-ins``: by default bc_train and the scripted styles;
the shipped model uses bc_train alone, the BC of the human train games, because with the scripted
styles' 688 of 800 chunks its cooperator scored 0 with bc_train), and the metadata says so.

Cooperators are ordinary PPO runs against ``gamma_policy.load_gamma_partner`` (families ``gamma``, ``gamma_ha``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from dizco_envs.atomic_file import atomic_write, atomic_write_json
from dizco_envs.human_data import HUMAN_LAYOUT_NAMES
from dizco_envs.overcooked.constants import NUM_ACTIONS
from dizco_envs.overcooked.layouts import load_layout

from . import config_cli
from . import gamma_data as gd
from .neural import CheckpointError

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
NAMES = ("gamma_vae", "gamma_vae_ha")
KIND = "gamma_vae"
FORMAT_VERSION = 1
# Fields that may change between a run and its resumption (they do not change the result).
RESUMABLE_CHANGES = ("steps", "ha_steps", "checkpoint_every", "eval_every", "torch_threads")


@dataclass(frozen=True)
class GammaVAEConfig:
    """Everything that determines a GAMMA VAE (the data aside); sized for < 10 CPU minutes."""

    layout: str = "counter_circuit"
    ha: bool = False                # fine-tune gamma_vae into gamma_vae_ha
    latent_dim: int = 8
    hidden: int = 256               # decoder width
    enc_hidden: int = 128           # per-step encoder width
    beta: float = 0.01              # KL per chunk vs mean per-step CE: 1 / chunk_len = the plain ELBO
    kl_warmup_frac: float = 0.25    # beta ramps 0 -> beta over this share of steps (base run only)
    steps: int = 4000               # base run gradient steps (~0.06 s each on one core)
    ha_steps: int = 1000            # HA fine-tuning steps, from the gamma_vae checkpoint
    batch_chunks: int = 16
    lr: float = 1e-3
    ha_lr: float = 3e-4
    human_frac: float = 0.5         # HA: share of each batch from human (or human-like) chunks
    # HA on a layout without human data: the training partners whose chunks stand in for human
    # ones; empty = every human-like partner (bc_train and the scripted styles).
    ha_stand_ins: tuple[str, ...] = ()
    val_frac: float = 0.1
    seed: int = 0
    eval_every: int = 200
    checkpoint_every: int = 500
    torch_threads: int = 1

    @property
    def name(self) -> str:
        return NAMES[int(self.ha)]


class GammaVAE(nn.Module):
    """Chunk encoder q(z | chunk) and latent-conditioned policy decoder pi(a | obs, z)."""

    def __init__(self, obs_shape: tuple[int, ...], latent_dim: int = 8, hidden: int = 256, enc_hidden: int = 128):
        super().__init__()
        self.obs_shape, self.latent_dim = tuple(obs_shape), latent_dim
        obs_dim = int(np.prod(obs_shape))
        self.enc_step = nn.Sequential(nn.Linear(obs_dim + NUM_ACTIONS, enc_hidden), nn.ReLU(),
                                      nn.Linear(enc_hidden, enc_hidden), nn.ReLU())
        self.enc_out = nn.Linear(enc_hidden, 2 * latent_dim)
        # z enters the decoder at the input and again at the hidden layer, so the 8 latent
        # inputs are not drowned by the ~1,000 observation inputs.
        self.dec_in = nn.Linear(obs_dim + latent_dim, hidden)
        self.dec_mid = nn.Linear(hidden + latent_dim, hidden)
        self.dec_head = nn.Linear(hidden, NUM_ACTIONS)

    def encode(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, L, *obs_shape), (B, L) -> mu, logvar (B, latent_dim)."""
        b, length = actions.shape
        x = torch.cat([obs.reshape(b, length, -1), F.one_hot(actions.long(), NUM_ACTIONS).float()], -1)
        mu, logvar = self.enc_out(self.enc_step(x).mean(1)).chunk(2, -1)
        return mu, logvar.clamp(-8.0, 4.0)

    def logits(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(N, *obs_shape), (N, latent_dim) -> (N, 6) action logits."""
        h = torch.relu(self.dec_in(torch.cat([obs.reshape(obs.shape[0], -1), z], -1)))
        h = torch.relu(self.dec_mid(torch.cat([h, z], -1)))
        return self.dec_head(h)

    def chunk_logits(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(B, L, *obs_shape), (B, latent_dim) -> (B * L, 6) logits, one z per chunk."""
        b, length = obs.shape[:2]
        return self.logits(obs.reshape(b * length, *self.obs_shape), z.repeat_interleave(length, 0))

    def chunk_ce(self, obs: torch.Tensor, actions: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean per-step action cross-entropy of chunks given one z per chunk."""
        return F.cross_entropy(self.chunk_logits(obs, z), actions.reshape(-1).long())


def kl_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(q || N(0, I)) per chunk (summed over latent dims), averaged over chunks."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1).mean()


def vae_loss(model: GammaVAE, obs: torch.Tensor, actions: torch.Tensor, beta: float
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, cross-entropy, KL) of a batch of chunks, with a reparameterized z sample."""
    mu, logvar = model.encode(obs, actions)
    z = mu + (0.5 * logvar).exp() * torch.randn_like(mu)
    ce, kl = model.chunk_ce(obs, actions, z), kl_standard_normal(mu, logvar)
    return ce + beta * kl, ce, kl


def _tensors(chunks: gd.Chunks, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(chunks.obs[idx]).float(), torch.from_numpy(chunks.actions[idx].astype(np.int64))


@torch.no_grad()
def posteriors(model: GammaVAE, chunks: gd.Chunks, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(N, d) posterior means and standard deviations of every chunk."""
    mus, stds = [], []
    for i in range(0, len(chunks), batch):
        mu, logvar = model.encode(*_tensors(chunks, np.arange(i, min(i + batch, len(chunks)))))
        mus.append(mu.numpy())
        stds.append((0.5 * logvar).exp().numpy())
    return np.concatenate(mus), np.concatenate(stds)


def policy_entropy(logits: torch.Tensor) -> torch.Tensor:
    """Mean entropy (nats) of the action distributions given by (N, 6) logits."""
    logp = torch.log_softmax(logits, -1)
    return -(logp.exp() * logp).sum(-1).mean()


@torch.no_grad()
def evaluate(model: GammaVAE, chunks: gd.Chunks, seed: int = 0, batch: int = 64) -> dict[str, float]:
    """Cross-entropy with the posterior mean and with a prior sample (the gap = what z carries), KL,
    and the decoded policy's entropy with each (log 6 = 1.79 nats would be a uniform policy: a high
    prior CE with a low prior entropy means a prior z decodes a confident player, just another one)."""
    g = torch.Generator().manual_seed(seed)
    sums = dict.fromkeys(("ce_posterior", "ce_prior", "kl", "entropy_posterior", "entropy_prior"), 0.0)
    for i in range(0, len(chunks), batch):
        idx = np.arange(i, min(i + batch, len(chunks)))
        obs, act = _tensors(chunks, idx)
        mu, logvar = model.encode(obs, act)
        w = len(idx) / len(chunks)
        sums["kl"] += w * float(kl_standard_normal(mu, logvar))
        for which, z in (("posterior", mu), ("prior", torch.randn(mu.shape, generator=g))):
            logits = model.chunk_logits(obs, z)     # one decoder pass gives both figures
            sums[f"ce_{which}"] += w * float(F.cross_entropy(logits, act.reshape(-1).long()))
            sums[f"entropy_{which}"] += w * float(policy_entropy(logits))
    return {k: round(v, 4) for k, v in sums.items()}


def probe(layout: str, chunks_path: str | None = None, seed: int = 0) -> dict[str, dict[str, float]]:
    """``evaluate`` of each shipped VAE of ``layout`` on one chunk set: the human TRAIN chunks where
    the layout has human games (cut from the shipped games), else a chunk file made by ``data``."""
    if chunks_path is not None:
        chunks = gd.load_chunks(chunks_path, layout)
    elif layout in HUMAN_LAYOUT_NAMES:
        chunks = gd.human_chunks(layout)
    else:
        raise ValueError(f"{layout!r} has no human games; pass --chunks PATH (e.g. the population chunks of "
                         f"python -m baselines.gamma data --layout {layout})")
    return {name: evaluate(load_vae(CHECKPOINTS / layout / name, layout=layout)[0], chunks, seed)
            for name in NAMES if (CHECKPOINTS / layout / f"{name}.safetensors").exists()}


# ----------------------------------------------------------------------------- checkpoints
def save_vae(model: GammaVAE, meta: dict[str, Any], stem: Path, bank: tuple[np.ndarray, np.ndarray] | None) -> Path:
    """fp16 safetensors (weights, and the HA posterior bank) + JSON metadata, each written atomically."""
    tensors = {k: v.detach().to(torch.float16).contiguous() for k, v in model.state_dict().items()}
    if bank is not None:
        tensors["z_bank_mu"] = torch.from_numpy(bank[0]).to(torch.float16)
        tensors["z_bank_std"] = torch.from_numpy(bank[1]).to(torch.float16)
    stem = Path(stem)
    atomic_write(stem.with_suffix(".safetensors"), lambda p: save_file(tensors, p))
    atomic_write_json(stem.with_suffix(".json"), meta, default=list)
    return stem


def load_vae(
    stem: Path, layout: str | None = None,
) -> tuple[GammaVAE, dict[str, Any], tuple[np.ndarray, np.ndarray] | None]:
    """(model, metadata, posterior bank or None); CheckpointError names what is wrong."""
    stem = Path(stem)
    meta_path, weights_path = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
    if not meta_path.exists() or not weights_path.exists():
        raise CheckpointError(f"checkpoint {stem.name!r} is missing {meta_path.name} or {weights_path.name}; "
                              f"build it with python -m baselines.gamma train --layout {layout or '<layout>'}"
                              f"{' --ha' if stem.name.endswith('_ha') else ''}")
    try:
        meta = json.loads(meta_path.read_text())
        kind, fmt, cfg = meta["kind"], meta["format_version"], meta["config"]
        obs_shape = tuple(meta["obs_shape"])
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint {stem.name!r}: unreadable metadata ({e})") from None
    if kind != KIND or fmt != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {stem.name!r} is a {kind!r} v{fmt}, not a {KIND!r} v{FORMAT_VERSION}")
    if layout is not None:
        if meta.get("layout") != layout:
            raise CheckpointError(f"checkpoint {stem.name!r} was trained on layout {meta.get('layout')!r}, "
                                  f"not {layout!r}")
        lay = load_layout(layout)
        if obs_shape[:2] != (lay.width, lay.height):
            raise CheckpointError(f"checkpoint {stem.name!r} expects observations {obs_shape}, "
                                  f"which do not fit {layout!r}")
    model = GammaVAE(obs_shape, cfg["latent_dim"], cfg["hidden"], cfg["enc_hidden"])
    try:
        state = {k: v.float() for k, v in load_file(str(weights_path)).items()}
        bank = (state.pop("z_bank_mu").numpy(), state.pop("z_bank_std").numpy()) if "z_bank_mu" in state else None
        model.load_state_dict(state)
    except Exception as e:   # safetensors raises several types on corrupt files
        raise CheckpointError(f"checkpoint {stem.name!r}: weights do not match its metadata "
                              f"or are corrupt ({e})") from None
    model.eval()
    return model, meta, bank


# ----------------------------------------------------------------------------- training
def command_line(prog: str, cfg: Any) -> str:
    return config_cli.command_line(["python", "-m", "baselines.gamma", prog], cfg)


def train(cfg: GammaVAEConfig, progress: bool = True) -> Path:
    """Train (or resume) gamma_vae / gamma_vae_ha and export it; returns the checkpoint stem."""
    from tqdm import tqdm
    torch.set_num_threads(cfg.torch_threads)
    sets, data_summary = gd.training_sets(cfg.layout, cfg.ha, cfg.val_frac, cfg.seed, cfg.ha_stand_ins)
    run_dir = gd.data_dir(cfg.layout)
    run_dir.mkdir(parents=True, exist_ok=True)
    state_path = run_dir / f"{cfg.name}_train.pt"
    torch.manual_seed(cfg.seed)
    model = GammaVAE(sets["pop_train"].obs_shape, cfg.latent_dim, cfg.hidden, cfg.enc_hidden)
    if cfg.ha:   # GAMMA-HA starts from the population model
        base, base_meta, _ = load_vae(CHECKPOINTS / cfg.layout / NAMES[0], layout=cfg.layout)
        if tuple(base_meta["obs_shape"]) != model.obs_shape:
            raise CheckpointError("gamma_vae's observation shape differs from the data's; retrain it")
        model.load_state_dict(base.state_dict())
        base_on_human = evaluate(model, sets["hum_val"], cfg.seed)   # what fine-tuning gains, for the stats
    steps, lr = (cfg.ha_steps, cfg.ha_lr) if cfg.ha else (cfg.steps, cfg.lr)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(cfg.seed)
    step, history, seconds = 0, [], 0.0
    if state_path.exists():
        saved = torch.load(state_path, weights_only=False)
        diff = [k for k, v in asdict(cfg).items() if saved["config"].get(k) != v and k not in RESUMABLE_CHANGES]
        diff += ["data"] if saved.get("data") != data_summary["population"]["chunks"] else []
        if diff:
            raise ValueError(f"{state_path} was made with other settings ({', '.join(diff)}); delete it to start over")
        model.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optim"])
        step, history, seconds = saved["step"], saved["history"], saved["seconds"]
        torch.set_rng_state(saved["torch_rng"])
        rng.bit_generator.state = saved["np_rng"]
        print(f"resuming {cfg.name} at step {step}")
    n_hum = int(round(cfg.human_frac * cfg.batch_chunks)) if cfg.ha else 0
    warm = 0 if cfg.ha else cfg.kl_warmup_frac * steps
    val_set = sets["hum_val"] if cfg.ha and len(sets["hum_val"]) else sets["pop_val"]
    bar = tqdm(total=steps, initial=step, desc=f"{cfg.layout}/{cfg.name}", unit="step", disable=not progress)
    t0 = time.time() - seconds
    while step < steps:
        model.train()
        beta = cfg.beta * min(1.0, step / warm) if warm > 0 else cfg.beta
        parts = [(sets["pop_train"], cfg.batch_chunks - n_hum)] + ([(sets["hum_train"], n_hum)] if n_hum else [])
        obs, act = (torch.cat(t) for t in zip(*(_tensors(c, rng.integers(len(c), size=k)) for c, k in parts if k)))
        loss, ce, kl = vae_loss(model, obs, act, beta)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        step += 1
        bar.update(1)
        row = {"step": step, "loss": round(loss.item(), 4), "ce": round(ce.item(), 4), "kl": round(kl.item(), 4),
               "beta": round(beta, 5)}
        if step % cfg.eval_every == 0 or step == steps:
            model.eval()
            row |= {f"val_{k}": v for k, v in evaluate(model, val_set, seed=cfg.seed).items()}
            bar.set_postfix(ce=row["ce"], val_ce=row["val_ce_posterior"], kl=row["kl"])
        history.append(row)
        if step % cfg.checkpoint_every == 0 or step == steps:
            gd.save_state(state_path, {"config": asdict(cfg), "model": model.state_dict(), "optim": opt.state_dict(),
                                     "step": step, "history": history, "seconds": time.time() - t0,
                                     "data": data_summary["population"]["chunks"],
                                     "torch_rng": torch.get_rng_state(), "np_rng": rng.bit_generator.state})
    bar.close()
    model.eval()
    gd.plot_losses(history, (run_dir / f"{cfg.name}_loss.png", CHECKPOINTS / cfg.layout / "curves" / f"{cfg.name}.png"),
                   f"{cfg.layout}/{cfg.name}")   # the second copy ships beside the checkpoint
    bank = posteriors(model, gd.concat([sets["hum_train"], sets["hum_val"]])) if cfg.ha else None
    stats = {"steps": step, "train_seconds": round(time.time() - t0, 1), "first": history[0] if history else {},
             "last": history[-1] if history else {}, "val_population": evaluate(model, sets["pop_val"], cfg.seed)}
    if cfg.ha:
        stats |= {"val_human": evaluate(model, sets["hum_val"], cfg.seed), "val_human_gamma_vae": base_on_human}
    meta = {"name": cfg.name, "layout": cfg.layout, "kind": KIND, "obs_type": "lossless",
            "obs_shape": list(model.obs_shape), "config": asdict(cfg), "command": command_line("train", cfg),
            "data": data_summary, "stats": stats, "format_version": FORMAT_VERSION,
            "z_prior": f"aggregated posterior of {len(bank[0])} chunks (z_bank_mu / z_bank_std): "
                       f"{data_summary['human']['source']}" if cfg.ha else "standard normal N(0, I)"}
    return save_vae(model, meta, CHECKPOINTS / cfg.layout / cfg.name, bank)


# ----------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    config_cli.add_flags(sub.add_parser("data", help="collect population (and human train) chunks"), gd.DataConfig)
    config_cli.add_flags(sub.add_parser("train", help="train gamma_vae (or, with --ha, gamma_vae_ha)"), GammaVAEConfig)
    probe_cmd = sub.add_parser("probe", help="cross-entropy and policy entropy of the shipped VAEs, "
                                             "posterior vs prior z")
    probe_cmd.add_argument("--layout", default="counter_circuit")
    probe_cmd.add_argument("--chunks", default=None, help="a chunk file (default: the layout's human train chunks)")
    args = parser.parse_args(argv)
    if args.cmd == "probe":
        try:
            print(json.dumps(probe(args.layout, args.chunks), indent=1))
        except ValueError as err:
            parser.error(str(err))
        return 0
    if args.cmd == "data":
        cfg = config_cli.from_args(gd.DataConfig, args)
        gd.build_data(cfg, command_line("data", cfg))
        return 0
    print(f"exported {train(config_cli.from_args(GammaVAEConfig, args))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
