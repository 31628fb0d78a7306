"""The DiZCo offline dataset: the expert cooperator with every training partner, both seats.

Why: both diffusion models learn from joint trajectories of a strong cooperator with a diverse
population (paper section 4): the world model needs ego-view frames, ego actions and partner ids,
the action proposer state histories and the reward still to come.

Generation (``generate`` / ``main``, the ``dizco data`` command): for each partner of the
training manifest, all its episodes run together in one ``OvercookedVectorEnv``; episode k has
the expert in seat ``k % 2`` so both seats are covered. Each partner's episodes are cut into
shards of ``episodes_per_shard`` episodes, written atomically (tmp file + ``os.replace``) as
compressed npz files under ``runs/<layout>/data/``. Rerunning skips partners whose shards all
exist; a partner is seeded from its id alone, so a rerun reproduces exactly the same episodes.

Shard format (E episodes of T steps; planes hold only the 20 dynamic channels, since the six
static map channels are the layout's and are restored on load; values are small integers):

- ``planes``         (E, T+1, 20, W, H) uint8  ego-view dynamic planes of s_0..s_T (DYNAMIC_CHANNELS)
- ``ego_action``     (E, T) uint8   the expert's action at t
- ``partner_action`` (E, T) uint8   the partner's action at t
- ``reward``         (E, T) int16   team reward of the transition s_t -> s_{t+1}
- ``timestep``       (E, T+1) int16
- ``ego_expert``     (E, T) bool    DAgger or ``ego_epsilon`` data only: the expert chose the ego action
                                    (else the learner, or a random step)
- ``ego_label``      (E, T) uint8   DAgger or ``ego_epsilon`` data only: the expert's action at s_t
                                    (NO_LABEL: none)
- ``partner_id``     (E,) int16;  ``ego_seat`` (E,) uint8;  ``episode`` (E,) int32 (index within the partner)
- ``meta``           JSON string: layout, expert, partner name, horizon, channel order

``dizco_agent.windows.WindowDataset`` serves training windows from shards.
"""
from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from baselines import config_cli
from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.layouts import Layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS, STATIC, base_planes

from .config import DYNAMIC_CHANNELS, DataConfig

RUNS = Path("runs")


def default_data_dir(layout: str) -> Path:
    """Where ``dizco data dizco --layout L`` writes without ``--out``, and where training looks."""
    return RUNS / layout / "data"


NUM_DYNAMIC = len(DYNAMIC_CHANNELS)
_DYN = np.array(DYNAMIC_CHANNELS)
PAD_ACTION = int(Action.STAY)     # ego action reported past an episode end (masked out)
NO_LABEL = 255                    # ``ego_label`` of a step the expert did not label


# -- plane formats --------------------------------------------------------------------------

def dynamic_planes(planes: np.ndarray) -> np.ndarray:
    """(..., W, H, 26) full planes -> (..., 20, W, H) dynamic planes (the world model's frames)."""
    return np.moveaxis(np.asarray(planes)[..., _DYN], -1, -3)


def full_planes(layout: Layout, x: np.ndarray) -> np.ndarray:
    """(..., 20, W, H) dynamic planes -> (..., W, H, 26) float32, static map copied from the layout."""
    x = np.moveaxis(np.asarray(x), -3, -1)
    out = np.empty(x.shape[:-1] + (NUM_CHANNELS,), np.float32)
    out[..., _DYN] = x
    out[..., STATIC] = base_planes(layout)[:, STATIC].reshape(layout.width, layout.height, -1)
    return out


# -- generation -----------------------------------------------------------------------------

def shard_name(partner_id: int, index: int) -> str:
    return f"p{partner_id:03d}_s{index:03d}.npz"


def _shard_ranges(cfg: DataConfig) -> list[tuple[int, int]]:
    step = cfg.episodes_per_shard
    return [(a, min(a + step, cfg.episodes_per_partner)) for a in range(0, cfg.episodes_per_partner, step)]


def _check_not_held_out(name: str, policy=None) -> None:
    """The human proxy is for evaluation only; nothing of it may enter the training data."""
    from baselines.bc import is_evaluation_only
    from baselines.registry import HELD_OUT
    assert name not in HELD_OUT, f"held-out policy {name!r} must never appear in the DiZCo dataset"
    meta = getattr(policy, "meta", None)
    assert meta is None or not is_evaluation_only(meta), f"{name!r} is an evaluation-only checkpoint"


