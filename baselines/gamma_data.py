"""Training data of the GAMMA baseline: 100-step chunks of (lossless observation, action) per seat.

GAMMA (Liang et al. 2024, "Learning to Cooperate with Humans using Generative Agents") fits a
VAE to trajectories of a population of partners and trains cooperators against partners sampled
from it. Its data here comes from two sources:

- ``collect_population``: the training partners of the layout (the manifest,
  ``registry.training_population``) playing with themselves and with a few others in the batched
  engine. Every seat of every episode is cut into ``chunk_len``-step chunks, labelled with the
  policy that played it. Observations are the ego-first lossless planes, which are small
  integers, so they are stored exactly as uint8.
- ``human_chunks``: the Counter Circuit human games of the TRAIN split only (GAMMA-HA). The test
  split is the held-out human proxy's data; reading it here would leak the evaluation partner
  into training, so ``human_chunks`` refuses any other split and re-checks every game it loads.

Multi-Strategy has no human data (its grid differs, nothing transfers), so its HA variant uses
the population chunks of human-like partners (``human_like_names``, or the ``stand_ins`` among
them) instead.

The run files of a GAMMA build live under ``runs/<layout>/gamma/``: the chunk files, the resumable
training states and the loss curves (``save_state``, ``plot_losses``).
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dizco_envs.human_data import HUMAN_LAYOUT_NAMES, load_games
from dizco_envs.overcooked.constants import DEFAULT_HORIZON
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS, encode_lossless
from dizco_envs.overcooked.observations import ObsType, encode
from dizco_envs.overcooked.state import EngineState
from dizco_envs.overcooked.state_dict import from_state_dict
from dizco_envs.overcooked.vector import OvercookedVectorEnv

RUNS = Path("runs")
CHUNK_LEN = 100
HUMAN_SPLIT = "train"             # the only human split GAMMA may read
HELD_OUT_SPLIT = "test"           # the held-out human proxy's data: never read here
POPULATION_FILE = "population_chunks.npz"
HUMAN_FILE = "human_train_chunks.npz"


def data_dir(layout: str) -> Path:
    return RUNS / layout / "gamma"


def _held_out() -> tuple[str, ...]:
    from .registry import HELD_OUT
    return HELD_OUT


def human_like_names(names: list[str] | tuple[str, ...]) -> list[str]:
    """Training partners meant to behave like people (BC on human games, hand-written styles)."""
    return [n for n in names if (n == "bc_train" or n.startswith("scripted_")) and n not in _held_out()]


@dataclass(frozen=True, eq=False)
class Chunks:
    """A set of fixed-length chunks; ``source[i]`` / ``partner[i]`` index ``names`` (-1: none)."""

    obs: np.ndarray          # (N, L, W, H, 26) uint8 lossless planes, ego first
    actions: np.ndarray      # (N, L) int8
    source: np.ndarray       # (N,) int16: who played the chunk
    partner: np.ndarray      # (N,) int16: who played the other seat
    names: tuple[str, ...]
    meta: dict[str, Any]

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return tuple(int(d) for d in self.obs.shape[2:])

    def select(self, idx: np.ndarray) -> "Chunks":
        return Chunks(self.obs[idx], self.actions[idx], self.source[idx], self.partner[idx], self.names, self.meta)

    def of_sources(self, names: list[str]) -> "Chunks":
        """The chunks played by any of ``names``."""
        keep = [i for i, n in enumerate(self.names) if n in names]
        return self.select(np.flatnonzero(np.isin(self.source, keep)))

    def summary(self) -> dict[str, Any]:
        counts = np.bincount(self.source, minlength=len(self.names)) if len(self) else np.zeros(len(self.names), int)
        return {"chunks": len(self), "chunk_len": int(self.actions.shape[1]) if len(self) else 0,
                "steps": int(self.actions.size), "obs_shape": list(self.obs_shape),
                "chunks_per_source": {n: int(c) for n, c in zip(self.names, counts) if c},
                **{k: v for k, v in self.meta.items() if k not in ("pairs",)}}


def concat(parts: list[Chunks]) -> Chunks:
    """One set of the chunks of ``parts``, which must share their ``names``."""
    if len({c.names for c in parts}) != 1:
        raise ValueError("only chunks with the same names can be joined")
    return Chunks(*(np.concatenate([getattr(c, f) for c in parts]) for f in ("obs", "actions", "source", "partner")),
                  parts[0].names, parts[0].meta)


def _to_uint8(obs: np.ndarray) -> np.ndarray:
    out = obs.astype(np.uint8)
    if not np.array_equal(out, obs):   # the planes are small counts; anything else is a bug upstream
        raise ValueError("lossless observations are not small non-negative integers")
    return out


def cut(obs: np.ndarray, actions: np.ndarray, chunk_len: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, ...) one player's stream -> (T // chunk_len, chunk_len, ...); the tail shorter than a chunk is dropped."""
    n = obs.shape[0] // chunk_len
    return (obs[:n * chunk_len].reshape(n, chunk_len, *obs.shape[1:]),
            actions[:n * chunk_len].reshape(n, chunk_len))


