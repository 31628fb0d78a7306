"""Small MLP actors exported from SB3 PPO or trained by BC, shipped as safetensors + JSON.

A checkpoint is two files: ``NAME.safetensors`` (fp16 weights) and ``NAME.json``
(layout, observation type and shape, layer sizes, and the command and config that made it).
Loading checks the metadata against the requested layout so a mismatch fails loudly.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from dizco_envs.atomic_file import atomic_write, atomic_write_json
from dizco_envs.overcooked.observations import ObsType

from .policy import PolicyBase

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt or made for another layout / observation."""


class MlpActor(nn.Module):
    """obs -> flatten -> [Linear, activation]* -> logits over the 6 actions."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], num_actions: int = 6, activation: str = "tanh"):
        super().__init__()
        act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
        layers: list[nn.Module] = []
        prev = in_dim
        for h in hidden:
            layers += [nn.Linear(prev, h), act()]
            prev = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(prev, num_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(obs.flatten(1)))


@dataclass(frozen=True)
class ActorMeta:
    name: str
    layout: str
    obs_type: str
    obs_shape: tuple[int, ...]
    hidden: tuple[int, ...]
    activation: str
    kind: str                        # "ppo", "bc", ...
    command: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION




def save_actor(actor: MlpActor, meta: ActorMeta, path_stem: Path) -> None:
    path_stem = Path(path_stem)
    tensors = {k: v.detach().to(torch.float16).contiguous() for k, v in actor.state_dict().items()}
    atomic_write(path_stem.with_suffix(".safetensors"), lambda p: save_file(tensors, p))
    atomic_write_json(path_stem.with_suffix(".json"), meta.__dict__, default=list)


def load_actor(path_stem: Path, layout: str | None = None) -> tuple[MlpActor, ActorMeta]:
    path_stem = Path(path_stem)
    meta_path, weights_path = path_stem.with_suffix(".json"), path_stem.with_suffix(".safetensors")
    if not meta_path.exists() or not weights_path.exists():
        raise CheckpointError(f"checkpoint {path_stem.name!r} is missing {meta_path.name} or {weights_path.name}")
    try:
        raw = json.loads(meta_path.read_text())
        raw["obs_shape"], raw["hidden"] = tuple(raw["obs_shape"]), tuple(raw["hidden"])
        meta = ActorMeta(**raw)
    except (json.JSONDecodeError, TypeError, KeyError) as e:
        raise CheckpointError(f"checkpoint {path_stem.name!r}: unreadable metadata ({e})") from None
    if meta.format_version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {meta.name!r} has format {meta.format_version}, expected {FORMAT_VERSION}")
    if layout is not None and meta.layout != layout:
        raise CheckpointError(f"checkpoint {meta.name!r} was trained on layout {meta.layout!r}, not {layout!r}")
    actor = MlpActor(int(np.prod(meta.obs_shape)), meta.hidden, activation=meta.activation)
    try:
        state = load_file(str(weights_path))
        actor.load_state_dict({k: v.float() for k, v in state.items()})
    except Exception as e:   # safetensors raises several types on corrupt files
        raise CheckpointError(f"checkpoint {meta.name!r}: weights do not match its metadata "
                              f"or are corrupt ({e})") from None
    actor.eval()
    return actor, meta


class NeuralPolicy(PolicyBase):
    """Plays by sampling from (or taking the argmax of) an MlpActor's action distribution."""

    stateless = True

    def __init__(self, actor: MlpActor, meta: ActorMeta, stochastic: bool = True, seed: int | None = None):
        self.actor, self.meta = actor, meta
        self.name = meta.name
        self.obs_type = ObsType.parse(meta.obs_type)
        self.obs_shape = tuple(meta.obs_shape)
        self.stochastic = stochastic
        self.generator = torch.Generator().manual_seed(0 if seed is None else seed)

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(seed)

    @torch.no_grad()
    def probs(self, observations: np.ndarray) -> np.ndarray:
        logits = self.actor(torch.as_tensor(observations, dtype=torch.float32))
        return torch.softmax(logits, dim=-1).numpy()

    @torch.no_grad()
    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        obs = self._check(observations, batched=True)
        logits = self.actor(torch.from_numpy(obs))
        if self.stochastic:
            return torch.multinomial(torch.softmax(logits, -1), 1, generator=self.generator)[:, 0].numpy()
        return logits.argmax(-1).numpy()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        # SB3 semantics: deterministic=True takes the argmax, whatever the policy's default.
        old, self.stochastic = self.stochastic, self.stochastic and not deterministic
        try:
            return super().predict(observation, state, episode_start, deterministic)
        finally:
            self.stochastic = old