def rollout_partner(cfg: DataConfig, partner_name: str, partner_id: int,
                    on_step: Callable[[int], None] | None = None, learner=None) -> dict[str, np.ndarray]:
    """Every episode of the expert with one partner, in one batched env; arrays as in a shard.

    ``on_step(n)`` is called after each batched step with the number of env steps taken.
    ``learner`` (DAgger, ``dizco_agent.dagger.ProposerLearner``) takes the ego seat on the steps it
    chooses; the shard then records ``ego_expert`` (E, T) bool, True where the expert acted, and
    ``ego_label`` (E, T), the expert's action at each state it labelled: the steps it played, or
    (``learner.labels_every_step``) every step, the expert planning each state the learner met.
    With ``cfg.ego_epsilon`` > 0 a random action replaces the expert's on that share of ego steps
    (seeded per partner); the expert's own choice is kept as the label of every step.
    """
    from baselines import registry
    from dizco_envs.overcooked.observations import ObsType, encode
    from dizco_envs.overcooked.vector import OvercookedVectorEnv

    _check_not_held_out(partner_name)
    _check_not_held_out(cfg.expert)
    base_seed = cfg.seed * 100_003 + partner_id * 1_009
    expert = registry.load(cfg.expert, layout=cfg.layout, seed=base_seed)
    partner = registry.load(partner_name, layout=cfg.layout, agent="player_1", seed=base_seed + 1)
    _check_not_held_out(partner_name, partner)
    for p, s in ((expert, base_seed), (partner, base_seed + 1)):
        if hasattr(p, "seed"):
            p.seed(s)
        p.reset()
    n, t_max = cfg.episodes_per_partner, cfg.horizon
    vec = OvercookedVectorEnv(n, layout=cfg.layout, horizon=t_max, obs_type="lossless")
    obs = vec.reset(seed=base_seed)
    lay, rows = vec.layout, np.arange(n)
    seat = rows % 2
    planes = np.empty((n, t_max + 1, NUM_DYNAMIC, lay.width, lay.height), np.uint8)
    ego_a, partner_a = np.empty((n, t_max), np.uint8), np.empty((n, t_max), np.uint8)
    reward = np.empty((n, t_max), np.int16)
    joint = np.empty((n, 2), np.int64)
    ego_expert = np.ones((n, t_max), bool)
    ego_label = np.full((n, t_max), NO_LABEL, np.uint8)
    if learner is not None:
        learner.begin(n, seed=base_seed + 2)
    explore = np.random.default_rng(base_seed + 3) if cfg.ego_epsilon > 0 else None
    # A scripted expert plans only the kitchens it plays (its per-kitchen memory stays its own).
    plans_some = "only" in inspect.signature(expert.act_batch).parameters

    def record(t: int, lossless: np.ndarray) -> None:
        ego_view = lossless[rows, seat]
        assert 0 <= ego_view.min() and ego_view.max() <= 255, "plane values do not fit uint8"
        planes[:, t] = dynamic_planes(ego_view)

    for t in range(t_max):
        record(t, obs)
        views = {ObsType.LOSSLESS: obs}
        for policy in (expert, partner):
            if policy.obs_type not in views:
                views[policy.obs_type] = encode(lay, vec.state, policy.obs_type, t_max)
        if learner is None:
            a_e = expert.act_batch(views[expert.obs_type][rows, seat])
        else:
            a_l, played = learner.step(obs[rows, seat])
            shadow = learner.labels_every_step       # the expert labels every state, played or not
            only = {"only": np.flatnonzero(~played)} if plans_some and not shadow else {}
            a_x = expert.act_batch(views[expert.obs_type][rows, seat], **only)
            if shadow and hasattr(expert, "overridden"):
                expert.overridden(a_l[played], np.flatnonzero(played))
            a_e = np.where(played, a_l, a_x)
            ego_expert[:, t] = ~played
            ego_label[:, t] = np.where(played & (not shadow), NO_LABEL, a_x)
        if explore is not None:
            chosen = np.asarray(a_e, np.int64)
            random_step = explore.random(n) < cfg.ego_epsilon
            a_e = np.where(random_step, explore.integers(0, len(Action), n), chosen)
            if random_step.any() and hasattr(expert, "overridden"):
                expert.overridden(a_e[random_step], np.flatnonzero(random_step))
            ego_expert[:, t] &= ~random_step
            if learner is None:          # else the DAgger branch above already set this step's labels
                ego_label[:, t] = chosen
        a_p = partner.act_batch(views[partner.obs_type][rows, 1 - seat])
        joint[rows, seat], joint[rows, 1 - seat] = a_e, a_p
        ego_a[:, t], partner_a[:, t] = a_e, a_p
        obs, reward[:, t], _, done, infos = vec.step(joint)
        if on_step is not None:
            on_step(n)
        if t == t_max - 1:
            assert done.all()
            record(t_max, infos["final_obs"])
    meta = {"layout": cfg.layout, "expert": cfg.expert, "partner": partner_name, "horizon": t_max,
            "dynamic_channels": list(DYNAMIC_CHANNELS), "config": asdict(cfg),
            "learner": None if learner is None else learner.describe()}
    return {"planes": planes, "ego_action": ego_a, "partner_action": partner_a, "reward": reward,
            "timestep": np.broadcast_to(np.arange(t_max + 1, dtype=np.int16), (n, t_max + 1)).copy(),
            "partner_id": np.full(n, partner_id, np.int16), "ego_seat": seat.astype(np.uint8),
            "episode": rows.astype(np.int32), "meta": np.array(json.dumps(meta)),
            **({} if learner is None and explore is None else {"ego_expert": ego_expert, "ego_label": ego_label})}


