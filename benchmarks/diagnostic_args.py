"""The command-line flags every play-one-game diagnostic shares (``search_trace``, ``stall_trace``).

Why: those diagnostics play a shipped agent with a TRAINING partner, and the default partner and
its help text (held-out partners are refused) must read the same in each.
"""
from __future__ import annotations

import argparse
from pathlib import Path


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
