"""World model accuracy over the horizon (paper Fig. 4b) and action controllability (Fig. 4c).

Why these two: search trusts the world model twice - to imagine what a plan leads to
(accuracy) and to imagine a DIFFERENT future for a different plan (controllability); a model
that ignores its action condition can be accurate on average and still useless for search.

Accuracy: held-out dataset windows (``train_models.held_out_split``, whole episodes the
models never saw), only windows whose 32 future steps lie inside the episode. The world model
imagines s_{t+1..t+H} from s_t, the TRUE ego actions and the true partner id (or the dropped
id, ``--partner-condition dropped``), with the planner's guidance weight and sampler. Step k
matches when the decoded dynamic planes (20 x W x H, integers) equal the true ones exactly;
also reported: the mean number of mismatching cells. The "persistence" baseline (predict that
nothing changes: s_t for every step) shows what the numbers would be for a model that learned
nothing but copying.

Controllability: for held-out windows, the true plan and the plans whose FIRST action is
replaced by each other action (6 conditioning first actions per window). The imagined
s_{t+1} is grounded by inverse dynamics from the real decoded s_t; a sample is controlled
when the inferred ego action is the conditioning action, or an action whose real successor
(under the partner action inverse dynamics inferred) is identical to the conditioning
action's (e.g. INTERACT facing an empty floor cell and STAY). ``exact_rate`` counts only the
first case.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from dizco_agent.config import DYNAMIC_CHANNELS, PlannerConfig
from dizco_agent.dataset import default_data_dir, dynamic_planes
from dizco_agent.windows import WindowDataset
from dizco_agent.planning.inverse_dynamics import InverseDynamics
from dizco_envs.overcooked.constants import NUM_ACTIONS, Action
from dizco_envs.overcooked.decode import decode_lossless
from dizco_envs.overcooked.lossless import CHANNELS

from .ablation_common import Models, add_common, new_figure, save_figure

REPORT_STEPS = (1, 2, 4, 8, 16, 32)
EGO_LOC = DYNAMIC_CHANNELS.index(CHANNELS.index("player_i_loc"))   # in the generated (dynamic) planes


def add_world_model(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=None, partners=None)
    p.add_argument("--windows", type=int, default=256, help="held-out windows for accuracy")
    p.add_argument("--control-windows", type=int, default=64, help="held-out windows for controllability")
    p.add_argument("--samples", type=int, default=1, help="imagined futures per window (and per first action)")
    p.add_argument("--batch", type=int, default=32, help="futures per world model call")
    p.add_argument("--guidance", type=float, default=PlannerConfig().world_guidance, help="CFG weight")
    p.add_argument("--sampler-steps", type=int, default=PlannerConfig().sampler.steps)
    p.add_argument("--partner-condition", choices=("true", "dropped"), default="true")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--data", type=Path,
                        help="use every window of this shard folder instead of the held-out split (smoke tests only)")
    source.add_argument("--held-out-of", type=Path, metavar="DIR",
                        help="the held-out split of this dataset instead of runs/<layout>/data (e.g. the data of "
                             "another expert, made with dizco data dizco --expert NAME --out DIR)")


def load_windows(args: argparse.Namespace, horizon: int) -> tuple[WindowDataset, str]:
    if args.data is not None:
        return WindowDataset(args.data, horizon=horizon, history=0), f"all episodes of {args.data.name}/ (--data)"
    from dizco_agent.train_models import HELD_OUT_FRAC, held_out_split
    folder = args.held_out_of if args.held_out_of is not None else default_data_dir(args.layout)
    try:
        _, held = held_out_split(args.layout, horizon, 0, data=folder)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"error: {e}") from None
    return held, f"held-out split of {folder.as_posix()} ({HELD_OUT_FRAC:.0%} of episodes per partner, seed 0)"


def pick_windows(data: WindowDataset, n: int, seed: int) -> np.ndarray:
    """``n`` random window indices whose whole future lies inside the episode (no padding)."""
    order = np.random.default_rng(seed).permutation(len(data))
    keep: list[int] = []
    for chunk in np.array_split(order, max(1, len(order) // 256)):
        keep.extend(chunk[data.batch(chunk)["mask"].all(axis=1)].tolist())
        if len(keep) >= n:
            break
    if not keep:
        raise SystemExit(f"error: no window of {data.horizon} future steps fits inside the episodes")
    return np.array(keep[:n], np.int64)


def _chunks(x: np.ndarray, size: int):
    for a in range(0, len(x), max(1, size)):
        yield x[a:a + max(1, size)]


class Imagine:
    """The world model's decoded futures for a batch of windows (dynamic planes, integers)."""

    def __init__(self, world, args: argparse.Namespace, seed: int):
        self.world, self.true_partner = world, args.partner_condition == "true"
        self.sampler = replace(PlannerConfig().sampler, steps=args.sampler_steps)
        self.guidance = {"actions": args.guidance} | ({"partner": args.guidance} if self.true_partner else {})
        self.gen = torch.Generator(device=world.device).manual_seed(seed)

    def __call__(self, state: np.ndarray, actions: np.ndarray, partner: np.ndarray) -> np.ndarray:
        if self.true_partner and partner.max() >= self.world.cfg.num_partners:
            raise SystemExit(f"error: the data has partner id {partner.max()}, the world model knows "
                             f"{self.world.cfg.num_partners} ids")
        x = self.world.sample(state, actions, partner if self.true_partner else None, self.sampler,
                              self.guidance, self.gen)
        return dynamic_planes(self.world.decode_planes(x).cpu().numpy())      # (B, H, 20, W, H)


