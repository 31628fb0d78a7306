"""Where a player stands still: the runs of steps in which it keeps to one cell, and its partner meanwhile.

    python -m benchmarks.stall_trace --layout counter_circuit --player dizco [--partner bc_train]
                                     [--episodes 4] [--min-run 12] [--seed 0] [--json PATH]

Plays ``--episodes`` single-kitchen episodes of ``--player`` (``dizco``: the shipped agent,
synchronous; ``proposer``: the proposer alone; or any registry name, e.g. a scripted expert) in
seat 0 with a training partner in seat 1, and lists every run of at least ``--min-run`` steps in
which the player did not change cell: where it stood, where the partner stood, how often the
partner moved and both players' actions. A long run next to a partner that does not move either is
a corridor lock (the partner stands on the only access cell of what the player wants, and the
player stands where the partner wants to go); that is how the yielding scripted styles
(``baselines.scripted_styles``) came about. A diagnostic, not a score: the held-out partners are
refused, as in tuning. With ``--unlock-steps K`` (the dizco player only) each episode also says how
many locks the lock breaker broke (``dizco_agent.lock_breaker``); ``--unlock-hold T`` adds its hold
(``PlannerConfig.unlock_hold``).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from baselines import registry
from baselines.evaluate import play_steps
from baselines.policy import Policy
from baselines.registry import HELD_OUT
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.overcooked.constants import Action
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.state import EngineState

from .diagnostic_args import diagnostic_parser, load_player

ACTION_LETTERS = "NSEW.I"      # Action order: north, south, east, west, stay, interact
assert len(ACTION_LETTERS) == len(Action)


def still_runs(cells: np.ndarray, min_run: int) -> list[tuple[int, int]]:
    """(start, end) of every maximal run of >= ``min_run`` steps whose move left the player's cell unchanged.

    ``cells`` (T + 1,): the player's cell before step 0, ..., after step T - 1; step t stands still
    when ``cells[t + 1] == cells[t]``.
    """
    still = np.append(cells[1:] == cells[:-1], False)
    runs, start = [], None
    for t, s in enumerate(still):
        if s and start is None:
            start = t
        elif not s and start is not None:
            if t - start >= min_run:
                runs.append((start, t))
            start = None
    return runs


def play_episode(layout: str, player: Policy, partner: Policy, seed: int, steps: int) -> dict:
    """One episode, ``player`` in seat 0: its return, both players' cells (T + 1, 2) and actions (T, 2)."""
    cells, actions, total = [EngineState.initial(load_layout(layout)).pos[0]], [], 0.0
    for vec, joint, rewards in play_steps(layout, player, partner, 1, seed, steps):
        total += float(rewards[0])
        cells.append(vec.state.pos[0].copy())
        actions.append(joint[0].copy())
    return {"return": total, "cells": np.array(cells), "actions": np.array(actions)}


def trace(layout: str, player: str, partner: str, episodes: int, min_run: int, seed: int, steps: int,
          agent: Policy | None = None, unlock_steps: int | None = None, unlock_hold: int = 0) -> dict:
    """Every still run of ``player`` (or ``agent``, a ready policy) over ``episodes`` episodes."""
    if partner in HELD_OUT:
        raise ValueError(f"{partner!r} is held out; trace with a training partner")
    if min_run < 1:
        raise ValueError(f"min_run must be >= 1, got {min_run}")
    xy = load_layout(layout).xy
    out = {"layout": layout, "player": player, "partner": partner, "seed": seed, "steps": steps,
           "min_run": min_run, "unlock_steps": unlock_steps, "unlock_hold": unlock_hold, "episodes": []}
    # reseeded and reset per episode
    ego = agent if agent is not None else load_player(player, layout, seed, unlock_steps=unlock_steps,
                                                      unlock_hold=unlock_hold)
    for ep in range(episodes):
        game = play_episode(layout, ego, registry.load(partner, layout=layout, agent="player_1", seed=seed + ep + 1),
                            seed + ep, steps)
        cells, acts = game["cells"], game["actions"]
        runs = []
        for start, end in still_runs(cells[:, 0], min_run):
            runs.append({"start": start, "length": end - start, "ego_cell": xy(cells[start, 0]),
                         "partner_cell": xy(cells[start, 1]), "partner_cell_after": xy(cells[end, 1]),
                         "partner_moves": int((cells[start + 1:end + 1, 1] != cells[start:end, 1]).sum()),
                         "ego_actions": "".join(ACTION_LETTERS[a] for a in acts[start:end, 0]),
                         "partner_actions": "".join(ACTION_LETTERS[a] for a in acts[start:end, 1])})
        breaker = getattr(ego, "lock_breaker", None)      # reset with the player at the episode's start
        out["episodes"].append({"return": game["return"], "still_share": sum(r["length"] for r in runs) / steps,
                                "breaks": None if breaker is None else breaker.breaks, "runs": runs})
    out["mean_return"] = float(np.mean([e["return"] for e in out["episodes"]]))
    out["mean_still_share"] = float(np.mean([e["still_share"] for e in out["episodes"]]))
    return out


def main(argv: Sequence[str] | None = None) -> None:
    p = diagnostic_parser(__doc__, seed=0)
    p.add_argument("--player", default="dizco", help="dizco, proposer, or a registry name")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--min-run", type=int, default=12, help="shortest still run listed, in steps")
    p.add_argument("--unlock-steps", type=int, default=None, metavar="K",
                   help="dizco only: break locks of K ticks (PlannerConfig.unlock_steps)")
    p.add_argument("--unlock-hold", type=int, default=0, metavar="T",
                   help="dizco only: after a break, stay aside up to T ticks (PlannerConfig.unlock_hold)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        out = trace(args.layout, args.player, args.partner, args.episodes, args.min_run, args.seed, args.steps,
                    unlock_steps=args.unlock_steps, unlock_hold=args.unlock_hold)
    except (ValueError, KeyError) as e:
        raise SystemExit(f"error: {e}") from None
    for i, ep in enumerate(out["episodes"]):
        broken = "" if ep["breaks"] is None else f", {ep['breaks']} lock(s) broken"
        print(f"episode {i}: return {ep['return']:.0f}, {100 * ep['still_share']:.1f}% of steps in still runs "
              f">= {args.min_run}{broken}")
        for r in ep["runs"]:
            print(f"  t {r['start']}-{r['start'] + r['length']}: ego on {r['ego_cell']}, partner {r['partner_cell']} "
                  f"-> {r['partner_cell_after']} ({r['partner_moves']} moves); ego {r['ego_actions'][:40]} "
                  f"partner {r['partner_actions'][:40]}")
    print(f"mean return {out['mean_return']:.1f}, mean still share {100 * out['mean_still_share']:.1f}%")
    if args.json:
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
