"""How often the shipped proposer's sampled plans agree with the data expert, per sampler setting.

    python -m benchmarks.proposer_agreement --layout counter_circuit \
        --data runs/counter_circuit/data_scripted_counter_passer [--windows 400] [--samples 5] [--json PATH]

Why: DiZCo's search keeps candidate 0 (an arbitrary proposer sample) whenever every candidate's
grounded return ties, which is most searches, so the agent plays largely as its proposer samples.
This asks whether the sampling itself (solver, steps, guidance, reward-to-go) or the choice among
several samples could make those plans closer to the expert the proposer imitates.

For ``--windows`` windows drawn (seeded) from the held-out split training never saw
(``train_models.held_out_split``), each ``VARIANTS`` row samples ``--samples`` plans per window
exactly as the planner does (``LearnedProposer`` with that variant's ``PlannerConfig``) and
reports, against the expert's labels of the window:

- ``first``: share of sampled plans whose first action is the expert's (the action that is played
  when re-planning every step); ``first4``: share of the first 4 steps that agree;
- ``mode``: share of windows where the most common first action among the samples (ties: the
  earliest sample's) is the expert's - what a majority vote over the candidates would play;
- ``any``: share of windows where at least one sample's first action is the expert's - the most
  any choice among the samples could reach;
- ``first_near`` / ``first_far``: ``first`` over the windows with the partner within
  ``NEAR_CELLS`` cells of the ego (Manhattan) / farther; ``first_still``: over those where the
  ego's cell and facing have not changed in the last 2 steps; ``first_parked``: over those where the
  partner has stood on one cell for ``PARKED_STEPS`` steps, which the scripted experts answer by
  using other dispensers and pots, and which the proposer's history (4 past states) is one state
  too short to see. Why: the scripted experts draw at random only around the partner (how long to
  wait for it, where to step aside), and remember more than the proposer's history holds.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from tqdm import tqdm

from baselines.config_cli import module_command
from baselines.scripted import PARKED_STEPS
from dizco_agent.config import PlannerConfig, SamplerConfig
from dizco_agent.policy import CHECKPOINTS, LearnedProposer
from dizco_agent.train import load_model
from dizco_agent.train_models import held_out_split
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.overcooked.lossless import CHANNELS


@dataclass(frozen=True)
class Variant:
    name: str
    what: str
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    guidance: float | None = None          # None: PlannerConfig's proposer_guidance
    reward_to_go: float | None = None      # None: PlannerConfig's reward_to_go

    def planner(self) -> PlannerConfig:
        base = PlannerConfig()
        return replace(base, sampler=self.sampler,
                       proposer_guidance=base.proposer_guidance if self.guidance is None else self.guidance,
                       reward_to_go=base.reward_to_go if self.reward_to_go is None else self.reward_to_go)


VARIANTS: tuple[Variant, ...] = (
    Variant("default", "the shipped planner's sampling (4 Euler steps, guidance 1.5, reward-to-go 80)"),
    Variant("euler8", "8 Euler steps", sampler=SamplerConfig(steps=8)),
    Variant("euler3", "3 Euler steps (a cheaper real-time planner)", sampler=SamplerConfig(steps=3)),
    Variant("euler2", "2 Euler steps (a cheaper real-time planner)", sampler=SamplerConfig(steps=2)),
    Variant("heun4", "4 Heun steps", sampler=SamplerConfig(solver="heun")),
    Variant("guidance1", "CFG weight 1.0 on the reward-to-go", guidance=1.0),
    Variant("guidance2.5", "CFG weight 2.5", guidance=2.5),
    Variant("rtg60", "reward-to-go 60", reward_to_go=60.0),
    Variant("rtg120", "reward-to-go 120", reward_to_go=120.0),
)
_BY_NAME = {v.name: v for v in VARIANTS}


NEAR_CELLS = 2
_EGO_LOC, _PARTNER_LOC = CHANNELS.index("player_i_loc"), CHANNELS.index("player_j_loc")
_EGO_POSE = [_EGO_LOC] + [CHANNELS.index(f"player_i_orientation_{k}") for k in range(4)]   # cell and facing


def situations(states: np.ndarray, histories: np.ndarray) -> dict[str, np.ndarray]:
    """(W,) masks of windows with the partner near the ego (``near``), with the ego unmoved over its
    last 2 steps (``still``) and with the partner on one cell for its last ``PARKED_STEPS`` steps
    (``parked``; False where the history is shorter), from ``states`` (W, X, Y, 26) and
    ``histories`` (W, N+1, X, Y, 26)."""
    w = len(states)
    ego = np.argwhere(states[..., _EGO_LOC].reshape(w, -1) > 0.5)[:, 1]
    partner = np.argwhere(states[..., _PARTNER_LOC].reshape(w, -1) > 0.5)[:, 1]
    height = states.shape[2]
    dist = np.abs(ego // height - partner // height) + np.abs(ego % height - partner % height)
    pose = histories[:, -3:][..., _EGO_POSE].reshape(w, 3, -1)
    still = (pose == pose[:, -1:]).all(axis=(1, 2))
    parked = np.zeros(w, bool)
    if histories.shape[1] > PARKED_STEPS:
        seat = histories[:, -(PARKED_STEPS + 1):, ..., _PARTNER_LOC].reshape(w, PARKED_STEPS + 1, -1)
        parked = (seat == seat[:, -1:]).all(axis=(1, 2))
    return {"near": dist <= NEAR_CELLS, "still": still, "parked": parked}


def agreement(plans: np.ndarray, labels: np.ndarray, prefix: int = 4,
              masks: dict[str, np.ndarray] | None = None) -> dict[str, float]:
    """Agreement of ``plans`` (W, I, H) sampled for W windows with the expert's ``labels`` (W, H);
    ``masks`` (from ``situations``) add ``first_near``, ``first_far``, ``first_still`` and
    ``first_parked`` (None where a subset is empty)."""
    plans, labels = np.asarray(plans), np.asarray(labels)
    if plans.ndim != 3 or labels.shape != (plans.shape[0], plans.shape[2]):
        raise ValueError(f"plans must be (W, I, H) and labels (W, H); got {plans.shape} and {labels.shape}")
    first = plans[:, :, 0]                                              # (W, I)
    hit = first == labels[:, :1]
    votes = (first[:, :, None] == first[:, None, :]).sum(axis=2)        # (W, I): samples sharing i's action
    mode = first[np.arange(len(first)), votes.argmax(axis=1)]           # argmax: the earliest of the most common
    out = {"first": float(hit.mean()), "first4": float((plans[:, :, :prefix] == labels[:, None, :prefix]).mean()),
           "mode": float((mode == labels[:, 0]).mean()), "any": float(hit.any(axis=1).mean())}
    for name, mask in ({} if masks is None else {"near": masks["near"], "far": ~masks["near"],
                                                  "still": masks["still"], "parked": masks["parked"]}).items():
        out[f"first_{name}"] = float(hit[mask].mean()) if mask.any() else None
        out[f"windows_{name}"] = int(mask.sum())
    return out


def proposer_agreement(layout: str, data: str, windows: int = 400, samples: int = 5, seed: int = 0,
                       variants: tuple[str, ...] = tuple(_BY_NAME), progress: bool = True) -> dict:
    unknown = [v for v in variants if v not in _BY_NAME]
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown}; valid: {', '.join(_BY_NAME)}")
    if samples < 1 or windows < 1:
        raise ValueError(f"windows and samples must be >= 1, got {windows} and {samples}")
    model, meta = load_model(CHECKPOINTS / layout / "proposer", kind="proposer", layout=layout, device="cpu")
    # Windows keep PARKED_STEPS past states to find a parked partner; the proposer sees its own
    # history, the last ones (the split is by episode, so the windows are the same either way).
    _, held = held_out_split(layout, model.cfg.horizon, max(model.cfg.history, PARKED_STEPS), data,
                             expert_labels=True)
    keep = model.cfg.history + 1
    idx = np.random.default_rng(seed).choice(len(held), min(windows, len(held)), replace=False)
    batch = held.batch(idx)
    masks = situations(batch["state"], batch["history"])
    rows = []
    for name in tqdm(variants, desc=f"proposer agreement {layout}", disable=not progress):
        v = _BY_NAME[name]
        cfg = v.planner()
        proposer = LearnedProposer(model, cfg)
        # Window k's noise seed is k in every variant, so variants differ only by their setting.
        plans = np.stack([proposer.propose(batch["history"][k][-keep:], cfg.reward_to_go, samples, seed=k)
                          for k in range(len(idx))])
        rows.append({"variant": name, "what": v.what, **agreement(plans, batch["ego_actions"], masks=masks)})
    return {"layout": layout, "data": data, "model_command": meta["command"], "windows": int(len(idx)),
            "held_out_windows": int(len(held)), "samples": samples, "seed": seed, "rows": rows}


def markdown(result: dict) -> str:
    lines = [f"{result['layout']}: {result['windows']} held-out windows, {result['samples']} samples each",
             "| variant | first action | first 4 | majority of samples | any sample | partner near / far | ego still "
             "| partner parked |", "|---|---|---|---|---|---|---|---|"]

    def pct(x):
        return "-" if x is None else f"{x:.1%}"
    lines += [f"| {r['variant']} | {r['first']:.1%} | {r['first4']:.1%} | {r['mode']:.1%} | {r['any']:.1%} | "
              f"{pct(r['first_near'])} / {pct(r['first_far'])} | {pct(r['first_still'])} | {pct(r['first_parked'])} |"
              for r in result["rows"]]
    r0 = result["rows"][0]
    lines.append(f"(windows: partner within {NEAR_CELLS} cells {r0['windows_near']}, farther {r0['windows_far']}, "
                 f"ego still {r0['windows_still']}, partner parked {r0['windows_parked']})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layout", default="counter_circuit")
    p.add_argument("--data", required=True, help="the expert dataset folder the proposer learned from")
    p.add_argument("--windows", type=int, default=400)
    p.add_argument("--samples", type=int, default=5, help="plans per window (the planner's I)")
    p.add_argument("--variants", nargs="+", default=list(_BY_NAME), choices=list(_BY_NAME))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="write the figures here")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    r = proposer_agreement(args.layout, args.data, args.windows, args.samples, args.seed, tuple(args.variants),
                           progress=not args.no_progress)
    r["command"] = module_command("benchmarks.proposer_agreement", argv)
    print(markdown(r))
    if args.json:
        atomic_write_json(args.json, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
