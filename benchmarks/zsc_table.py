"""The zero-shot coordination table: team reward with the held-out human proxy.

    python -m benchmarks.zsc_table [--episodes 5] [--layouts counter_circuit multi_strategy]
                                   [--methods dizco_infer fcp ...] [--json PATH [--merge]] [--seed 0]

Rows are methods, columns layouts; each cell is the team reward of the method with the
held-out ``human_proxy`` over 400-step episodes, mean ± std over ``--episodes`` episodes in
EACH seat (the method as player_0, then as player_1; reported together, and per seat in the
JSON), beside the paper's figure. A method whose checkpoints are not shipped on a layout is
listed as "not shipped" - never filled in. Seeds are fixed and printed. The default of 5
episodes per seat keeps the main job near 45 minutes on 2 cores: a DiZCo agent re-plans every step
(a 400-step episode takes 45-80 s on one core); ``--episodes 10`` gives the 20 episodes per
cell of the issue's target in about twice the time. ``--merge`` fills a JSON table
one method and layout at a time (same episodes and seed; cells of other runs are kept).

The Multi-Strategy proxy: no human data exists for that layout, so its ``human_proxy`` is the
Counter-Circuit human-test-split BC network applied to Multi-Strategy's featurized state (see
``baselines/bc.py``; the 96 features mean the same on any two-pot kitchen, but the network never
saw tomatoes). The table also reports each method with the held-out human-like scripted cook
(``scripted_human_like``) as a second, evaluation-only partner.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from baselines import registry
from baselines.config_cli import module_command
from baselines.evaluate import play_pair
from baselines.policy import Policy
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.code_version import code_version

# The paper's table (team reward with the held-out human proxy; Counter Circuit, Multi-Strategy).
PAPER = {
    "dizco": (122.0, 104.0), "proposer_only": (56.8, 39.2), "gamma_ha": (91.84, 34.05),
    "comedi": (69.62, 32.02), "mep": (76.19, 64.02), "fcp": (32.11, 44.22),
}
LAYOUTS = ("counter_circuit", "multi_strategy")
PROXY_NOTE = {
    "counter_circuit": "human_proxy = BC (MLP 64-64, featurized state) on the 2019 human test split",
    "multi_strategy": "human_proxy = the counter-circuit test-split BC network applied to multi_strategy's "
                      "featurized state (no human data exists for this layout)",
}


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    paper_key: str | None
    factory: Callable[[str, int], Policy | None]   # (layout, seed) -> a fresh player, None if not shipped
    default: bool = True                           # in the main job's table (off: run it with --methods)


def _shipped(policy_name: str) -> Callable[[str, int], Policy | None]:
    def make(layout: str, seed: int) -> Policy | None:
        if policy_name not in registry.available(layout):
            return None
        return registry.load(policy_name, layout=layout, seed=seed)
    return make


def _dizco(mode: str, **overrides) -> Callable[[str, int], Policy | None]:
    def make(layout: str, seed: int) -> Policy | None:
        from dizco_agent.policy import CHECKPOINTS, DizcoPolicy
        if not (CHECKPOINTS / layout / "world_model.json").exists():
            return None
        return _Batched(lambda: DizcoPolicy.from_pretrained(layout, partner_mode=mode, synchronous=True,
                                                            seed=seed, **overrides))
    return make


def _proposer_only(layout: str, seed: int) -> Policy | None:
    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    from dizco_agent.policy import CHECKPOINTS
    if not (CHECKPOINTS / layout / "proposer.json").exists():
        return None
    return _Batched(lambda: ProposerOnlyPolicy.from_pretrained(layout, synchronous=True, seed=seed))


class _Batched:
    """One DiZCo instance per kitchen, so batched evaluation keeps each kitchen's own plan."""

    stateless = False

    def __init__(self, make: Callable[[], Policy]):
        self.make, self.agents = make, []
        probe = make()
        self.name, self.obs_type, self.obs_shape = probe.name, probe.obs_type, probe.obs_shape
        probe.close()

    def reset(self) -> None:
        for a in self.agents:
            a.close()
        self.agents = []

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        while len(self.agents) < len(observations):
            self.agents.append(self.make())
        return np.array([a.act(o) for a, o in zip(self.agents, observations)])


