"""What every play-one-game diagnostic shares (``search_trace``, ``stall_trace``, ``handover``): the
command-line flags and the players they name.

Why: those diagnostics play a shipped agent with a TRAINING partner, and the default partner and
its help text (held-out partners are refused) must read the same in each, as must what a player
name (``dizco``, ``proposer`` or a registry name) loads.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from baselines import registry
from baselines.policy import Policy


def diagnostic_parser(doc: str | None, seed: int) -> argparse.ArgumentParser:
    """A parser with --layout, --partner (a training partner), --seed, --steps, --threads and --json."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layout", default="counter_circuit")
    p.add_argument("--partner", default="bc_train", help="a training partner (held-out ones are refused)")
    p.add_argument("--seed", type=int, default=seed)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", type=Path)
    return p


def load_player(name: str, layout: str, seed: int, agent: str = "player_0", **dizco: Any) -> Policy:
    """``dizco`` (the shipped agent, synchronous, ``dizco`` its PlannerConfig overrides), ``proposer``
    (the proposer alone) or any registry name, for seat ``agent``. Overrides for a player other than
    dizco are an error that names the first one."""
    given = {k: v for k, v in dizco.items() if v not in (None, 0)}
    if given and name != "dizco":
        flag = "--" + next(iter(given)).replace("_", "-")
        raise ValueError(f"{flag} is a setting of the dizco player, not of {name!r}")
    if name == "dizco":
        from dizco_agent import DizcoPolicy
        return DizcoPolicy.from_pretrained(layout, agent=agent, synchronous=True, seed=seed, **dizco)
    if name == "proposer":
        from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
        return ProposerOnlyPolicy.from_pretrained(layout, agent=agent, synchronous=True)
    return registry.load(name, layout=layout, agent=agent, seed=seed)
