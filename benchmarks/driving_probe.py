"""What the driving world model predicts in three canonical scenes, alone and composed.

    python -m benchmarks.driving_probe [--world-model STEM] [--samples 64] [--json PATH]

The ego drives at 30 m/s in the right lane (y = 4 m, x = 100 m). The scenes:

- ``ahead``: a car 30 m ahead in its lane at 15 m/s (it must change lane or brake);
- ``beside``: a car level with it in the left lane at 30 m/s (it must not change lane left);
- ``composed``: both, the two per-vehicle terms composed as the planner does (eq. 5, w = 1);
- ``unconditional``: no other car (the term every composition is built around).

For each, over ``--samples`` sampled futures: the share that is in the left lane 2 s later
(``left_lane``: y < 2 m), the share slower than 27 m/s 2 s later (``braked``), and the mean speed
3 s later. A composition that works would, in ``composed``, keep the braking of ``ahead`` and
drop its lane changes (the car beside forbids them). Seeded: the same model prints the same.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch

from dizco_agent.config import SamplerConfig
from dizco_agent.driving.train import DEFAULT_MODEL, load_world_model
from dizco_agent.driving.world_model import DrivingWorldModel
from dizco_envs.atomic_file import atomic_write_json

EGO = [1.0, 100.0, 4.0, 30.0, 0.0, 1.0, 0.0]
AHEAD = [1.0, 130.0, 4.0, 15.0, 0.0, 1.0, 0.0]
BESIDE = [1.0, 100.0, 0.0, 30.0, 0.0, 1.0, 0.0]
SCENES = {"unconditional": [], "ahead": [AHEAD], "beside": [BESIDE], "composed": [AHEAD, BESIDE]}
LEFT_LANE_Y = 2.0          # m: the left lane's centre is 0, the right lane's 4
BRAKED_BELOW = 27.0        # m/s


def probe(model: DrivingWorldModel, samples: int = 64, sampler_steps: int = 4, seed: int = 0) -> list[dict]:
    """One row per scene: its name, the number of other cars and the three statistics."""
    rows = []
    ego = torch.tensor([EGO])
    for name, others in SCENES.items():
        cond = torch.tensor([others], dtype=torch.float32).reshape(1, len(others), len(EGO))
        g = torch.Generator().manual_seed(seed)
        x = model.sample(ego, cond, n=samples, sampler=SamplerConfig(steps=sampler_steps), generator=g)[0].numpy()
        rows.append({"scene": name, "others": len(others),
                     "left_lane": float((x[:, 1, 2] < LEFT_LANE_Y).mean()),
                     "braked": float((x[:, 1, 3] < BRAKED_BELOW).mean()),
                     "speed_3s": float(x[:, 2, 3].mean())})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.driving_probe", description=__doc__.split("\n\n")[0])
    p.add_argument("--world-model", default=str(DEFAULT_MODEL), help="exported model stem")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--sampler-steps", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if a.samples < 1:
        p.error("--samples must be >= 1")
    torch.set_num_threads(1)
    model, meta = load_world_model(a.world_model)
    rows = probe(model, a.samples, a.sampler_steps, a.seed)
    print(f"{'scene':14s} {'left lane':>9s} {'braked':>7s} {'speed 3 s':>9s}   ({a.samples} samples, "
          f"{Path(a.world_model).name})")
    for r in rows:
        print(f"{r['scene']:14s} {r['left_lane']:9.2f} {r['braked']:7.2f} {r['speed_3s']:9.1f}")
    if a.json:
        atomic_write_json(Path(a.json), {"world_model": meta.get("command"), "samples": a.samples, "seed": a.seed,
                                         "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
