"""DAgger data for the action proposer: the learner drives, the expert labels what it meets.

Why: the proposer imitates an expert from the expert's own games, so it never sees the states
its own mistakes lead to, and errors compound (the proposer alone scores well below its data
expert). The scripted experts are oracles that can play from any state, so the fix of Ross et
al. (2011) applies: roll out with the learner in the seat, let the expert correct it, and add
the corrections to the data.

Here the ego seat alternates between the learner (the proposer alone, exactly as
``ProposerOnlyPolicy`` plays it: one plan per ``plan_steps`` from the last N + 1 states,
reward-to-go and guidance of ``PlannerConfig``) for a random ``learner_min_steps`` ..
``learner_max_steps`` steps and the expert for ``expert_steps``; every kitchen starts at a
random phase. The expert plans every state, played or not (``label_every_step``), and its
action is the label: a proposer window is then the expert's answer at each state along the
learner's path. A scripted expert is told which action was played instead of its own
(``ScriptedPolicy.overridden``), so its memory of its own moves stays true. With
``label_every_step=False`` only the expert's own steps are labelled (and its memory misses the
learner's steps: a first version, kept for comparison).

Shards are those of ``dizco data dizco`` plus ``ego_expert`` and ``ego_label`` (E, T): the
world model may learn the played actions of every step, the proposer the labels
(``WindowDataset(expert_labels=True)``, the loss masked to labelled steps).

    python -m dizco_agent.dagger --layout counter_circuit --expert scripted_counter_passer \\
        --learner dizco_agent/checkpoints/counter_circuit/proposer_round0 \\
        --episodes-per-partner 24 --out runs/counter_circuit/dagger2_scripted_counter_passer

Resumable like the expert data (a partner's shards are written atomically, finished partners
are skipped); ``dagger.json`` records the learner (file hash) and the schedule, and a rerun
into a folder made with another learner or schedule is refused.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from baselines import config_cli
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.overcooked.constants import Action

from .config import DataConfig, PlannerConfig
from .dataset import format_summary, generate
from .policy import CHECKPOINTS


@dataclass(frozen=True)
class DaggerConfig:
    layout: str = "counter_circuit"
    expert: str = "scripted_counter_passer"
    learner: str = ""                  # exported proposer stem; "" = the shipped one of the layout
    episodes_per_partner: int = 16
    horizon: int = 400
    seed: int = 1                      # the expert data uses seed 0: other episodes
    learner_min_steps: int = 16        # a learner segment lasts U[min, max] steps ...
    learner_max_steps: int = 96        # ... long enough to drift into its own mistakes
    expert_steps: int = 32             # then the expert plays H steps (its recoveries are data too)
    label_every_step: bool = True      # the expert labels the learner's states too (see above)
    # The learner re-plans every this many steps. 2: the shipped DAgger data were made so when that
    # was the planner's default (PlannerConfig.plan_steps is 1 since), so their command reproduces
    # them; 1 plays the learner as the shipped proposer alone and DiZCo now play.
    learner_plan_steps: int = 2

    def learner_path(self) -> Path:
        return Path(self.learner) if self.learner else CHECKPOINTS / self.layout / "proposer"

    def learner_planner(self) -> PlannerConfig:
        """The planner settings the learner samples with (``learner_plan_steps``, else the defaults)."""
        if self.learner_plan_steps < 1:
            raise ValueError(f"learner_plan_steps must be >= 1, got {self.learner_plan_steps}")
        return PlannerConfig(plan_steps=self.learner_plan_steps)


class ProposerLearner:
    """The proposer alone, batched over the kitchens of one rollout, on a learner/expert schedule.

    ``step(views)`` takes the ego-view lossless planes of every kitchen (B, W, H, 26) and
    returns (actions (B,), played (B,) bool): where ``played`` the learner's action is taken,
    elsewhere the expert's.
    """

    def __init__(self, model, cfg: DaggerConfig, planner: PlannerConfig | None = None):
        if not 1 <= cfg.learner_min_steps <= cfg.learner_max_steps:
            raise ValueError(f"learner steps must satisfy 1 <= min <= max, got "
                             f"{cfg.learner_min_steps}..{cfg.learner_max_steps}")
        if cfg.expert_steps < 1:
            raise ValueError(f"expert_steps must be >= 1, got {cfg.expert_steps}")
        self.model, self.cfg = model, cfg
        self.planner = planner if planner is not None else cfg.learner_planner()
        self.labels_every_step = cfg.label_every_step
        self.history_len = int(model.cfg.history) + 1

    def describe(self) -> dict:
        """What the shard's meta records about the learner."""
        p = self.planner
        return {"dagger": asdict(self.cfg), "reward_to_go": p.reward_to_go, "plan_steps": p.plan_steps,
                "guidance": p.proposer_guidance, "sampler": asdict(p.sampler)}

    def begin(self, rows: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator(device=self.model.device).manual_seed(seed)
        self.history: np.ndarray | None = None
        self.learner_turn = self.rng.random(rows) < 0.5
        self.left = np.array([self.rng.integers(1, self._length(turn) + 1) for turn in self.learner_turn])
        self.queue: list[list[int]] = [[] for _ in range(rows)]

    def _length(self, learner_turn: bool) -> int:
        c = self.cfg
        return int(self.rng.integers(c.learner_min_steps, c.learner_max_steps + 1)) if learner_turn else c.expert_steps

    def step(self, views: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        views = np.asarray(views, np.float32)
        if self.history is None:            # an episode start repeats the first state
            self.history = np.repeat(views[:, None], self.history_len, axis=1)
        else:
            self.history = np.concatenate([self.history[:, 1:], views[:, None]], axis=1)
        played = self.learner_turn.copy()
        need = np.flatnonzero(played & np.array([not q for q in self.queue]))
        if need.size:
            p = self.planner
            plans = self.model.sample(self.history[need], rtg=p.reward_to_go, n_samples=1, sampler_cfg=p.sampler,
                                      guidance=p.proposer_guidance, generator=self.gen).cpu().numpy()
            for row, plan in zip(need, plans):
                self.queue[row] = [int(a) for a in plan[: p.plan_steps]]
        actions = np.full(len(views), int(Action.STAY), np.int64)
        for row in np.flatnonzero(played):
            actions[row] = self.queue[row].pop(0)
        self.left -= 1
        for row in np.flatnonzero(self.left == 0):     # hand the seat over; a new learner turn replans
            self.learner_turn[row] = not self.learner_turn[row]
            self.left[row] = self._length(bool(self.learner_turn[row]))
            self.queue[row] = []
        return actions, played


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_dagger_config(folder: Path, doc: dict) -> None:
    path = folder / "dagger.json"
    if path.exists():
        old = json.loads(path.read_text())
        if old != doc:
            raise ValueError(f"{folder} holds DAgger data of another learner or schedule ({old}); "
                             f"use another --out or remove it")
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, doc)


def generate_dagger(cfg: DaggerConfig, out: str | Path, partners=None, progress: bool = True,
                    planner: PlannerConfig | None = None) -> dict:
    """Write the DAgger shards of every training partner into ``out``; returns the summary."""
    from .train import load_model
    stem = cfg.learner_path()
    model, meta = load_model(stem, kind="proposer", layout=cfg.layout)
    learner = ProposerLearner(model, cfg, planner)
    folder = Path(out)
    _check_dagger_config(folder, {**learner.describe(), "learner_command": meta.get("command"),
                                  "learner_sha256": _sha256(stem.with_suffix(".safetensors"))})
    data = DataConfig(layout=cfg.layout, expert=cfg.expert, episodes_per_partner=cfg.episodes_per_partner,
                      episodes_per_shard=cfg.episodes_per_partner, horizon=cfg.horizon, seed=cfg.seed)
    return generate(data, out=folder, partners=partners, progress=progress, learner=learner)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dizco_agent.dagger", description=__doc__.split("\n\n")[0])
    config_cli.add_flags(parser, DaggerConfig)   # e.g. --label-every-step / --no-label-every-step
    parser.add_argument("--out", required=True, help="output folder, e.g. runs/<layout>/dagger1_<expert>")
    parser.add_argument("--partners", help="comma-separated names instead of the manifest (smoke runs only)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = config_cli.from_args(DaggerConfig, args)
    partners = args.partners.split(",") if args.partners else None
    summary = generate_dagger(cfg, args.out, partners=partners, progress=not args.no_progress)
    print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
