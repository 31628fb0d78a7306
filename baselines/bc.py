"""Behaviour-cloned human models of Counter Circuit: the ``bc_train`` partner and the held-out proxy.

    python -m baselines.bc --split train --name bc_train     # a training partner (train split)
    python -m baselines.bc --split test --name human_proxy   # the held-out human proxy (test split)
    python -m baselines.bc --all                             # both, both layouts, plus pair evaluation

The standard recipe (Carroll et al. 2019; human_aware_rl ``behavior_cloning_tf2``): an MLP 64-64
(relu) on the 96-d featurized state, Adam 1e-3, batch 64, up to 100 epochs, 15% validation.
Every step of every human game gives two samples, one per player (features ego first, label the
player's recorded action). Two deliberate differences from the tf2 reference: the validation
samples are drawn at random with a seed (Keras ``validation_split`` takes the *last* 15%), and
early stopping watches the validation loss and keeps the best weights (the tf2 code watches the
training loss), so an over-fitted net is never shipped.

The proxy trained on the TEST split is for evaluation only: nothing may train against it, or the
"held-out human" score stops being held out. Its metadata says so (``stats["role"]``) and
``is_evaluation_only`` lets training code check.

Multi-Strategy has no human data. Its "proxies" are the same Counter Circuit networks applied to
Multi-Strategy's own featurized observation: the 96 features mean the same on any 2-pot kitchen,
but Counter Circuit has no tomato dispenser, so every tomato feature was 0 in training and the
nets never learned what a tomato means. The copies record this in ``stats["transfer"]``.

Acting (``BCPolicy``) follows the reference BC agent of the 2019 paper, human_aware_rl
``imitation/behavioural_cloning.py`` ``ImitationAgentFromPolicy``: sample from the softmax, and
"unblock if stuck": once the agent has a full history (``stuck_time + 1`` = 4 past steps), if
its own position and orientation were the same in the last 3 states and now, the 3 actions it
took in those states get probability 0 and the rest are renormalized. (The later tf2
``BehaviorCloningPolicy`` samples without this rule; ``unstuck=False`` gives that behaviour.)
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from dizco_envs.human_data import Game, load_games
from dizco_envs.overcooked.constants import NUM_ACTIONS
from dizco_envs.overcooked.featurize import featurize
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.observations import FEATURIZED_SIZE, ObsType
from dizco_envs.overcooked.state import EngineState
from dizco_envs.overcooked.state_dict import from_state_dict

from . import config_cli
from .evaluate import PairResult, play_both_seats, play_pair
from .neural import ActorMeta, CheckpointError, MlpActor, NeuralPolicy, load_actor, save_actor

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
HUMAN_LAYOUT = "counter_circuit"            # the only layout with human data
TRANSFER_LAYOUTS = ("multi_strategy",)      # layouts that get copies of the Counter Circuit nets
OTHER_SPLIT = {"train": "test", "test": "train"}
DEFAULT_NAMES = {"train": "bc_train", "test": "human_proxy"}
EVAL_ONLY_ROLE = "held-out human proxy: evaluation only, never a training partner"
# Feature columns read by the unstuck rule: own orientation one-hot and own absolute (x, y).
_ORIENT, _XY = slice(0, 4), slice(FEATURIZED_SIZE - 2, FEATURIZED_SIZE)
TRANSFER_NOTE = ("trained on counter_circuit human data ({split} split); multi_strategy has no human data. "
                 "The 96 featurized features mean the same on any 2-pot layout, but counter_circuit has no "
                 "tomato dispenser, so the tomato features (closest tomato, held tomato, tomatoes in pots or "
                 "soups) were always 0 in training, and positions there span an 8x5 grid, not 6x5. "
                 "The accuracies in these stats are counter_circuit's.")


@dataclass(frozen=True)
class BCConfig:
    """Everything that determines a BC net; two equal configs train bit-identical nets on CPU."""

    layout: str = HUMAN_LAYOUT
    split: str = "train"
    seed: int = 0
    epochs: int = 100
    lr: float = 1e-3
    batch_size: int = 64
    hidden: tuple[int, ...] = (64, 64)
    val_frac: float = 0.15
    patience: int = 20          # epochs without a new best validation loss before stopping


@dataclass(frozen=True)
class BCResult:
    actor: MlpActor             # the best-validation-loss weights
    history: tuple[dict[str, float], ...]   # per epoch: train/val loss and accuracy
    initial_loss: float         # training-set loss before the first update
    best_epoch: int             # 1-based
    num_train: int
    num_val: int
    seconds: float


# ----------------------------------------------------------------------------- data
def build_dataset(games: list[Game]) -> tuple[np.ndarray, np.ndarray]:
    """(n, 96) float32 features and (n,) int64 actions: both players of every recorded step.

    State t is paired with joint action t (the action taken *in* that state); the final state of
    a game has no action and is left out.
    """
    if not games:
        raise ValueError("no games to build a BC dataset from")
    layout = load_layout(games[0].layout)
    states = EngineState.stack([from_state_dict(layout, d) for g in games for d in g.states[:-1]])
    feats = featurize(layout, states)                                    # (T, 2, 96)
    actions = np.concatenate([g.joint_actions for g in games]).astype(np.int64)   # (T, 2)
    return feats.reshape(-1, FEATURIZED_SIZE), actions.reshape(-1)


def load_split(split: str, layout: str = HUMAN_LAYOUT) -> tuple[np.ndarray, np.ndarray]:
    return build_dataset(load_games(layout, split))


# ----------------------------------------------------------------------------- training
@torch.no_grad()
def loss_and_accuracy(actor: MlpActor, x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Mean cross-entropy and argmax action accuracy of ``actor`` on a labelled set."""
    logits = actor(torch.as_tensor(x, dtype=torch.float32))
    target = torch.as_tensor(y, dtype=torch.int64)
    return float(F.cross_entropy(logits, target)), float((logits.argmax(-1) == target).float().mean())