# ----------------------------------------------------------------------------- population
@dataclass(frozen=True)
class DataConfig:
    """Which games are played; equal configs (and shipped partners) give the same chunks."""

    layout: str = "counter_circuit"
    episodes_per_pair: int = 4       # kitchens run in parallel per pairing
    cross_partners: int = 3          # per policy, this many others it also plays with
    horizon: int = DEFAULT_HORIZON   # the horizon cooperators train at
    chunk_len: int = CHUNK_LEN
    seed: int = 0
    names: tuple[str, ...] = ()      # empty: the training population shipped at run time


def population_names(layout: str) -> list[str]:
    # The manifest's partners, so GAMMA's VAE models the population DiZCo's data comes from.
    from .registry import training_population
    return [e.name for e in training_population(layout)]


def pairings(names: list[str], cross_partners: int, seed: int) -> list[tuple[str, str]]:
    """Every policy with itself, plus ``cross_partners`` others each (seats alternate by pair)."""
    rng = np.random.default_rng(seed)
    pairs = [(n, n) for n in names]
    for i, n in enumerate(names):
        others = [m for m in names if m != n]
        for j in rng.permutation(len(others))[:cross_partners]:
            pairs.append((n, others[j]) if (i + j) % 2 == 0 else (others[j], n))
    return pairs