def _write_atomic(path: Path, data: dict[str, np.ndarray] | str) -> None:
    """Write a compressed npz (a dict of arrays) or a text file via a tmp file and ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    if isinstance(data, str):
        tmp.write_text(data)
    else:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **data)
    os.replace(tmp, path)


def _resolve_partners(layout: str, partners: Sequence | None):
    """(name, id) pairs: the manifest, or the given entries / names (names get ids 0, 1, ...)."""
    from baselines import registry
    if partners is None:
        entries = [(e.name, e.partner_id) for e in registry.training_population(layout)]
    else:
        entries = [(p, i) if isinstance(p, str) else (p.name, p.partner_id) for i, p in enumerate(partners)]
    for name, _ in entries:
        _check_not_held_out(name)
    return entries


def _check_config(folder: Path, cfg: DataConfig, entries) -> None:
    """Refuse to resume into a folder made with another config (mixed data is silently wrong)."""
    doc = {"config": asdict(cfg), "partners": [{"name": n, "partner_id": i} for n, i in entries]}
    path = folder / "config.json"
    if path.exists():
        old = json.loads(path.read_text())
        # A field added since the folder was written had its default value then.
        if {**asdict(DataConfig()), **old.get("config", {})} != doc["config"]:
            raise ValueError(f"{folder} holds data made with another config ({old.get('config')}); "
                             f"use another --out or remove it")
        known = {p["name"]: p["partner_id"] for p in old.get("partners", [])}
        clash = [n for n, i in entries if n in known and known[n] != i]
        if clash:
            raise ValueError(f"partner ids changed for {clash} since {path} was written")
        merged = {p["name"]: p for p in old.get("partners", [])} | {p["name"]: p for p in doc["partners"]}
        doc["partners"] = sorted(merged.values(), key=lambda p: p["partner_id"])
    folder.mkdir(parents=True, exist_ok=True)
    _write_atomic(path, json.dumps(doc, indent=1))


def _stat(x: np.ndarray, f=np.mean) -> float:
    return float(f(x)) if x.size else float("nan")


def summarize(folder: Path, entries) -> dict:
    """Episodes, steps and team reward (mean, std) per partner, read back from the shards."""
    per_partner = []
    for name, pid in entries:
        returns, seats = [np.zeros(0)], [np.zeros(0)]
        for path in sorted(folder.glob(f"p{pid:03d}_s*.npz")):
            with np.load(path) as z:
                returns.append(z["reward"].astype(np.int64).sum(axis=1))
                seats.append(z["ego_seat"])
        r, s = np.concatenate(returns), np.concatenate(seats)
        per_partner.append({"partner": name, "partner_id": pid, "episodes": int(r.size), "mean": _stat(r),
                            "std": _stat(r, np.std), "mean_ego_seat_0": _stat(r[s == 0]),
                            "mean_ego_seat_1": _stat(r[s == 1])})
    return {"partners": per_partner, "episodes": sum(p["episodes"] for p in per_partner)}


def generate(cfg: DataConfig, out: str | Path | None = None, partners: Sequence | None = None,
             progress: bool = True, learner=None) -> dict:
    """Write every missing shard and the summary; returns the summary (also ``summary.json``).

    ``partners`` overrides the manifest (names or ``PartnerEntry``s) for smoke runs and tests;
    ``learner`` shares the ego seat with the expert (``rollout_partner``; DAgger data).
    """
    from tqdm import tqdm

    folder = Path(out) if out is not None else default_data_dir(cfg.layout)
    entries = _resolve_partners(cfg.layout, partners)
    _check_config(folder, cfg, entries)
    ranges = _shard_ranges(cfg)
    todo = [(n, i) for n, i in entries if not all((folder / shard_name(i, k)).exists() for k in range(len(ranges)))]
    steps = 0
    start = time.perf_counter()
    bar = tqdm(total=len(todo) * cfg.episodes_per_partner * cfg.horizon, unit="step", unit_scale=True,
               disable=not progress, desc=f"data {cfg.layout}")
    for name, pid in todo:
        bar.set_postfix_str(name)
        arrays = rollout_partner(cfg, name, pid, on_step=bar.update, learner=learner)
        for k, (a, b) in enumerate(ranges):
            path = folder / shard_name(pid, k)
            if not path.exists():
                _write_atomic(path, {key: (v if v.ndim == 0 else v[a:b]) for key, v in arrays.items()})
        steps += cfg.episodes_per_partner * cfg.horizon
    bar.close()
    elapsed = time.perf_counter() - start
    summary = summarize(folder, entries)
    summary.update(layout=cfg.layout, expert=cfg.expert, horizon=cfg.horizon,
                   steps=summary["episodes"] * cfg.horizon, generated_steps=steps,
                   steps_per_s=steps / elapsed if steps else None,
                   bytes_on_disk=sum(p.stat().st_size for p in folder.glob("p*_s*.npz")))
    _write_atomic(folder / "summary.json", json.dumps(summary, indent=1))
    return summary


def format_summary(summary: dict) -> str:
    lines = [f"{summary['layout']}: expert {summary['expert']}, {summary['episodes']} episodes, "
             f"{summary['steps']} steps, {summary['bytes_on_disk'] / 2**20:.1f} MiB"]
    if summary.get("steps_per_s"):
        lines[0] += f", generated {summary['generated_steps']} steps at {summary['steps_per_s']:.0f} steps/s"
    for p in summary["partners"]:
        lines.append(f"  {p['partner_id']:3d} {p['partner']:<28s} n={p['episodes']:3d}  "
                     f"{p['mean']:6.1f} ± {p['std']:5.1f}  (ego seat 0: {p['mean_ego_seat_0']:.1f}, "
                     f"seat 1: {p['mean_ego_seat_1']:.1f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dizco data", description=__doc__.split("\n\n")[0])
    config_cli.add_flags(parser, DataConfig)   # every DataConfig knob, e.g. --episodes-per-partner
    parser.add_argument("--out", help="output folder (default runs/<layout>/data)")
    parser.add_argument("--partners", help="comma-separated names instead of the manifest (smoke runs only)")
    parser.add_argument("--threads", "--torch-threads", dest="torch_threads", type=int, default=1,
                        help="torch CPU threads (tiny MLPs: more threads mostly contend; 1 is also reproducible)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    import torch
    torch.set_num_threads(args.torch_threads)
    cfg = config_cli.from_args(DataConfig, args)
    partners = args.partners.split(",") if args.partners else None
    summary = generate(cfg, out=args.out, partners=partners, progress=not args.no_progress)
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