def as_saved(actor: MlpActor) -> MlpActor:
    """A copy with the fp16 rounding ``save_actor`` applies, so reported stats match the file."""
    out = copy.deepcopy(actor)
    with torch.no_grad():
        for p in out.parameters():
            p.copy_(p.half().float())
    return out.eval()


def train_bc(cfg: BCConfig, x: np.ndarray, y: np.ndarray, progress: bool = True) -> BCResult:
    """Train one BC net by the recipe in ``cfg``; seeded, without touching torch's global RNG."""
    start = time.perf_counter()
    n = len(x)
    perm = np.random.default_rng(cfg.seed).permutation(n)
    n_val = min(max(1, int(round(cfg.val_frac * n))), n - 1)
    val, tr = np.sort(perm[:n_val]), np.sort(perm[n_val:])
    xt, yt = torch.as_tensor(x[tr], dtype=torch.float32), torch.as_tensor(y[tr], dtype=torch.int64)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        actor = MlpActor(x.shape[1], cfg.hidden, NUM_ACTIONS, activation="relu")
    opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    initial_loss, _ = loss_and_accuracy(actor, x[tr], y[tr])
    best = (float("inf"), copy.deepcopy(actor.state_dict()), 0)
    history: list[dict[str, float]] = []
    bar = tqdm(range(1, cfg.epochs + 1), desc=f"BC {cfg.layout}/{cfg.split}", disable=not progress, leave=True)
    for epoch in bar:
        actor.train()
        order = torch.randperm(len(tr), generator=gen)
        for i in range(0, len(tr), cfg.batch_size):
            idx = order[i:i + cfg.batch_size]
            loss = F.cross_entropy(actor(xt[idx]), yt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        actor.eval()
        tl, ta = loss_and_accuracy(actor, x[tr], y[tr])
        vl, va = loss_and_accuracy(actor, x[val], y[val])
        history.append({"epoch": epoch, "train_loss": tl, "train_acc": ta, "val_loss": vl, "val_acc": va})
        bar.set_postfix(train_loss=f"{tl:.4f}", train_acc=f"{ta:.3f}", val_loss=f"{vl:.4f}", val_acc=f"{va:.3f}")
        if progress:
            tqdm.write(f"epoch {epoch:3d}  train loss {tl:.4f} acc {ta:.3f}  val loss {vl:.4f} acc {va:.3f}")
        if vl < best[0]:
            best = (vl, copy.deepcopy(actor.state_dict()), epoch)
        elif epoch - best[2] >= cfg.patience:
            break
    bar.close()
    actor.load_state_dict(best[1])
    actor.eval()
    return BCResult(actor, tuple(history), initial_loss, best[2], len(tr), n_val, time.perf_counter() - start)


# ----------------------------------------------------------------------------- acting
class BCPolicy(NeuralPolicy):
    """The standard BC human proxy: stochastic softmax sampling plus the reference unstuck rule.

    Memory is per row: row k of every ``act_batch`` call is kitchen k until ``reset()`` (a call
    with a different number of rows also starts afresh; ``reset_rows`` clears single kitchens
    after an auto-reset). One instance plays one seat: use two instances for a BC-BC pair.
    """

    stateless = False   # the unstuck rule remembers each kitchen's recent poses

    def __init__(self, actor: MlpActor, meta: ActorMeta, stochastic: bool = True, seed: int | None = None,
                 unstuck: bool = True, stuck_time: int = 3):
        if ObsType.parse(meta.obs_type) is not ObsType.FEATURIZED or tuple(meta.obs_shape) != (FEATURIZED_SIZE,):
            raise CheckpointError(f"BCPolicy needs a featurized ({FEATURIZED_SIZE},) actor; {meta.name!r} reads "
                                  f"{meta.obs_type} {tuple(meta.obs_shape)}")
        if stuck_time < 1:
            raise ValueError(f"stuck_time must be >= 1, got {stuck_time}")
        super().__init__(actor, meta, stochastic=stochastic, seed=seed)
        self.unstuck, self.stuck_time = unstuck, stuck_time
        self.reset()

    @classmethod
    def load(cls, layout: str, name: str = "human_proxy", root: Path = CHECKPOINTS, **kwargs: Any) -> "BCPolicy":
        """The checkpoint ``root/layout/name``, checked to have been made for ``layout``."""
        actor, meta = load_actor(Path(root) / layout / name, layout=layout)
        return cls(actor, meta, **kwargs)

    def reset(self) -> None:
        self._poses = np.zeros((0, self.stuck_time, 3), np.int64)   # (x, y, facing) in the last states
        self._acts = np.zeros((0, self.stuck_time), np.int64)       # actions taken in them
        self._steps = np.zeros(0, np.int64)                         # steps seen since the row's reset

    def reset_rows(self, rows: np.ndarray) -> None:
        """Forget the history of the given kitchens (an index or boolean mask), e.g. after an auto-reset."""
        if self._steps.size:   # nothing to forget before the first act_batch
            self._steps[rows] = 0

    @torch.no_grad()
    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        obs = self._check(observations, batched=True)
        b = len(obs)
        if b != len(self._steps):   # a new batch shape: a new set of kitchens
            self._poses = np.zeros((b, self.stuck_time, 3), np.int64)
            self._acts = np.zeros((b, self.stuck_time), np.int64)
            self._steps = np.zeros(b, np.int64)
        pose = np.concatenate([obs[:, _XY], obs[:, _ORIENT].argmax(1)[:, None]], axis=1).astype(np.int64)
        probs = torch.softmax(self.actor(torch.from_numpy(obs)), dim=-1)
        if self.unstuck:
            # The reference needs a full history of stuck_time + 1 steps before it may fire.
            stuck = (self._steps > self.stuck_time) & (self._poses == pose[:, None]).all(axis=(1, 2))
            rows = np.flatnonzero(stuck)
            if rows.size:
                keep = torch.ones_like(probs[rows])
                keep[torch.arange(rows.size)[:, None], torch.from_numpy(self._acts[rows])] = 0
                masked = probs[rows] * keep
                total = masked.sum(-1, keepdim=True)
                probs[rows] = torch.where(total > 0, masked / total.clamp_min(1e-30), probs[rows])
        if self.stochastic:
            actions = torch.multinomial(probs, 1, generator=self.generator)[:, 0].numpy()
        else:
            actions = probs.argmax(-1).numpy()
        self._poses = np.concatenate([self._poses[:, 1:], pose[:, None]], axis=1)
        self._acts = np.concatenate([self._acts[:, 1:], actions[:, None]], axis=1)
        self._steps += 1
        return actions


def is_evaluation_only(meta: ActorMeta) -> bool:
    """True for the held-out human proxy, which no training run may use as a partner."""
    return meta.stats.get("role") == EVAL_ONLY_ROLE or meta.config.get("split") == "test"


# ----------------------------------------------------------------------------- building
def _meta(cfg: BCConfig, name: str, layout: str, command: str, stats: dict[str, Any]) -> ActorMeta:
    return ActorMeta(name=name, layout=layout, obs_type=ObsType.FEATURIZED.value, obs_shape=(FEATURIZED_SIZE,),
                     hidden=tuple(cfg.hidden), activation="relu", kind="bc", command=command,
                     config=asdict(cfg), stats=stats)


def build_checkpoint(cfg: BCConfig, name: str, command: str, root: Path = CHECKPOINTS,
                     progress: bool = True) -> tuple[MlpActor, dict[str, Any]]:
    """Train on ``cfg.split``, measure, and save ``root/<layout>/name`` for every layout it serves."""
    x, y = load_split(cfg.split, cfg.layout)
    res = train_bc(cfg, x, y, progress=progress)
    saved = as_saved(res.actor)
    held_x, held_y = load_split(OTHER_SPLIT[cfg.split], cfg.layout)
    best = res.history[res.best_epoch - 1]
    _, held_acc = loss_and_accuracy(saved, held_x, held_y)
    stats: dict[str, Any] = {
        "train_accuracy": round(best["train_acc"], 4), "val_accuracy": round(best["val_acc"], 4),
        "val_loss": round(best["val_loss"], 4),
        "held_out_accuracy": round(held_acc, 4), "held_out_split": OTHER_SPLIT[cfg.split],
        "majority_class_accuracy": {"train": _majority(y), "held_out": _majority(held_y)},   # always-STAY
        "epochs": len(res.history), "best_epoch": res.best_epoch,
        "samples": {"train": res.num_train, "val": res.num_val, "held_out": int(len(held_y))},
        "train_seconds": round(res.seconds, 1),
        "role": EVAL_ONLY_ROLE if cfg.split == "test" else "training partner (BC on the train split)",
        "acting": "BCPolicy: softmax sampling + human_aware_rl 2019 unstuck rule (stuck_time 3)",
        "history": [{k: round(v, 4) for k, v in h.items()} for h in res.history],
    }
    save_actor(saved, _meta(cfg, name, cfg.layout, command, stats), root / cfg.layout / name)
    for lay in TRANSFER_LAYOUTS:
        st = {**stats, "transfer": TRANSFER_NOTE.format(split=cfg.split)}
        save_actor(saved, _meta(cfg, name, lay, command, st), root / lay / name)
    return saved, stats


def _majority(y: np.ndarray) -> float:
    return round(float(np.bincount(y, minlength=NUM_ACTIONS).max() / len(y)), 4)


def _summary(results: tuple[PairResult, ...]) -> dict[str, Any]:
    returns = [r for pr in results for r in pr.returns]
    return {"mean": round(float(np.mean(returns)), 2), "std": round(float(np.std(returns)), 2),
            "episodes": len(returns), "per_seat": [f"{pr.player_0}+{pr.player_1}: {pr.mean:.1f} ± {pr.std:.1f}"
                                                   for pr in results]}


def evaluate_layout(layout: str, root: Path = CHECKPOINTS, episodes: int = 20, seed: int = 0) -> dict[str, Any]:
    """Team reward of bc_train with human_proxy (both seats) and of human_proxy with itself."""
    bc = BCPolicy.load(layout, DEFAULT_NAMES["train"], root)
    hp, hp2 = BCPolicy.load(layout, DEFAULT_NAMES["test"], root), BCPolicy.load(layout, DEFAULT_NAMES["test"], root)
    return {"bc_train+human_proxy": _summary(play_both_seats(layout, bc, hp, episodes, seed)),
            "human_proxy+human_proxy": _summary((play_pair(layout, hp, hp2, episodes, seed),)),
            "horizon": 400, "episodes_per_seat": episodes, "seed": seed}


def record_evaluation(root: Path = CHECKPOINTS, layouts: tuple[str, ...] = (HUMAN_LAYOUT, *TRANSFER_LAYOUTS)
                      ) -> dict[str, Any]:
    """Evaluate the BC pair per layout and write the result into both checkpoints' stats.

    Run after every (re)build, so a checkpoint's ``stats["evaluation"]`` always describes the
    weights now on disk; skipped for a layout that lacks one of the pair.
    """
    out: dict[str, Any] = {}
    for layout in layouts:
        stems = [Path(root) / layout / name for name in DEFAULT_NAMES.values()]
        if not all(stem.with_suffix(".json").exists() for stem in stems):
            continue
        out[layout] = ev = evaluate_layout(layout, root)
        for stem in stems:
            actor, meta = load_actor(stem, layout=layout)
            save_actor(actor, replace(meta, stats={**meta.stats, "evaluation": ev}), stem)
    return out


def build_all(cfg: BCConfig, command: str, root: Path = CHECKPOINTS, progress: bool = True) -> dict[str, Any]:
    """Both splits, every layout, then the pair evaluation written into each checkpoint's stats."""
    report: dict[str, Any] = {}
    for split, name in DEFAULT_NAMES.items():
        report[name] = build_checkpoint(replace(cfg, split=split), name, command, root, progress)[1]
    report.update({f"evaluation/{k}": v for k, v in record_evaluation(root).items()})
    return report


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=sorted(OTHER_SPLIT), default="train")
    p.add_argument("--name", default=None, help="checkpoint name (default: bc_train / human_proxy by split)")
    p.add_argument("--all", action="store_true", help="build bc_train and human_proxy for every layout, then evaluate")
    p.add_argument("--seed", type=int, default=BCConfig.seed)
    p.add_argument("--epochs", type=int, default=BCConfig.epochs)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)   # the recipe is tiny; one thread keeps it deterministic and out of the way
    cfg = BCConfig(split=args.split, seed=args.seed, epochs=args.epochs)
    # The rebuild command; --no-progress changes no output, so it is left out.
    command = config_cli.module_command("baselines.bc", argv, drop=("--no-progress",))
    if args.all:
        report = build_all(cfg, command, progress=not args.no_progress)
        for key, value in report.items():
            value = {k: v for k, v in value.items() if k != "history"}
            print(f"{key}: {value}")
    else:
        name = args.name or DEFAULT_NAMES[args.split]
        stats = build_checkpoint(cfg, name, command, progress=not args.no_progress)[1]
        print({k: v for k, v in stats.items() if k != "history"})
        if name == DEFAULT_NAMES[args.split]:   # a renamed experiment leaves the shipped pair alone
            for layout, ev in record_evaluation().items():
                print(f"evaluation/{layout}: {ev}")


if __name__ == "__main__":
    main()
