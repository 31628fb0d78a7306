"""One training loop for both diffusion models (world model G and action proposer A).

Read top to bottom like a CleanRL script: build the model, fit its data normaliser, then
AdamW steps with gradient clipping, an EMA copy of the weights (what is sampled from), and
periodic atomic checkpoints that a later call resumes from. Every step seeds the RNG from
(seed, step), so the batch indices, noise levels and condition dropout of step k are the same
whether or not the run was interrupted before it: a resumed run reproduces an uninterrupted one.
Bit for bit only on the same floating-point kernels, though: a run with 2 torch threads instead of
1 differs by 3.6e-7 after 300 steps, and training amplifies that, so every checkpoint records the
platforms it was trained on (``training_platform``: torch version, threads, device, CPU).

Data: any ``Dataset``-like object (``__len__``, ``__getitem__`` -> dict), optionally with
``get_batch(indices) -> dict`` for vectorised batching. A window is a dict with
``state`` (W, Hg, 26), ``history`` (N + 1, W, Hg, 26), ``future`` (H, C_dyn, W, Hg),
``ego_actions`` (H,) int, ``partner_id`` int, ``rtg`` float; each model reads the keys it needs.

Files, under ``run_dir``:

- ``checkpoints/step_XXXXXXXX.{safetensors,pt,json}``: fp32 model + EMA weights, optimizer
  state, and JSON (kind, configs, step, command, loss log, wall time, platforms). The JSON is written last
  and marks a complete checkpoint; the newest complete one is resumed.
- ``loss.png``: the loss curve so far.

``export_model`` writes the final EMA model as ``NAME.safetensors`` (fp16 when a probe sample
survives the round trip, else fp32) + ``NAME.json``; ``load_model`` checks it back.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn
from torch.utils.data import default_collate

from dizco_agent.config import ProposerConfig, ValueConfig, WorldModelConfig
from dizco_agent.models.proposer import ActionProposer
from dizco_agent.models.value import ValueModel
from dizco_agent.models.world_model import WorldModel
from dizco_envs.atomic_file import atomic_write, atomic_write_json
from dizco_envs.overcooked.layouts import load_layout

FORMAT_VERSION = 1
KINDS: dict[str, tuple[type, type[nn.Module]]] = {
    "world_model": (WorldModelConfig, WorldModel),
    "proposer": (ProposerConfig, ActionProposer),
    "value": (ValueConfig, ValueModel),
}
ModelConfig = WorldModelConfig | ProposerConfig | ValueConfig


class CheckpointError(ValueError):
    """A checkpoint or exported model that is missing, corrupt, or made for another config / layout."""


@dataclass(frozen=True)
class TrainConfig:
    """Knobs of the loop itself; the model's config holds lr, batch size, steps and seed."""

    steps: int | None = None           # None: the model config's train_steps
    weight_decay: float = 1e-4
    ema_decay: float = 0.999
    grad_clip: float = 1.0
    warmup_steps: int = 500            # linear learning-rate warm-up
    bf16: bool = False                 # bf16 autocast of the forward pass (AMX CPUs, CUDA)
    checkpoint_every: int = 1000
    keep_checkpoints: int = 2
    log_every: int = 50
    normalizer_windows: int = 4096     # windows used to fit the data normaliser
    device: str = "cpu"                # "auto": CUDA when present
    progress: bool = True


def build_model(kind: str, cfg: ModelConfig) -> nn.Module:
    if kind not in KINDS:
        raise ValueError(f"unknown model kind {kind!r}; use one of {sorted(KINDS)}")
    cfg_cls, model_cls = KINDS[kind]
    if not isinstance(cfg, cfg_cls):
        raise TypeError(f"a {kind} needs a {cfg_cls.__name__}, got {type(cfg).__name__}")
    return model_cls(cfg)


