"""Where a player loses to another: hand the seat over half-way, and score each half.

    python -m benchmarks.handover --layout counter_circuit --first dizco --second scripted_counter_passer
                                  [--partner bc_train] [--at 200] [--episodes 8] [--seed 0] [--json PATH]

Two players A (``--first``) and B (``--second``) are played in the four orders A -> A, A -> B,
B -> A and B -> B with a training partner: the first player plays steps 0 .. at - 1, then the
second one takes the seat, freshly reset, from the state the first one left (so A -> A is A
restarted at ``at`` too, and the four cells differ only in who plays each half). Every cell plays
the same ``--episodes`` seeds in each seat. Per cell: the mean team reward of each half.

Why: DiZCo imitates a scripted expert and scores well below it with the training partners. That
gap is either a slower rate in any state (A's halves below B's, whatever the state it starts
from) or worse states (B's second half from A's state, A -> B, below B's from its own, B -> B).
The two call for different fixes: better plans, or getting out of the situations A gets into.
A diagnostic, not a score: held-out partners are refused, as in tuning.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from baselines import registry
from baselines.config_cli import module_command
from baselines.evaluate import play_steps
from baselines.policy import Policy
from baselines.registry import HELD_OUT
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.code_version import code_version

from .diagnostic_args import diagnostic_parser, load_player

SEATS = ("player_0", "player_1")


class Handover:
    """Plays ``first`` for steps 0 .. ``at`` - 1 of an episode, then ``second``, reset at the switch.

    One kitchen at a time (``play_steps`` with one episode): the switch is at the same step in all
    rows, so a batch would work too, but DiZCo plans one kitchen per instance.
    """

    def __init__(self, first: Policy, second: Policy, at: int):
        if at < 0:
            raise ValueError(f"the handover step must be >= 0, got {at}")
        self.first, self.second, self.at = first, second, at
        self.name = f"{first.name}->{second.name}@{at}"
        self.t = 0

    @property
    def active(self) -> Policy:
        return self.first if self.t < self.at else self.second

    @property
    def obs_type(self):          # read by play_steps before every step: the active player's view
        return self.active.obs_type

    def seed(self, seed: int) -> None:
        for p in (self.first, self.second):
            if hasattr(p, "seed"):
                p.seed(seed)

    def reset(self) -> None:
        self.t = 0
        self.first.reset()

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        if self.t == self.at:
            self.second.reset()  # it starts from this state, as at an episode start
        actions = self.active.act_batch(observations)
        self.t += 1
        return actions


def play_cell(layout: str, first: str, second: str, partner: str, at: int, episodes: int, seed: int,
              steps: int, progress: bool = True) -> dict:
    """``episodes`` games per seat of ``first`` -> ``second`` with ``partner``; each half's returns."""
    halves: list[tuple[float, float]] = []
    games = [(seat, ep) for seat in range(len(SEATS)) for ep in range(episodes)]
    for seat, ep in tqdm(games, desc=f"{first} -> {second}", unit="game", disable=not progress):
        ego_seat = SEATS[seat]
        game_seed = seed + 1000 * seat + ep
        # fresh players per game: a game is replayed by its seed alone
        a, b = (load_player(name, layout, game_seed, agent=ego_seat) for name in (first, second))
        ego = Handover(a, b, at)
        other = registry.load(partner, layout=layout, agent=SEATS[1 - seat], seed=game_seed + 1)
        pair = (ego, other) if seat == 0 else (other, ego)
        early = late = 0.0
        for t, (_, _, rewards) in enumerate(play_steps(layout, *pair, 1, game_seed, steps)):
            if t < at:
                early += float(rewards[0])
            else:
                late += float(rewards[0])
        halves.append((early, late))
    h = np.array(halves)
    return {"first": first, "second": second, "episodes": len(halves),
            "first_half": h[:, 0].tolist(), "second_half": h[:, 1].tolist(),
            "first_half_mean": float(h[:, 0].mean()), "second_half_mean": float(h[:, 1].mean()),
            "total_mean": float(h.sum(1).mean())}


def handover(layout: str, first: str, second: str, partner: str, at: int, episodes: int, seed: int,
             steps: int, progress: bool = True) -> dict:
    """The four cells A -> A, A -> B, B -> A, B -> B (module docstring)."""
    if partner in HELD_OUT:
        raise ValueError(f"{partner!r} is held out; compare players with a training partner")
    if not 0 < at < steps:
        raise ValueError(f"--at must lie strictly inside the episode (0 < at < {steps}), got {at}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    orders = [(first, first), (first, second), (second, first), (second, second)]
    cells = []
    for a, b in orders:
        cells.append(play_cell(layout, a, b, partner, at, episodes, seed, steps, progress))
    return {"layout": layout, "partner": partner, "at": at, "steps": steps, "seed": seed,
            "episodes_per_seat": episodes, "cells": cells, "code": code_version()}


def _se(xs) -> float:
    """Standard error of the mean (0 for a single value)."""
    xs = np.asarray(xs, np.float64)
    return float(xs.std(ddof=1) / np.sqrt(len(xs))) if len(xs) > 1 else 0.0


def markdown(out: dict) -> str:
    lines = [f"| first -> second (switch at step {out['at']}) | steps 0-{out['at'] - 1} | "
             f"steps {out['at']}-{out['steps'] - 1} | whole game |", "|---|---|---|---|"]
    for c in out["cells"]:
        total = np.add(c["first_half"], c["second_half"])
        lines.append(f"| {c['first']} -> {c['second']} | {c['first_half_mean']:.1f} ± {_se(c['first_half']):.1f} | "
                     f"{c['second_half_mean']:.1f} ± {_se(c['second_half']):.1f} | "
                     f"{total.mean():.1f} ± {_se(total):.1f} |")
    return "\n".join(lines) + f"\n\n(mean ± standard error, n = {out['cells'][0]['episodes']} games per cell)"


def main(argv: Sequence[str] | None = None) -> None:
    p = diagnostic_parser(__doc__, seed=0)
    p.add_argument("--first", default="dizco", help="dizco, proposer, or a registry name")
    p.add_argument("--second", required=True, help="dizco, proposer, or a registry name")
    p.add_argument("--at", type=int, default=200, help="the step at which the second player takes the seat")
    p.add_argument("--episodes", type=int, default=8, help="games per seat and cell")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        out = handover(args.layout, args.first, args.second, args.partner, args.at, args.episodes, args.seed,
                       args.steps)
    except (ValueError, KeyError) as e:
        raise SystemExit(f"error: {e}") from None
    out["command"] = module_command("benchmarks.handover", argv)
    print(markdown(out))
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")


if __name__ == "__main__":
    main()