def play_and_record(layout: str, p0, p1, episodes: int, horizon: int, seed: int = 0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Run ``episodes`` kitchens of ``p0`` (seat 0) with ``p1`` for one full episode.

    Returns lossless views (T, K, 2, W, H, 26) uint8 and actions (T, K, 2) int8: row [t, k, i]
    is what seat i saw and did at step t in kitchen k.
    """
    vec = OvercookedVectorEnv(episodes, layout=layout, horizon=horizon, encode_obs=False)
    vec.reset(seed=seed)
    for p in (p0, p1):
        p.reset()
    lay = vec.layout
    obs = np.empty((horizon, episodes, 2, lay.width, lay.height, NUM_CHANNELS), np.uint8)
    acts = np.empty((horizon, episodes, 2), np.int8)
    for t in range(horizon):
        views = {ObsType.LOSSLESS: encode(lay, vec.state, ObsType.LOSSLESS, horizon)}
        joint = np.empty((episodes, 2), np.int64)
        for seat, p in enumerate((p0, p1)):
            if p.obs_type not in views:
                views[p.obs_type] = encode(lay, vec.state, p.obs_type, horizon)
            joint[:, seat] = p.act_batch(views[p.obs_type][:, seat])
        obs[t] = _to_uint8(views[ObsType.LOSSLESS])
        acts[t] = joint
        vec.step(joint)
    return obs, acts


def collect_population(cfg: DataConfig, progress: bool = True) -> Chunks:
    """Chunks of every training partner, from its self-play and cross-play episodes."""
    from tqdm import tqdm

    from .registry import load
    names = list(cfg.names) or population_names(cfg.layout)
    if not names:
        raise ValueError(f"no training partners are shipped for {cfg.layout!r}; train them first")
    if set(names) & set(_held_out()):   # evaluation-only partners never feed a training set
        raise ValueError(f"held-out partners {sorted(set(names) & set(_held_out()))} cannot be GAMMA data")
    index = {n: i for i, n in enumerate(names)}
    pairs = pairings(names, cfg.cross_partners, cfg.seed)
    parts: list[tuple[np.ndarray, ...]] = []
    for k, (a, b) in enumerate(tqdm(pairs, desc=f"{cfg.layout} GAMMA data", unit="pair", disable=not progress)):
        base = cfg.seed * 100_003 + 2 * k
        p0, p1 = load(a, cfg.layout, seed=base), load(b, cfg.layout, seed=base + 1)   # one instance per seat
        obs, acts = play_and_record(cfg.layout, p0, p1, cfg.episodes_per_pair, cfg.horizon, seed=base)
        for kitchen in range(cfg.episodes_per_pair):
            for seat, (me, other) in enumerate(((a, b), (b, a))):
                o, x = cut(obs[:, kitchen, seat], acts[:, kitchen, seat], cfg.chunk_len)
                parts.append((o, x, np.full(len(o), index[me], np.int16), np.full(len(o), index[other], np.int16)))
    obs, acts, src, prt = (np.concatenate(p) for p in zip(*parts))
    meta = {"kind": "population", "layout": cfg.layout, "config": asdict(cfg), "pairs": [list(p) for p in pairs],
            "num_pairs": len(pairs)}
    return Chunks(obs, acts, src, prt, tuple(names), meta)


# ----------------------------------------------------------------------------- human (train split only)
def _check_human_split(split: str) -> None:
    if split != HUMAN_SPLIT:
        raise ValueError(f"GAMMA reads only the {HUMAN_SPLIT!r} human split, not {split!r}: the "
                         f"{HELD_OUT_SPLIT!r} split is the held-out human proxy's data")


def human_chunks(layout: str = "counter_circuit", split: str = HUMAN_SPLIT, chunk_len: int = CHUNK_LEN) -> Chunks:
    """Both players of every human TRAIN game as ``chunk_len``-step chunks (tails dropped).

    The urgency plane is encoded with the game's own length as the horizon, so it marks the
    game's real last 40 steps (the human games ran ~1,200 steps, not 400).
    """
    _check_human_split(split)
    games = load_games(layout, split)
    assert all(g.split == HUMAN_SPLIT for g in games), "a non-train human game reached GAMMA"
    lay = load_layout(layout)
    parts, names = [], []
    for g in games:
        s = EngineState.stack([from_state_dict(lay, d) for d in g.states[:-1]])
        views = _to_uint8(encode_lossless(lay, s, g.num_steps))          # (T, 2, W, H, 26)
        for seat in range(2):
            o, x = cut(views[:, seat], np.asarray(g.joint_actions[:, seat], np.int8), chunk_len)
            me, other = len(names) + seat, len(names) + 1 - seat
            parts.append((o, x, np.full(len(o), me, np.int16), np.full(len(o), other, np.int16)))
        names += [f"{g.game_id}#p{seat}" for seat in range(2)]
    obs, acts, src, prt = (np.concatenate(p) for p in zip(*parts))
    meta = {"kind": "human", "layout": layout, "split": split, "games": len(games),
            "game_steps": int(sum(g.num_steps for g in games))}
    return Chunks(obs, acts, src, prt, tuple(names), meta)


# ----------------------------------------------------------------------------- files
def save_chunks(chunks: Chunks, path: str | os.PathLike) -> Path:
    """Write ``chunks`` as a compressed npz, atomically (temp file in the folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, obs=chunks.obs, actions=chunks.actions, source=chunks.source,
                                partner=chunks.partner, names=np.array(chunks.names, dtype=str),
                                meta=np.array(json.dumps(chunks.meta)))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def load_chunks(path: str | os.PathLike, layout: str | None = None) -> Chunks:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing; collect it with "
                                f"python -m baselines.gamma data --layout {layout or '<layout>'}")
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        chunks = Chunks(z["obs"], z["actions"], z["source"], z["partner"], tuple(str(n) for n in z["names"]), meta)
    if layout is not None and meta.get("layout") != layout:
        raise ValueError(f"{path} holds chunks of layout {meta.get('layout')!r}, not {layout!r}")
    if meta.get("kind") == "human":
        _check_human_split(meta.get("split", ""))
    return chunks


# ----------------------------------------------------------------------------- building and splitting
def build_data(cfg: DataConfig, command: str = "") -> None:
    """Collect and store the population chunks, and the human train chunks where the layout has them."""
    pop = collect_population(cfg)
    pop = Chunks(pop.obs, pop.actions, pop.source, pop.partner, pop.names, pop.meta | {"command": command})
    print(f"{len(pop)} population chunks -> {save_chunks(pop, data_dir(cfg.layout) / POPULATION_FILE)}")
    if cfg.layout not in HUMAN_LAYOUT_NAMES:
        print(f"{cfg.layout} has no human data: GAMMA-HA will use the human-like partners' chunks")
        return
    hum = human_chunks(cfg.layout, HUMAN_SPLIT, cfg.chunk_len)
    hum = Chunks(hum.obs, hum.actions, hum.source, hum.partner, hum.names, hum.meta | {"command": command})
    print(f"{len(hum)} human train chunks -> {save_chunks(hum, data_dir(cfg.layout) / HUMAN_FILE)}")