def _curve(values: np.ndarray) -> dict:
    """(N, H) per-sample values -> mean and std per step, with the sample count."""
    return {"mean": values.mean(axis=0).round(4).tolist(), "std": values.std(axis=0).round(4).tolist(),
            "n": int(values.shape[0])}


def accuracy(imagine: Imagine, data: WindowDataset, idx: np.ndarray, samples: int, batch: int) -> dict:
    wrong, still, ego_moved, ego_wrong = [], [], [], []
    for chunk in _chunks(idx, batch // samples):
        b = data.batch(chunk)
        def rep(a):
            return np.repeat(a, samples, axis=0)
        pred = imagine(rep(b["state"]), rep(b["ego_actions"]), rep(b["partner_id"]))
        truth = rep(b["future"])
        wrong.append((pred != truth).reshape(*truth.shape[:2], -1).sum(axis=2))
        s0 = dynamic_planes(b["state"])[:, None]
        still.append((s0 != b["future"]).reshape(*b["future"].shape[:2], -1).sum(axis=2))
        # The ego's own location after the first action: set by that action unless the partner
        # is in the way, so it shows how far the model follows the plan.
        ego_moved.append((truth[:, 0, EGO_LOC] != rep(s0)[:, 0, EGO_LOC]).any(axis=(1, 2)))
        ego_wrong.append((pred[:, 0, EGO_LOC] != truth[:, 0, EGO_LOC]).any(axis=(1, 2)))
    moved, ego_bad = np.concatenate(ego_moved), np.concatenate(ego_wrong)
    wrong_a, still_a = np.concatenate(wrong).astype(float), np.concatenate(still).astype(float)
    return {"steps": list(range(1, wrong_a.shape[1] + 1)), "windows": int(len(idx)), "samples_per_window": samples,
            "cells_per_frame": int(np.prod(data.batch(idx[:1])["future"].shape[2:])),
            "state_match": _curve((wrong_a == 0).astype(float)), "mismatch_cells": _curve(wrong_a),
            "persistence": {"state_match": _curve((still_a == 0).astype(float)), "mismatch_cells": _curve(still_a)},
            "ego_first_step_wrong": {"when_moved": float(ego_bad[moved].mean()) if moved.any() else None,
                                     "when_still": float(ego_bad[~moved].mean()) if (~moved).any() else None,
                                     "moved": int(moved.sum()), "n": int(moved.size)}}


def _rate(ok: np.ndarray, exact: np.ndarray) -> dict:
    return {"rate": float(ok.mean()), "std": float(ok.std()), "exact_rate": float(exact.mean()), "n": int(ok.size)}


def controllability(imagine: Imagine, data: WindowDataset, idx: np.ndarray, samples: int, batch: int) -> dict:
    inverse = InverseDynamics(data.layout, horizon=data.num_steps)
    rows = []   # (conditioning action, is the true first action, exact, controlled)
    per = NUM_ACTIONS * samples
    for chunk in _chunks(idx, batch // per):
        b = data.batch(chunk)
        cond = np.tile(np.repeat(np.arange(NUM_ACTIONS), samples), len(chunk))
        actions = np.repeat(b["ego_actions"], per, axis=0)
        actions[:, 0] = cond
        first = imagine(np.repeat(b["state"], per, axis=0), actions, np.repeat(b["partner_id"], per, axis=0))[:, 0]
        for w in range(len(chunk)):
            real = decode_lossless(data.layout, b["state"][w][None], timestep=int(b["timestep"][w]))
            succ = inverse.successors(real, 0).planes
            for r in range(w * per, (w + 1) * per):
                a = int(cond[r])
                inf = inverse.infer(real, first[r], 0)
                p = inf.partner_action
                same = np.array_equal(succ[inf.ego_action * NUM_ACTIONS + p], succ[a * NUM_ACTIONS + p])
                rows.append((a, a == int(b["ego_actions"][w, 0]), inf.ego_action == a, same))
    r = np.array(rows, dtype=np.int64)
    act, true, exact, ok = r[:, 0], r[:, 1].astype(bool), r[:, 2].astype(bool), r[:, 3].astype(bool)
    return {"windows": int(len(idx)), "samples_per_action": samples, "overall": _rate(ok, exact),
            "true_first_action": _rate(ok[true], exact[true]), "replaced_first_action": _rate(ok[~true], exact[~true]),
            "per_action": [{"action": Action(a).name, **_rate(ok[act == a], exact[act == a])}
                           for a in range(NUM_ACTIONS)]}


def run_world_model(args: argparse.Namespace, models: Models) -> dict:
    world = models.world
    data, source = load_windows(args, int(world.cfg.horizon))
    if data.layout.name != args.layout:
        raise SystemExit(f"error: the windows are of layout {data.layout.name!r}, not {args.layout!r}")
    acc_idx = pick_windows(data, args.windows, args.seed)
    ctl_idx = pick_windows(data, args.control_windows, args.seed + 1)
    return {"data": source, "episodes_in_data": int(data.num_episodes),
            "partner_condition": args.partner_condition, "guidance": args.guidance,
            "sampler_steps": args.sampler_steps,
            "accuracy": accuracy(Imagine(world, args, args.seed), data, acc_idx, args.samples, args.batch),
            "controllability": controllability(Imagine(world, args, args.seed + 1), data, ctl_idx, args.samples,
                                               args.batch)}


def markdown_world_model(result: dict) -> str:
    acc, ctl = result["accuracy"], result["controllability"]
    sm, mc = acc["state_match"], acc["mismatch_cells"]
    ps, pm = acc["persistence"]["state_match"], acc["persistence"]["mismatch_cells"]
    lines = [f"accuracy: {acc['windows']} windows x {acc['samples_per_window']} samples (n={sm['n']}), "
             f"{acc['cells_per_frame']} cells per frame; data: {result['data']}",
             "| step | state match | mismatching cells | persistence match | persistence cells |",
             "|---|---|---|---|---|"]
    for k in (s for s in REPORT_STEPS if s <= len(acc["steps"])):
        i = k - 1
        lines.append(f"| {k} | {sm['mean'][i]:.3f} ± {sm['std'][i]:.3f} | {mc['mean'][i]:.2f} ± {mc['std'][i]:.2f} "
                     f"| {ps['mean'][i]:.3f} | {pm['mean'][i]:.2f} |")
    ego = acc["ego_first_step_wrong"]
    if ego["when_moved"] is not None:
        lines += ["", f"ego location after the first action wrong: {ego['when_moved']:.1%} of the {ego['moved']} "
                      f"windows where the ego moved, {ego['when_still'] or 0:.1%} of the others"]
    lines += ["", f"controllability: {ctl['windows']} windows x 6 first actions x {ctl['samples_per_action']} samples",
              "| conditioning first action | controlled | exact action | n |", "|---|---|---|---|"]
    for name, r in ([(a["action"], a) for a in ctl["per_action"]]
                    + [("true first action", ctl["true_first_action"]),
                       ("replaced first action", ctl["replaced_first_action"]), ("all", ctl["overall"])]):
        lines.append(f"| {name} | {r['rate']:.3f} ± {r['std']:.3f} | {r['exact_rate']:.3f} | {r['n']} |")
    return "\n".join(lines)


def plot_world_model(result: dict, png: Path) -> None:
    acc, ctl = result["accuracy"], result["controllability"]
    plt, fig, axes = new_figure(3, width=4.5)
    steps = np.array(acc["steps"])
    for ax, key, label in ((axes[0], "state_match", "state match rate"),
                           (axes[1], "mismatch_cells", "mismatching cells per frame")):
        m, s = np.array(acc[key]["mean"]), np.array(acc[key]["std"])
        ax.plot(steps, m, marker=".", label="world model")
        ax.fill_between(steps, np.maximum(m - s, 0), np.minimum(m + s, 1) if key == "state_match" else m + s,
                        alpha=0.2, label="± std")
        ax.plot(steps, acc["persistence"][key]["mean"], "--", color="gray", label="persistence (s_t)")
        ax.set_xlabel("imagined step")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    axes[0].set_title(f"Fig. 4b: held-out windows (n={acc['state_match']['n']})", fontsize=9)
    bars = ctl["per_action"] + [dict(ctl["overall"], action="all")]
    x = np.arange(len(bars))
    axes[2].bar(x - 0.2, [b["rate"] for b in bars], 0.4, label="controlled")
    axes[2].bar(x + 0.2, [b["exact_rate"] for b in bars], 0.4, label="exact action")
    axes[2].axhline(1 / NUM_ACTIONS, ls=":", color="gray", label="1/6")
    axes[2].set_xticks(x, [b["action"] for b in bars], rotation=30, fontsize=7)
    axes[2].set_ylim(0, 1.05)
    axes[2].set_ylabel("fraction of samples")
    axes[2].set_title(f"Fig. 4c: controllability (n={ctl['overall']['n']})", fontsize=9)
    axes[2].legend(fontsize=7)
    save_figure(plt, fig, png, result)
