"""Finding the agent a person plays with, by name: ``dizco`` or any shipped policy.

``dizco`` is the DiZCo planning agent. It is looked up as ``dizco_agent.policy.DizcoPolicy`` and
built with ``DizcoPolicy.load(layout=..., agent=..., seed=...)`` (or its constructor with the same
keywords); it is expected to expose its ``AgentRuntime`` as ``.runtime`` so the live game goes
through the asynchronous queue. Every other name is ``baselines.registry.load``. A name that
cannot be loaded raises ``PartnerUnavailable`` listing what can: a person asking for DiZCo must
never silently get another partner.
"""
from __future__ import annotations

import importlib
from typing import Any

from baselines import registry

DIZCO = "dizco"
DIZCO_MODULE, DIZCO_CLASS = "dizco_agent.policy", "DizcoPolicy"


class PartnerUnavailable(ValueError):
    """The requested partner is not shipped (or not importable) for this layout."""


def _dizco_class() -> Any | None:
    try:
        module = importlib.import_module(DIZCO_MODULE)
    except ImportError:
        return None
    return getattr(module, DIZCO_CLASS, None)


def available_partners(layout: str) -> list[str]:
    """Names that ``load_partner`` accepts on ``layout`` (``dizco`` only once it is shipped)."""
    names = registry.available(layout)
    return ([DIZCO] if _dizco_class() is not None else []) + names


def _unavailable(name: str, layout: str, why: str) -> PartnerUnavailable:
    return PartnerUnavailable(f"partner {name!r} is not available on layout {layout!r}: {why}.\n"
                              f"Available partners: {', '.join(available_partners(layout))}")


def load_partner(name: str, layout: str, agent: str, seed: int = 0) -> Any:
    """A fresh policy named ``name`` to play seat ``agent`` (one per game: policies keep state)."""
    if name == DIZCO:
        cls = _dizco_class()
        if cls is None:
            raise _unavailable(name, layout, f"{DIZCO_MODULE}.{DIZCO_CLASS} is not importable (not shipped yet)")
        factory = getattr(cls, "load", cls)
        try:
            return factory(layout=layout, agent=agent, seed=seed)
        except FileNotFoundError as e:
            raise _unavailable(name, layout, f"its checkpoints are missing ({e})") from None
    if name not in registry.available(layout):
        raise _unavailable(name, layout, "no such shipped policy")
    return registry.load(name, layout, agent=agent, seed=seed)
