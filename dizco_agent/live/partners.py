"""Finding the agent a person plays with, by name: ``dizco`` or any shipped policy.

``dizco`` is the DiZCo planning agent, ``dizco_agent.policy.DizcoPolicy.from_pretrained(layout,
agent=...)``: it exposes its ``AgentRuntime`` as ``.runtime``, so the live game goes through the
asynchronous action queue. Every other name is ``baselines.registry.load``. A name that cannot be
loaded (DiZCo not importable, or its models not shipped for the layout) raises
``PartnerUnavailable`` listing what can: a person asking for DiZCo must never silently get
another partner.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Mapping

from baselines import registry

DIZCO = "dizco"
DIZCO_MODULE, DIZCO_CLASS = "dizco_agent.policy", "DizcoPolicy"
DIZCO_MARKER = "world_model.json"   # DizcoPolicy.from_pretrained needs <CHECKPOINTS>/<layout>/ with this


class PartnerUnavailable(ValueError):
    """The requested partner is not shipped (or not importable) for this layout."""


def _dizco_class() -> Any | None:
    try:
        module = importlib.import_module(DIZCO_MODULE)
    except ImportError:
        return None
    return getattr(module, DIZCO_CLASS, None)


def _dizco_shipped(layout: str) -> bool:
    """Whether DiZCo's models are there for ``layout`` (when the module says where it keeps them)."""
    if _dizco_class() is None:
        return False
    folder = getattr(importlib.import_module(DIZCO_MODULE), "CHECKPOINTS", None)
    return folder is None or (Path(folder) / layout / DIZCO_MARKER).exists()


def available_partners(layout: str) -> list[str]:
    """Names that ``load_partner`` accepts on ``layout`` (``dizco`` only once its models are shipped)."""
    names = registry.available(layout)
    return ([DIZCO] if _dizco_shipped(layout) else []) + names


def _unavailable(name: str, layout: str, why: str) -> PartnerUnavailable:
    return PartnerUnavailable(f"partner {name!r} is not available on layout {layout!r}: {why}.\n"
                              f"Available partners: {', '.join(available_partners(layout))}")


def load_partner(name: str, layout: str, agent: str, seed: int = 0,
                 dizco_settings: Mapping[str, Any] | None = None) -> Any:
    """A fresh policy named ``name`` to play seat ``agent`` (one per game: policies keep state).

    ``dizco_settings``: DiZCo planner / runtime fields set for this agent (``from_pretrained``'s
    overrides, e.g. ``world_sampler_steps=1``); an error for any other partner."""
    settings = dict(dizco_settings or {})
    if name == DIZCO:
        cls = _dizco_class()
        if cls is None:
            raise _unavailable(name, layout, f"{DIZCO_MODULE}.{DIZCO_CLASS} is not importable")
        try:
            policy = cls.from_pretrained(layout, agent=agent, **settings)
        except FileNotFoundError as e:
            raise _unavailable(name, layout, f"its models are not shipped ({e})") from None
        if hasattr(policy, "seed"):
            policy.seed(seed)
        return policy
    if name not in registry.available(layout):
        raise _unavailable(name, layout, "no such shipped policy")
    if settings:
        raise ValueError(f"planner settings {sorted(settings)} apply to {DIZCO!r} only, not to {name!r}")
    return registry.load(name, layout, agent=agent, seed=seed)
