"""Train, export and load the driving world model.

The loop is the project's own ``dizco_agent.train.train`` (seeded per step, EMA, atomic
resumable checkpoints, loss curve): the driving model is registered there as the model kind
``driving_world_model`` - the loop only needs ``loss(batch)``, ``fit_normalizer`` and the
config's lr / batch_size / train_steps / seed. Export is separate because the Overcooked
``export_model`` pins a kitchen layout; the format (``NAME.safetensors`` + ``NAME.json``) and the
fp16-if-the-probe-survives rule are the same.

    python -m dizco_agent.driving.train --data runs/driving/expert --run-dir runs/driving/wm \
        --steps 20000 --export dizco_agent/driving/models/merge_world_model
"""
from __future__ import annotations

import argparse
import copy
import json
import shlex
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from safetensors.torch import load_file, save_file

from baselines.config_cli import module_command
from dizco_agent import train as core
from dizco_envs.atomic_file import atomic_write, atomic_write_json

from .dataset import DrivingWindows, load_episodes
from .world_model import DrivingWorldModel, DrivingWorldModelConfig

KIND = "driving_world_model"
core.KINDS.setdefault(KIND, (DrivingWorldModelConfig, DrivingWorldModel))
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "merge_world_model"


def export_world_model(model: DrivingWorldModel, path_stem: str | Path, command: str | None = None,
                       extra: dict[str, Any] | None = None, fp16_tolerance: float = 0.02) -> Path:
    """``NAME.safetensors`` (fp16 parameters when a seeded probe sample survives, else fp32) + ``NAME.json``."""
    path_stem = Path(path_stem)
    model = model.eval()
    params = {name for name, _ in model.named_parameters()}
    state = {k: v.detach().float().cpu().contiguous() for k, v in model.state_dict().items()}
    rounded = copy.deepcopy(model).cpu()
    rounded.load_state_dict({k: (v.half().float() if k in params else v) for k, v in state.items()})
    diff = (rounded.probe_sample() - model.cpu().probe_sample()).abs().max().item()
    dtype = "float16" if diff <= fp16_tolerance else "float32"
    if dtype == "float16":
        state = {k: (v.half() if k in params else v) for k, v in state.items()}
    meta = {"format_version": core.FORMAT_VERSION, "kind": KIND, "name": path_stem.name, "config": asdict(model.cfg),
            "dtype": dtype, "probe_max_abs_diff": diff,
            "num_parameters": sum(p.numel() for p in model.parameters()),
            "command": shlex.join(sys.argv) if command is None else command, **(extra or {})}
    atomic_write(path_stem.with_suffix(".safetensors"), lambda p: save_file(state, p))
    atomic_write_json(path_stem.with_suffix(".json"), meta)
    return path_stem


def load_world_model(path_stem: str | Path = DEFAULT_MODEL, device: str = "cpu") -> tuple[DrivingWorldModel, dict]:
    """Load an exported driving world model (eval mode); damage or a wrong kind raises ``CheckpointError``."""
    path_stem = Path(path_stem)
    meta_path, weights = path_stem.with_suffix(".json"), path_stem.with_suffix(".safetensors")
    if not meta_path.exists() or not weights.exists():
        raise core.CheckpointError(f"driving world model {str(path_stem)!r} is missing {meta_path.name} or "
                                   f"{weights.name} (train one: python -m dizco_agent.driving.train)")
    try:
        meta = json.loads(meta_path.read_text())
        kind, raw = meta["kind"], meta["config"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise core.CheckpointError(f"{path_stem.name}: unreadable metadata ({e!r})") from None
    if kind != KIND or meta.get("format_version") != core.FORMAT_VERSION:
        raise core.CheckpointError(f"{path_stem.name} is a {kind!r} (format {meta.get('format_version')}), "
                                   f"not a {KIND!r} (format {core.FORMAT_VERSION})")
    model = DrivingWorldModel(core.config_from_dict(DrivingWorldModelConfig, raw))
    try:
        model.load_state_dict({k: v.float() for k, v in load_file(str(weights)).items()})
    except Exception as e:     # safetensors / load_state_dict raise several types on damage
        raise core.CheckpointError(f"{path_stem.name}: weights are corrupt or do not match its config ({e})") from None
    return model.to(device).eval().requires_grad_(False), meta


def main(argv: list[str] | None = None) -> int:
    d = DrivingWorldModelConfig()
    p = argparse.ArgumentParser(prog="python -m dizco_agent.driving.train",
                                description="Train the driving world model on expert episodes (resumable).")
    p.add_argument("--data", required=True, help="expert data folder (python -m dizco_agent.driving.dataset)")
    p.add_argument("--run-dir", required=True, help="checkpoints and loss curve; an existing run is resumed")
    p.add_argument("--export", default=None, help="write the EMA model as EXPORT.safetensors/.json at the end")
    p.add_argument("--steps", type=int, default=d.train_steps)
    p.add_argument("--horizon", type=int, default=d.horizon)
    p.add_argument("--base-channels", type=int, default=d.base_channels)
    p.add_argument("--channel-mults", type=int, nargs="+", default=list(d.channel_mults))
    p.add_argument("--blocks-per-level", type=int, default=d.blocks_per_level)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--include-crashes", action="store_true", help="train on crashed expert episodes too")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    p.add_argument("--checkpoint-every", type=int, default=1000)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's own choice)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.threads is not None:
        import torch
        torch.set_num_threads(a.threads)
    # Recorded in checkpoints and the export: the module form, never this machine's file paths.
    command = module_command("dizco_agent.driving.train", argv)
    try:
        cfg = DrivingWorldModelConfig(horizon=a.horizon, base_channels=a.base_channels,
                                      channel_mults=tuple(a.channel_mults), blocks_per_level=a.blocks_per_level,
                                      batch_size=a.batch_size, lr=a.lr, train_steps=a.steps, seed=a.seed)
        windows = DrivingWindows(load_episodes(a.data), horizon=cfg.horizon, include_crashes=a.include_crashes)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{len(windows)} windows ({windows.skipped_crashes} crashed episodes left out)", file=sys.stderr)
    loop = core.TrainConfig(steps=a.steps, device=a.device, checkpoint_every=a.checkpoint_every,
                            progress=not a.no_progress)
    model = core.train(KIND, cfg, windows, a.run_dir, loop, command=command)
    if a.export:
        stem = export_world_model(model.cpu(), a.export, command=command,
                                  extra={"windows": len(windows), "data": Path(a.data).name,
                                         "platforms": core.run_platforms(a.run_dir)})
        print(f"exported {stem}.safetensors", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