def config_from_dict(cls: type, raw: dict[str, Any]) -> Any:
    """Rebuild a frozen config from JSON (lists back to tuples); unknown fields are an error."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(raw) - names
    if unknown:
        raise CheckpointError(f"{cls.__name__} has no fields {sorted(unknown)} (made by another version?)")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})




def get_batch(dataset, indices: torch.Tensor) -> dict[str, Any]:
    """The windows at ``indices`` stacked into tensors (non-array fields are passed through)."""
    if hasattr(dataset, "get_batch"):
        batch = dataset.get_batch(indices.numpy())
    else:
        batch = default_collate([dataset[int(i)] for i in indices])
    return {k: torch.as_tensor(v) if isinstance(v, (torch.Tensor, np.ndarray)) else v for k, v in batch.items()}


def _cpu_model() -> str:
    try:        # Linux names the CPU model here; elsewhere platform's answer (often just the ISA)
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def training_platform(device: torch.device | str = "cpu") -> dict[str, Any]:
    """What decides a run's floating-point results besides its command: torch version and threads,
    device and CPU model. Reruns are bitwise equal only where these are equal."""
    return {"torch": torch.__version__, "torch_threads": torch.get_num_threads(), "device": str(device),
            "cpu": _cpu_model()}


def run_platforms(run_dir: str | Path) -> list[dict[str, Any]]:
    """The platforms the newest checkpoint of ``run_dir`` was trained on (more than one when it was
    resumed elsewhere); [] for a run without one, or made before they were recorded."""
    ckpt = latest_checkpoint(Path(run_dir))
    return json.loads(ckpt.with_suffix(".json").read_text()).get("platforms", []) if ckpt else []


def _step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step) % (2 ** 63)


# ---------------------------------------------------------------- checkpoints


def _ckpt_stem(run_dir: Path, step: int) -> Path:
    return run_dir / "checkpoints" / f"step_{step:08d}"


def latest_checkpoint(run_dir: Path) -> Path | None:
    """Stem of the newest complete checkpoint (its JSON and both weight files exist), or None."""
    folder = Path(run_dir) / "checkpoints"
    stems = sorted(p.with_suffix("") for p in folder.glob("step_*.json")) if folder.is_dir() else []
    complete = [s for s in stems if s.with_suffix(".safetensors").exists() and s.with_suffix(".pt").exists()]
    return complete[-1] if complete else None


def _save_checkpoint(run_dir: Path, model: nn.Module, ema: nn.Module, opt: torch.optim.Optimizer,
                     meta: dict[str, Any], keep: int) -> None:
    stem = _ckpt_stem(run_dir, meta["step"])
    tensors = {f"model.{k}": v.detach().float().contiguous() for k, v in model.state_dict().items()}
    tensors.update({f"ema.{k}": v.detach().float().contiguous() for k, v in ema.state_dict().items()})
    atomic_write(stem.with_suffix(".safetensors"), lambda p: save_file(tensors, p))
    atomic_write(stem.with_suffix(".pt"), lambda p: torch.save(opt.state_dict(), p))
    atomic_write_json(stem.with_suffix(".json"), meta)             # last: marks the checkpoint complete
    old = sorted((run_dir / "checkpoints").glob("step_*.json"))[:-keep] if keep > 0 else []
    for j in old:
        for suffix in (".json", ".safetensors", ".pt"):
            j.with_suffix(suffix).unlink(missing_ok=True)
    _plot_losses(run_dir / "loss.png", meta["losses"], meta["kind"])


def _plot_losses(path: Path, losses: list[list[float]], title: str) -> None:
    if not losses:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([s for s, _ in losses], [v for _, v in losses])
    ax.set(xlabel="step", ylabel="training loss", yscale="log", title=title)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=100))
    plt.close(fig)


# ---------------------------------------------------------------- the loop


def train(kind: str, model_cfg: ModelConfig, dataset, run_dir: str | Path, loop: TrainConfig = TrainConfig(),
          command: str | None = None, init: str | Path | None = None) -> nn.Module:
    """Train (or resume) a model in ``run_dir``; returns the EMA model in eval mode.

    ``init``: an exported model (stem) whose weights and normaliser a new run starts from (e.g.
    DAgger rounds fine-tune the previous proposer); its config must equal ``model_cfg`` but for
    ``train_steps`` and, for a proposer, a shorter ``history`` (``load_shorter_history``). A
    resumed run ignores it (the checkpoint holds the weights).
    """
    run_dir = Path(run_dir)
    command = shlex.join(sys.argv) if command is None else command
    device = torch.device("cuda" if loop.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if loop.device == "auto" else loop.device))
    total = model_cfg.train_steps if loop.steps is None else loop.steps
    torch.manual_seed(model_cfg.seed)
    model = build_model(kind, model_cfg).to(device)
    ema = copy.deepcopy(model).requires_grad_(False)
    opt = torch.optim.AdamW(model.parameters(), lr=model_cfg.lr, weight_decay=loop.weight_decay)

    start, losses, wall, platforms = 0, [], 0.0, []
    ckpt = latest_checkpoint(run_dir)
    if ckpt is not None:
        meta = json.loads(ckpt.with_suffix(".json").read_text())
        # train_steps may grow between calls (extend a run); anything else changes the run itself.
        # A field added since the checkpoint was written matches when it keeps its default.
        def as_json(cfg):  # tuples -> lists, as stored
            return json.loads(json.dumps(asdict(cfg)))
        stored = {**as_json(type(model_cfg)()), **meta.get("config", {})}
        def same(c):
            return {k: v for k, v in c.items() if k != "train_steps"}
        if meta.get("kind") != kind or same(stored) != same(as_json(model_cfg)):
            raise CheckpointError(f"{ckpt.name} in {run_dir} was made for another model (kind "
                                  f"{meta.get('kind')!r}, config {meta.get('config')}); use a new run_dir")
        tensors = load_file(str(ckpt.with_suffix(".safetensors")), device=str(device))
        model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        ema.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("ema.")})
        opt.load_state_dict(torch.load(ckpt.with_suffix(".pt"), map_location=device, weights_only=True))
        start, losses, wall = meta["step"], meta["losses"], meta.get("wall_seconds", 0.0)
        platforms = meta.get("platforms", [])
    elif init is not None:
        start_from, _ = load_model(init, kind=kind, layout=model_cfg.layout, device=str(device))
        # A proposer may also grow its history: the older states start with zero weight.
        widen = hasattr(model, "load_shorter_history") and start_from.cfg.history < model_cfg.history
        relaxed = {"train_steps": model_cfg.train_steps, **({"history": model_cfg.history} if widen else {})}
        if dataclasses.replace(start_from.cfg, **relaxed) != model_cfg:
            raise CheckpointError(f"--init model {Path(init).name!r} has another config ({start_from.cfg}) "
                                  f"than this run ({model_cfg})")
        if widen:
            model.load_shorter_history(start_from)
        else:
            model.load_state_dict(start_from.state_dict())
        ema.load_state_dict(model.state_dict())
    elif hasattr(model, "fit_normalizer"):
        g = torch.Generator().manual_seed(model_cfg.seed)
        idx = torch.randperm(len(dataset), generator=g)[:loop.normalizer_windows]
        model.fit_normalizer(get_batch(dataset, chunk) for chunk in idx.split(256))
        ema.load_state_dict(model.state_dict())

    here = training_platform(device)
    if here not in platforms:                  # resumed elsewhere: the run spans both
        platforms = [*platforms, here]
    from tqdm import tqdm
    bar = tqdm(range(start, total), initial=start, total=total, desc=kind, disable=not loop.progress)
    window: list[float] = []
    t0 = time.monotonic()
    model.train()
    for step in bar:
        torch.manual_seed(_step_seed(model_cfg.seed, step))
        idx = torch.randint(len(dataset), (model_cfg.batch_size,))
        batch = get_batch(dataset, idx)
        for group in opt.param_groups:
            group["lr"] = model_cfg.lr * min(1.0, (step + 1) / max(1, loop.warmup_steps))
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=loop.bf16):
            loss = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), loop.grad_clip)
        opt.step()
        decay = min(loop.ema_decay, (1 + step) / (10 + step))      # short runs: EMA warm-up
        with torch.no_grad():
            for e, p in zip(ema.parameters(), model.parameters()):
                e.lerp_(p, 1 - decay)
        window.append(loss.item())
        if len(window) == loop.log_every or step + 1 == total:
            losses.append([step + 1, sum(window) / len(window)])
            bar.set_postfix(loss=f"{losses[-1][1]:.4f}")
            window = []
        if (step + 1) % loop.checkpoint_every == 0 or step + 1 == total:
            meta = {"format_version": FORMAT_VERSION, "kind": kind, "config": asdict(model_cfg),
                    "train": asdict(loop), "step": step + 1, "command": command, "losses": losses,
                    "wall_seconds": wall + time.monotonic() - t0, "platforms": platforms}
            _save_checkpoint(run_dir, model, ema, opt, meta, loop.keep_checkpoints)
    bar.close()
    return ema.eval()


# ---------------------------------------------------------------- export and load


def export_model(model: nn.Module, kind: str, path_stem: str | Path, command: str | None = None,
                 extra: dict[str, Any] | None = None, fp16_tolerance: float = 0.02) -> Path:
    """Write ``NAME.safetensors`` + ``NAME.json`` for a trained (EMA) model; returns the stem.

    Parameters are stored fp16 when a seeded probe sample of the fp16-rounded model stays within
    ``fp16_tolerance`` (normalised units) of the fp32 one, else fp32; buffers stay fp32.
    """
    path_stem = Path(path_stem)
    cfg = model.cfg
    model = model.eval()
    params = {name for name, _ in model.named_parameters()}
    state = {k: v.detach().float().cpu().contiguous() for k, v in model.state_dict().items()}
    rounded = copy.deepcopy(model)
    rounded.load_state_dict({k: (v.half().float() if k in params else v) for k, v in state.items()})
    diff = (rounded.probe_sample() - model.probe_sample()).abs().max().item()
    dtype = "float16" if diff <= fp16_tolerance else "float32"
    if dtype == "float16":
        state = {k: (v.half() if k in params else v) for k, v in state.items()}
    layout = load_layout(cfg.layout)
    meta = {"format_version": FORMAT_VERSION, "kind": kind, "name": path_stem.name, "layout": cfg.layout,
            "grid": [layout.width, layout.height], "config": asdict(cfg), "dtype": dtype,
            "probe_max_abs_diff": diff, "num_parameters": sum(p.numel() for p in model.parameters()),
            "normalizer": {"lo": state["normalizer.lo"].tolist(), "hi": state["normalizer.hi"].tolist()},
            "command": shlex.join(sys.argv) if command is None else command, **(extra or {})}
    atomic_write(path_stem.with_suffix(".safetensors"), lambda p: save_file(state, p))
    atomic_write_json(path_stem.with_suffix(".json"), meta)
    return path_stem


def load_model(path_stem: str | Path, kind: str | None = None, layout: str | None = None,
               config: ModelConfig | None = None, device: str = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """Load an exported model in eval mode; any mismatch or damage raises ``CheckpointError``."""
    path_stem = Path(path_stem)
    meta_path, weights_path = path_stem.with_suffix(".json"), path_stem.with_suffix(".safetensors")
    if not meta_path.exists() or not weights_path.exists():
        raise CheckpointError(f"model {path_stem.name!r} is missing {meta_path.name} or {weights_path.name}")
    try:
        meta = json.loads(meta_path.read_text())
        file_kind, raw_cfg = meta["kind"], meta["config"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise CheckpointError(f"model {path_stem.name!r}: unreadable metadata ({e!r})") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"model {path_stem.name!r} has format {meta.get('format_version')}, "
                              f"expected {FORMAT_VERSION}")
    if file_kind not in KINDS or (kind is not None and file_kind != kind):
        raise CheckpointError(f"model {path_stem.name!r} is a {file_kind!r}, not a {kind!r}")
    try:
        cfg = config_from_dict(KINDS[file_kind][0], raw_cfg)
    except (TypeError, AttributeError) as e:
        raise CheckpointError(f"model {path_stem.name!r}: unreadable config ({e})") from None
    if layout is not None and cfg.layout != layout:
        raise CheckpointError(f"model {path_stem.name!r} was trained on layout {cfg.layout!r}, not {layout!r}")
    grid = load_layout(cfg.layout)
    if meta.get("grid") != [grid.width, grid.height]:
        raise CheckpointError(f"model {path_stem.name!r} was made for a {meta.get('grid')} grid, but layout "
                              f"{cfg.layout!r} is now {grid.width}x{grid.height}")
    if config is not None and config != cfg:
        diffs = {k: (v, getattr(cfg, k)) for k, v in asdict(config).items() if getattr(cfg, k) != v}
        raise CheckpointError(f"model {path_stem.name!r} config differs from the requested one "
                              f"(field: (requested, file)): {diffs}")
    model = build_model(file_kind, cfg)
    try:
        state = load_file(str(weights_path))
        model.load_state_dict({k: v.float() for k, v in state.items()})
    except Exception as e:   # safetensors and load_state_dict raise several types on damage
        raise CheckpointError(f"model {path_stem.name!r}: weights are corrupt or do not match "
                              f"its config ({e})") from None
    return model.to(device).eval().requires_grad_(False), meta
