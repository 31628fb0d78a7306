"""Every shipped player by name: ``load(name, layout)``, ``available(layout)``, ``training_population``.

Names come from two places: the scripted styles (``scripted_<style>``) and the checkpoints in
``checkpoints/<layout>/`` (file stem = name; the metadata's ``kind`` says how to load it).
The training population is a manifest, ``checkpoints/<layout>/population.json``, giving each
training partner a stable integer id that the dataset and the world model use. The human
proxy is never in it.

    python -m baselines.registry --layout counter_circuit            # list what is shipped
    python -m baselines.registry --layout counter_circuit --write-manifest
"""
from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dizco_envs.overcooked.constants import Terrain
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked_v0 import AGENTS

from .neural import ActorMeta, CheckpointError, NeuralPolicy, load_actor
from .policy import Policy

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
# Evaluation-only partners: never in a training population, a pool, the dataset or tuning.
HELD_OUT = ("human_proxy", "scripted_human_like")
# Policies trained *as cooperators* (baselines, the expert) are not training partners.
COOPERATOR_PREFIXES = ("fcp", "ppo_bc", "expert", "gamma", "mep_br", "comedi_br")
PARTNER_PREFIXES = ("scripted_", "sp_s", "mep_", "comedi_", "bc_train")


def _bc_loader(actor, meta: ActorMeta, seed: int) -> Policy:
    from .bc import BCPolicy
    return BCPolicy(actor, meta, seed=seed)


def _ppo_loader(actor, meta: ActorMeta, seed: int) -> Policy:
    return NeuralPolicy(actor, meta, stochastic=True, seed=seed)


# How each checkpoint kind becomes a policy (the kind is written in the checkpoint's metadata).
LOADERS: dict[str, Callable[..., Policy]] = {"bc": _bc_loader, "ppo": _ppo_loader}


def _scripted_names() -> list[str]:
    try:
        from .scripted import SCRIPTED_STYLES
    except ImportError:
        return []
    return [f"scripted_{s}" for s in SCRIPTED_STYLES]


def _checkpoint_names(layout: str) -> list[str]:
    folder = CHECKPOINTS / layout
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.json") if p.stem != "population")


def available(layout: str) -> list[str]:
    """Names of every policy that can be loaded on ``layout``."""
    load_layout(layout)   # unknown layouts raise here, naming the valid ones
    return sorted(set(_scripted_names()) | set(_checkpoint_names(layout)))


def load(name: str, layout: str = "counter_circuit", agent: str = "player_0", seed: int = 0) -> Policy:
    """The shipped policy ``name`` for ``layout``, to play seat ``agent``."""
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; agents are {', '.join(AGENTS)}")
    names = available(layout)
    if name not in names:
        raise ValueError(f"unknown policy {name!r} for layout {layout!r}; valid names: {', '.join(names)}")
    if name.startswith("scripted_") and name in _scripted_names():
        from .scripted import scripted_policy
        return scripted_policy(name[len("scripted_"):], layout, seed=seed)
    if name.startswith("gamma_vae"):   # GAMMA's generative partner model: its own checkpoint format
        from .gamma_policy import load_gamma_policy
        return load_gamma_policy(name, layout, seed=seed)
    actor, meta = load_actor(CHECKPOINTS / layout / name, layout=layout)
    if meta.kind not in LOADERS:
        raise CheckpointError(f"checkpoint {name!r} has unknown kind {meta.kind!r}; known: {', '.join(LOADERS)}")
    lay = load_layout(layout)
    if meta.obs_type == "lossless" and tuple(meta.obs_shape[:2]) != (lay.width, lay.height):
        raise CheckpointError(f"checkpoint {name!r} expects observations {meta.obs_shape}, which do not fit "
                              f"layout {layout!r}")
    return LOADERS[meta.kind](actor, meta, seed)


def training_population_names(names: list[str]) -> list[str]:
    """The shipped names that qualify as training partners (never the proxy, never cooperators)."""
    return [n for n in names if n not in HELD_OUT and n.startswith(PARTNER_PREFIXES)
            and not n.startswith(COOPERATOR_PREFIXES)]


@dataclass(frozen=True)
class PartnerEntry:
    name: str
    partner_id: int


def _manifest_path(layout: str) -> Path:
    return CHECKPOINTS / layout / "population.json"


def training_population(layout: str) -> list[PartnerEntry]:
    """The manifest of training partners (name, stable partner id) for ``layout``."""
    path = _manifest_path(layout)
    if not path.exists():
        raise FileNotFoundError(f"no training population manifest for {layout!r}; build it with "
                                f"python -m baselines.registry --layout {layout} --write-manifest")
    entries = [PartnerEntry(**e) for e in json.loads(path.read_text())["partners"]]
    if any(e.name in HELD_OUT for e in entries):
        raise ValueError(f"the manifest of {layout!r} lists a held-out policy; rebuild it")
    return entries


def write_manifest(layout: str) -> list[PartnerEntry]:
    """(Re)write the manifest: existing partners keep their ids, new ones get the next ids."""
    path = _manifest_path(layout)
    old = [] if not path.exists() else [PartnerEntry(**e) for e in json.loads(path.read_text())["partners"]]
    ids = {e.name: e.partner_id for e in old}
    names = training_population_names(available(layout))
    lay = load_layout(layout)
    if not (lay.terrain == Terrain.TOMATO_DISPENSER).any():
        # Without tomatoes, tomato_first plays exactly like onion_first: one behaviour, one id.
        names = [n for n in names if n != "scripted_tomato_first"]
    next_id = max(ids.values(), default=-1) + 1
    entries = []
    for n in names:
        if n not in ids:
            ids[n], next_id = next_id, next_id + 1
        entries.append(PartnerEntry(n, ids[n]))
    entries.sort(key=lambda e: e.partner_id)
    doc = {"layout": layout, "command": f"python -m baselines.registry --layout {layout} --write-manifest",
           "partners": [e.__dict__ for e in entries]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)
    return entries


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--write-manifest", action="store_true")
    args = parser.parse_args(argv)
    if args.write_manifest:
        for e in write_manifest(args.layout):
            print(f"{e.partner_id:3d}  {e.name}")
    else:
        print("\n".join(available(args.layout)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