METHODS: tuple[Method, ...] = (
    Method("dizco_infer", "DiZCo, partner inferred online from recent history", "dizco", _dizco("infer")),
    Method("dizco_uncond", "DiZCo, unconditional world model (dropped partner id)", "dizco", _dizco("unconditional")),
    # The opt-in rows below are of eq. 3 (the plan and partner conditions composed,
    # PlannerConfig.world_conditioning), the offline default when they were measured.
    # The previous offline default itself; opt-in: --methods dizco_composed.
    Method("dizco_composed", "DiZCo with partner inference, the plan and partner conditions composed (eq. 3)",
           "dizco", _dizco("infer", world_conditioning="composed"), default=False),
    # The paper's offline search budget; the shipped default is its real-time one (I = 5, J = 2).
    # About 2.5x the planning time, so not in the main job: --methods dizco_i10_j5. Pinned to the
    # planner it was measured with (Algorithm 1's scoring on the frames, a plan every 2 steps).
    Method("dizco_i10_j5", "DiZCo with partner inference and the paper's offline search, I = 10, J = 5, "
           "scored on the imagined frames, re-planning every 2 steps", "dizco",
           _dizco("infer", num_candidates=10, sims_per_candidate=5, score_grounded=False, plan_steps=2,
                  world_conditioning="composed"),
           default=False),
    # Algorithm 1's scoring on the imagined frames (the default scores them on their real
    # successors, PlannerConfig.score_grounded), re-planning every 2 steps as when it was the
    # default; opt-in: --methods dizco_frames.
    Method("dizco_frames", "DiZCo with partner inference, each imagined future scored on its frames (Algorithm 1), "
           "re-planning every 2 steps", "dizco",
           _dizco("infer", score_grounded=False, plan_steps=2, world_conditioning="composed"), default=False),
    # The previous default, re-planning every 2 steps (PlannerConfig.plan_steps is 1 since): half
    # the planning; opt-in: --methods dizco_replan2.
    Method("dizco_replan2", "DiZCo with partner inference, re-planning every 2 steps", "dizco",
           _dizco("infer", plan_steps=2, world_conditioning="composed"), default=False),
    # The learned state value at the end of an 8-step grounded prefix (PlannerConfig.value_steps);
    # opt-in: --methods dizco_value.
    Method("dizco_value", "DiZCo with partner inference, 8 steps grounded and then the learned state value",
           "dizco", _dizco("infer", value_steps=8, world_conditioning="composed"), default=False),
    Method("proposer_only", "the action proposal model alone (no world model, no search)", "proposer_only",
           _proposer_only),
    Method("gamma_ha", "GAMMA-style: PPO vs partners sampled from the human-adapted VAE (counter circuit: started at "
           "FCP)", "gamma_ha", _shipped("gamma_ha")),
    Method("gamma", "GAMMA-style without human adaptation: PPO vs partners sampled from the population VAE", None,
           _shipped("gamma")),
    Method("comedi", "CoMeDi-style: best response to the cross-play-minimising population, started at FCP",
           "comedi", _shipped("comedi")),
    Method("mep", "MEP: prioritized best response to the maximum-entropy population, started at FCP", "mep",
           _shipped("mep")),
    Method("fcp", "FCP: best response to self-play seeds at init/mid/final", "fcp", _shipped("fcp")),
    Method("ppo_bc", "PPO_BC: best response to bc_train (Carroll et al. 2019)", None, _shipped("ppo_bc")),
    Method("expert", "the expert cooperator (best response to the training population)", None, _shipped("expert")),
    Method("self_play", "self-play PPO, seed 0 (reference)", None, _shipped("sp_s0")),
    Method("bc_train", "BC on the human train split (reference)", None, _shipped("bc_train")),
)


def evaluate(method: Method, layout: str, partner_name: str, episodes: int, seed: int) -> dict | None:
    first = method.factory(layout, seed)
    if first is None:
        return None
    a = play_pair(layout, first, registry.load(partner_name, layout=layout, seed=seed + 1), episodes, seed=seed)
    second = method.factory(layout, seed + 2)
    b = play_pair(layout, registry.load(partner_name, layout=layout, seed=seed + 3), second, episodes, seed=seed + 1)
    returns = np.array(a.returns + b.returns)
    return {"mean": float(returns.mean()), "std": float(returns.std()), "episodes": int(returns.size),
            "as_player_0": [a.mean, a.std], "as_player_1": [b.mean, b.std],
            # Per episode (seat 0's, then seat 1's), so two rows on the same seeds can be paired.
            "returns": [float(r) for r in returns]}


def _evaluate_cell(job: tuple[str, str, str, int, int]) -> dict | None:
    """One cell in a worker process (methods are looked up by name: their factories are closures)."""
    import torch
    torch.set_num_threads(1)
    name, layout, partner, episodes, seed = job
    return evaluate(next(m for m in METHODS if m.name == name), layout, partner, episodes, seed)


