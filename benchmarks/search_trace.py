"""What the search sees while DiZCo plays: ties, the candidate chosen, and where the reward is.

    python -m benchmarks.search_trace --layout counter_circuit [--partner bc_train] [--frames]
    python -m benchmarks.search_trace --layout counter_circuit --num-candidates 10 --sims 5   # the paper's budget

Plays one synchronous episode of the shipped agent with a training partner and records every
search: how often all I candidates tie (so the tie-break, candidate 0, decides), how often a
candidate other than 0 is chosen, and the mean reward R per step of the scored trajectories
(grounded ones by default; ``--frames``: scored on the imagined frames, Algorithm 1), in blocks
of 4 steps over H. A diagnostic, not a score: the held-out partners are refused, as in tuning.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from baselines import registry
from baselines.evaluate import play_pair
from baselines.registry import HELD_OUT
from dizco_agent import DizcoPolicy
from dizco_agent.planning.reward import PlaneReward, discounted_sum
from dizco_envs.atomic_file import atomic_write_json

from .diagnostic_args import diagnostic_parser


class RecordingReward:
    """The agent's reward function as the search uses it, keeping each scoring call's per-step rewards."""

    def __init__(self, inner: PlaneReward):
        self.inner, self.calls = inner, []

    def trajectory_return(self, s0, futures, discount: float = 1.0) -> np.ndarray:
        steps = self.inner.step_rewards(s0, futures)
        self.calls.append(steps)
        return discounted_sum(steps, discount)


class _Watched:
    """The agent as a player that reads its last search after each move that re-planned."""

    stateless = False

    def __init__(self, agent: DizcoPolicy):
        self.agent, self.searches = agent, []
        self.name, self.obs_type, self.obs_shape = agent.name, agent.obs_type, agent.obs_shape

    def reset(self) -> None:
        self.agent.reset()

    def seed(self, seed: int) -> None:
        self.agent.seed(seed)

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        before = self.agent.plans_made
        out = self.agent.act_batch(observations)
        if self.agent.plans_made != before:
            r = self.agent.last_search
            self.searches.append((r.returns.max(axis=1), r.best[0]))   # each candidate's best simulation
        return out


def trace(layout: str, partner: str, frames: bool, seed: int, steps: int, agent: DizcoPolicy | None = None,
          num_candidates: int | None = None, sims: int | None = None) -> dict:
    """One episode's searches; ``num_candidates`` / ``sims`` (I, J) replace the shipped budget."""
    if partner in HELD_OUT:
        raise ValueError(f"{partner!r} is held out; trace with a training partner")
    if agent is None:
        budget = {k: v for k, v in (("num_candidates", num_candidates), ("sims_per_candidate", sims))
                  if v is not None}            # PlannerConfig refuses a bad one (0)
        agent = DizcoPolicy.from_pretrained(layout, synchronous=True, seed=seed, score_grounded=not frames,
                                            **budget)
    recorder = RecordingReward(agent.reward)
    agent.reward = recorder
    watched = _Watched(agent)
    result = play_pair(layout, watched, registry.load(partner, layout=layout, seed=seed + 1), 1, seed=seed,
                       horizon=steps)
    best = np.array([b for b, _ in watched.searches])
    chosen = np.array([c for _, c in watched.searches])
    tied = np.all(best == best[:, :1], axis=1)
    horizon = max(c.shape[1] for c in recorder.calls)
    per_step = np.concatenate([c for c in recorder.calls if c.shape[1] == horizon])
    blocks = per_step[:, : horizon // 4 * 4].reshape(len(per_step), -1, 4).sum(axis=2).mean(axis=0)
    return {"layout": layout, "partner": partner, "scored_on": "frames" if frames else "real successors",
            "seed": seed, "steps": steps, "num_candidates": agent.planner_cfg.num_candidates,
            "sims_per_candidate": agent.planner_cfg.sims_per_candidate,
            "episode_return": float(result.returns[0]), "searches": len(watched.searches),
            "all_tied": float(tied.mean()), "all_tied_at_zero": float((tied & (best[:, 0] == 0)).mean()),
            "chose_other_than_0": float((chosen != 0).mean()),
            "reward_per_4_steps": [round(float(x), 3) for x in blocks]}


def main(argv: Sequence[str] | None = None) -> None:
    p = diagnostic_parser(__doc__, seed=7000)
    p.add_argument("--frames", action="store_true", help="score on the imagined frames (Algorithm 1)")
    p.add_argument("--num-candidates", type=int, help="I (default: the shipped planner's)")
    p.add_argument("--sims", type=int, help="J, world-model simulations per candidate (default: the shipped planner's)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        out = trace(args.layout, args.partner, args.frames, args.seed, args.steps,
                    num_candidates=args.num_candidates, sims=args.sims)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    for k, v in out.items():
        print(f"{k}: {v}")
    if args.json:
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
