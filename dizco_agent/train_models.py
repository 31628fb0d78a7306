"""Train the DiZCo world model, action proposer and state value on the expert x partners dataset.

    dizco data dizco --layout counter_circuit                 # first: the dataset
    python -m dizco_agent.train_models --layout counter_circuit --model world_model [--steps N]
    python -m dizco_agent.train_models --layout counter_circuit --model proposer
    python -m dizco_agent.train_models --layout counter_circuit --model value
    # a proposer that sees 8 past states, started from a shipped one that sees 4
    python -m dizco_agent.train_models --layout counter_circuit --model proposer --history 8 \
        --init dizco_agent/checkpoints/counter_circuit/proposer_round0 --run-dir runs/counter_circuit/proposer_h8

Windows come from ``runs/<layout>/data`` (``WindowDataset``; 5% of episodes held out for the
accuracy benchmarks, split by episode with a fixed seed). The world model's partner embedding
has one row per manifest id plus the dropped id. Runs resume from ``runs/<layout>/<model>/``;
the final EMA model is exported to ``dizco_agent/checkpoints/<layout>/<model>.*`` (the shipped
one: an experiment that must not replace it names another stem with ``--export``) with this
command, its config and the platforms it was trained on.
"""
from __future__ import annotations

import argparse
from dataclasses import fields, replace
from pathlib import Path

import torch

from baselines.config_cli import module_command
from baselines.registry import training_population

from .config import ProposerConfig, ValueConfig, WorldModelConfig
from .dataset import default_data_dir
from .windows import WindowDataset
from .policy import CHECKPOINTS
from .train import TrainConfig, export_model, run_platforms, train

HELD_OUT_FRAC = 0.05
CONFIGS = {"world_model": WorldModelConfig, "proposer": ProposerConfig, "value": ValueConfig}


def held_out_split(layout: str, horizon: int, history: int, data: str | Path | None = None,
                   expert_labels: bool = False) -> tuple[WindowDataset, WindowDataset]:
    """(train, held-out) windows of ``data`` (default ``runs/<layout>/data``), split by episode."""
    data = Path(data) if data is not None else default_data_dir(layout)
    if not data.is_dir():
        raise FileNotFoundError(f"no dataset in {data}; make it with: dizco data dizco --layout {layout}"
                                + ("" if data.name == "data" else f" --out {data}"))
    windows = WindowDataset(data, horizon=horizon, history=history, expert_labels=expert_labels)
    if windows.layout.name != layout:
        raise ValueError(f"dataset {data} is of layout {windows.layout.name!r}, not {layout!r}")
    return windows.split(HELD_OUT_FRAC, seed=0)


def training_windows(layout: str, horizon: int, history: int, folders: list[str] | None,
                     expert_labels: bool = False) -> WindowDataset:
    """The train split of each folder (each split on its own, so a folder's held-out episodes stay
    held out whatever is added beside it), concatenated."""
    parts = [held_out_split(layout, horizon, history, f, expert_labels)[0] for f in (folders or [None])]
    return parts[0] if len(parts) == 1 else WindowDataset.concat(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--model", choices=sorted(CONFIGS), required=True)
    parser.add_argument("--steps", type=int, help="training steps (default: the config's train_steps)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    parser.add_argument("--path-planes", action="store_true",
                        help="world model: also give the plan as the ego's dead-reckoned path (models/plan_path.py)")
    parser.add_argument("--data", nargs="+", help="dataset folder(s) (default runs/<layout>/data); e.g. the one "
                        "of another expert (dizco data dizco --expert NAME --out DIR) and its DAgger rounds "
                        "(python -m dizco_agent.dagger)")
    parser.add_argument("--init", help="start a new run from this exported model's weights (a file stem, e.g. "
                                       "the previous DAgger round's proposer); same config but --steps")
    parser.add_argument("--history", type=int, help="proposer: past states it sees besides the current one "
                        "(default: the config's); with --init from a shorter one the older states start at zero weight")
    parser.add_argument("--run-dir", help="checkpoints (default: runs/<layout>/<model>; a run with another "
                                          "config needs its own)")
    parser.add_argument("--export", help="file stem of the exported model (default: the shipped "
                                         "dizco_agent/checkpoints/<layout>/<model>, which it replaces)")
    args = parser.parse_args(argv)
    if args.path_planes and args.model != "world_model":
        parser.error("--path-planes applies to --model world_model only")
    if args.history is not None and args.model != "proposer":
        parser.error("--history applies to --model proposer only")
    if args.history is not None and args.history < 0:
        parser.error(f"--history must be >= 0, got {args.history}")
    torch.set_num_threads(args.threads)
    cls = CONFIGS[args.model]
    cfg = cls(layout=args.layout)
    if args.steps:
        cfg = replace(cfg, train_steps=args.steps)
    if args.history is not None:
        cfg = replace(cfg, history=args.history)
    if args.model == "world_model":
        cfg = replace(cfg, num_partners=max(e.partner_id for e in training_population(args.layout)) + 1,
                      path_planes=args.path_planes)
    history = getattr(cfg, "history", 0)
    # The proposer imitates the expert: in DAgger data its targets are the expert's labels.
    train_set = training_windows(args.layout, cfg.horizon, history, args.data,
                                 expert_labels=args.model == "proposer")
    command = module_command("dizco_agent.train_models", argv)
    run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / args.layout / args.model
    model = train(args.model, cfg, train_set, run_dir,
                  TrainConfig(device=args.device), command=command, init=args.init)
    target = Path(args.export) if args.export else CHECKPOINTS / args.layout / args.model
    target.parent.mkdir(parents=True, exist_ok=True)
    stem = export_model(model, args.model, target, command=command,
                        extra={"config_fields": [f.name for f in fields(cls)], "platforms": run_platforms(run_dir)})
    print(f"exported {stem}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