def _run_cells(jobs: list[tuple[str, str, str, int, int]], workers: int) -> list[dict | None]:
    """Every cell, in ``workers`` processes (one core each); results in job order."""
    if workers <= 1:
        return [_evaluate_cell(j) for j in tqdm(jobs, desc="zsc table", unit="cell")]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    results: list[dict | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
        futures = {pool.submit(_evaluate_cell, j): k for k, j in enumerate(jobs)}
        for f in tqdm(as_completed(futures), total=len(jobs), desc="zsc table", unit="cell"):
            results[futures[f]] = f.result()
    return results


def _paper(method: Method, layout: str) -> float | None:
    return PAPER.get(method.paper_key, (None, None))[LAYOUTS.index(layout)] if method.paper_key else None


def _kept_rows(path: Path | None, episodes: int, seed: int, replaced: set[tuple[str, str]]) -> list[dict]:
    """Rows of ``path`` whose (method, layout) is not in ``replaced``; refuses a table made with other settings."""
    if path is None:
        raise SystemExit("--merge needs --json PATH (the table to fill in)")
    if not path.exists():
        return []
    old = json.loads(path.read_text())
    if old.get("episodes_per_seat") != episodes or old.get("seeds", [None])[0] != seed:
        raise SystemExit(f"--merge: {path} was made with {old.get('episodes_per_seat')} episodes per seat and seed "
                         f"{old.get('seeds', [None])[0]}, this run uses {episodes} and {seed}; cells of different "
                         "runs are not comparable, start a new file")
    return [r for r in old["rows"] if (r["method"], r["layout"]) not in replaced]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=5, help="episodes per seat (10 per cell)")
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    parser.add_argument("--methods", nargs="+", default=[m.name for m in METHODS if m.default],
                        choices=[m.name for m in METHODS])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--merge", action="store_true",
                        help="keep the rows already in --json (same episodes and seed) and replace only those of "
                             "--methods on --layouts: the table can be filled in one method and layout at a time")
    parser.add_argument("--workers", type=int, default=2, help="processes, one core each (cells are independent)")
    args = parser.parse_args(argv)
    import time
    t0 = time.perf_counter()
    methods = [m for m in METHODS if m.name in args.methods]
    replaced = {(m.name, lay) for m in methods for lay in args.layouts}
    if args.merge:
        _kept_rows(args.json, args.episodes, args.seed, replaced)       # a mismatched file fails before the run
    jobs = [(m, lay, p) for m in methods for lay in args.layouts for p in ("human_proxy", "scripted_human_like")]
    results = _run_cells([(m.name, lay, p, args.episodes, args.seed) for m, lay, p in jobs], args.workers)
    # Read the kept rows only now, so rows another run merged in meanwhile are kept too.
    rows = _kept_rows(args.json, args.episodes, args.seed, replaced) if args.merge else []
    # Per row, as a merged file keeps rows made by earlier runs and code.
    code, command = code_version(), module_command("benchmarks.zsc_table", argv)
    for (m, lay, partner), res in zip(jobs, results):
        paper = _paper(m, lay) if partner == "human_proxy" else None
        result = ({"mean": None, "std": None, "episodes": 0, "shipped": False} if res is None
                  else {**res, "shipped": True})
        rows.append({"method": m.name, "layout": lay, "partner": partner, "paper": paper, **result, "code": code,
                     "command": command})
    print(f"seeds: method {args.seed}/{args.seed + 2}, partner {args.seed + 1}/{args.seed + 3}; "
          f"{args.episodes} episodes of 400 steps per seat (both seats reported together)")
    layouts = [lay for lay in LAYOUTS if any(r["layout"] == lay for r in rows)]
    for lay in layouts:
        print(f"- {lay}: {PROXY_NOTE[lay]}")
    head = " | ".join(f"{lay} (ours) | {lay} (paper) | {lay} with human_like" for lay in layouts)
    print(f"\n| method | {head} |\n|---|" + "---|" * (3 * len(layouts)))

    def cell(method: str, lay: str, partner: str) -> str:
        r = next((r for r in rows if r["method"] == method and r["layout"] == lay and r["partner"] == partner), None)
        return "not run" if r is None else "not shipped" if not r["shipped"] else f"{r['mean']:.1f} ± {r['std']:.1f}"

    listed = {r["method"] for r in rows}
    for m in [m for m in METHODS if m.name in listed]:
        parts = []
        for lay in layouts:
            paper = _paper(m, lay)
            parts += [cell(m.name, lay, "human_proxy"), "" if paper is None else f"{paper:.1f}",
                      cell(m.name, lay, "scripted_human_like")]
        print(f"| {m.name} | " + " | ".join(parts) + " |")
    if args.json:
        doc = {"rows": rows, "proxy": PROXY_NOTE, "seeds": [args.seed, args.seed + 1, args.seed + 2, args.seed + 3],
               "episodes_per_seat": args.episodes, "wall_s": round(time.perf_counter() - t0, 1)}
        if args.merge:   # wall time of this run only; the kept rows came from earlier runs
            doc["merged"] = True
        atomic_write_json(args.json, doc)
    print(f"\nwall time {time.perf_counter() - t0:.0f} s ({args.workers} worker processes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
