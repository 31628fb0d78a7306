"""How well the shipped state value V predicts the return that followed, on held-out episodes.

    python -m benchmarks.value_accuracy --layout counter_circuit \
        --data runs/counter_circuit/data_scripted_counter_passer [--windows 3000] [--json PATH]

The held-out split is the one training never saw (``train_models.held_out_split``: 5% of the
episodes, by episode, fixed seed). For ``--windows`` windows drawn from it (seeded) it compares V(s_t)
with its training target (the shaped return of the next H steps, ``ValueModel.targets``) and
prints and writes: the target's mean and std, RMSE, R^2 (1 - MSE / variance) and the correlation.
The data folder must be the one the model was trained on (its ``value.json`` command names it).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from baselines.config_cli import module_command
from dizco_agent.policy import CHECKPOINTS
from dizco_agent.train import load_model
from dizco_agent.train_models import held_out_split
from dizco_envs.atomic_file import atomic_write_json


def value_accuracy(layout: str, data: str, windows: int = 3000, seed: int = 0) -> dict:
    value, meta = load_model(CHECKPOINTS / layout / "value", kind="value", layout=layout)
    _, held = held_out_split(layout, value.cfg.horizon, 0, data)
    idx = np.random.default_rng(seed).choice(len(held), min(windows, len(held)), replace=False)
    batch = {k: torch.as_tensor(v) for k, v in held.batch(idx).items() if isinstance(v, np.ndarray)}
    with torch.no_grad():
        target, pred = value.targets(batch).double(), value(batch["state"]).double()
    mse = float(((pred - target) ** 2).mean())
    return {"layout": layout, "data": data, "model_command": meta["command"], "windows": int(len(idx)),
            "held_out_windows": int(len(held)), "seed": seed, "target_mean": float(target.mean()),
            "target_std": float(target.std()), "rmse": mse ** 0.5, "r2": 1 - mse / float(target.var(unbiased=False)),
            "correlation": float(np.corrcoef(pred.numpy(), target.numpy())[0, 1])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layout", default="counter_circuit")
    p.add_argument("--data", required=True, help="the dataset folder the value model was trained on")
    p.add_argument("--windows", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="write the figures here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    r = value_accuracy(args.layout, args.data, args.windows, args.seed)
    r["command"] = module_command("benchmarks.value_accuracy", argv)
    print(f"{r['layout']}: {r['windows']} held-out windows, target {r['target_mean']:.1f} ± {r['target_std']:.1f}; "
          f"RMSE {r['rmse']:.2f}, R^2 {r['r2']:.3f}, correlation {r['correlation']:.3f}")
    if args.json:
        atomic_write_json(args.json, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