def split(n: int, val_frac: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded (train, val) indices; the same seed gives the base and HA runs the same population split."""
    perm = np.random.default_rng(seed).permutation(n)
    k = max(1, int(round(n * val_frac))) if n > 1 else 0
    return np.sort(perm[k:]), np.sort(perm[:k])


def training_sets(layout: str, ha: bool, val_frac: float, seed: int, stand_ins: tuple[str, ...] = ()
                  ) -> tuple[dict[str, Chunks], dict[str, Any]]:
    """Train/val chunk sets, ``pop_*`` always and ``hum_*`` (human or human-like) for HA, and a summary.

    ``stand_ins``: on a layout without human data, the human-like partners whose chunks stand in
    for human ones (empty: all of them)."""
    if stand_ins and layout in HUMAN_LAYOUT_NAMES:
        raise ValueError(f"{layout!r} has human data; HA stand-ins are only for layouts without it")
    folder = data_dir(layout)
    pop = load_chunks(folder / POPULATION_FILE, layout)
    tr, va = split(len(pop), val_frac, seed)
    sets = {"pop_train": pop.select(tr), "pop_val": pop.select(va)}
    summary: dict[str, Any] = {"population": pop.summary()}
    if not ha:
        return sets, summary
    if layout in HUMAN_LAYOUT_NAMES:
        hum = load_chunks(folder / HUMAN_FILE, layout)   # load_chunks re-checks split == "train"
        tr, va = split(len(hum), val_frac, seed)
        sets |= {"hum_train": hum.select(tr), "hum_val": hum.select(va)}
        summary["human"] = hum.summary() | {"source": "human games of the train split only"}
    else:   # no human data on this layout (nothing transfers across grids): human-like partners stand in
        like = human_like_names(pop.names)
        if stand_ins:
            wrong = [n for n in stand_ins if n not in like]
            if wrong:
                raise ValueError(f"HA stand-ins {wrong} are not human-like partners of {layout!r}'s data; "
                                 f"choose among {like}")
            like = [n for n in like if n in stand_ins]
        sets |= {"hum_train": sets["pop_train"].of_sources(like), "hum_val": sets["pop_val"].of_sources(like)}
        summary["human"] = {"source": f"{layout} has no human data; population chunks of the human-like "
                                      f"partners {like} stand in",
                            "chunks": len(sets["hum_train"]) + len(sets["hum_val"])}
    if not len(sets["hum_train"]):
        raise ValueError(f"no human or human-like chunks for {layout!r}")
    return sets, summary


# ----------------------------------------------------------------------------- training run files
def save_state(path: Path, state: dict[str, Any]) -> None:
    """Write a resumable training state atomically (a crash mid-write leaves the last one intact)."""
    import torch
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def plot_losses(history: list[dict], pngs: tuple[Path, ...], title: str) -> None:
    """The loss curve (train CE, val CE with posterior / prior z, KL), written to each of ``pngs``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not history:
        return
    fig, ax = plt.subplots(figsize=(6, 3.5))
    s = np.array([h["step"] for h in history])
    ce = np.array([h["ce"] for h in history])
    w = max(1, len(ce) // 50)
    ax.plot(s[w - 1:], np.convolve(ce, np.ones(w) / w, "valid"), label="train CE (smoothed)")
    ev = [h for h in history if "val_ce_posterior" in h]
    for key, label in (("val_ce_posterior", "val CE, posterior z"), ("val_ce_prior", "val CE, prior z")):
        ax.plot([h["step"] for h in ev], [h[key] for h in ev], marker=".", label=label)
    ax.set_xlabel("gradient step")
    ax.set_ylabel("action cross-entropy (nats)")
    ax2 = ax.twinx()
    ax2.plot(s, [h["kl"] for h in history], color="grey", alpha=0.4, lw=0.8)
    ax2.set_ylabel("KL per chunk (nats, grey)")
    ax.legend(fontsize=7)
    ax.set_title(title)
    fig.tight_layout()
    for png in pngs:
        Path(png).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(png, dpi=100)
    plt.close(fig)
