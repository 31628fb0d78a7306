"""Where the world-model planner's decisions part from the tree-search expert's, and why.

    python -m benchmarks.driving_agreement [--mode composed] [--n-vehicles 2,8] [--episodes 10]
        [--seed 20000] [--safety-ttc 4] [--target-speeds 10 15 20 25 30] [--json PATH]

The planner drives vehicle_0 as in ``benchmarks.driving``. At every decision three meta-actions
are read from the same scene:

- ``model``: the inverse planner's match to the world model's predicted next state over every
  available action (what the paper's planner would play: no safety filter);
- ``played``: what the planner plays (with ``--safety-ttc`` > 0, the match among the safe actions);
- ``expert``: what the tree-search expert that made the world model's data would play there
  (planning on a copy of the road; its previous action is the one the planner played).

Per N it prints the share of decisions where the model agrees with the expert, where the played
action does, where the filter overrides the model, and where it overrides a model choice that
the expert shares; an override is blamed on the car on the access ramp when the model's action
passes the filter without it, and on the traffic otherwise. Then the most common
(model, played, expert) triples. The expert plans at every decision: at N = 8 it takes about
45 s per episode on one core. Decisions are seeded: the same arguments print the same.
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from baselines.config_cli import module_command
from baselines.tree_search import OptimisticPlanner, TreeSearchConfig
from dizco_agent.config import SamplerConfig
from dizco_agent.driving.dataset import ExpertDataConfig
from dizco_agent.driving.planner import (DrivingPlannerConfig, WorldModelPlanner, action_paths, allowed_actions,
                                         inverse_plan)
from dizco_agent.driving.safety import RAMP_Y, SafetyRule
from dizco_envs import highway_merge_v0
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.highway.scenario import ACTIONS, TARGET_SPEEDS

from .driving import EGO, _n_list

TOP_TRIPLES = 8


def override_cause(paths: dict[int, np.ndarray], others: np.ndarray, model_action: int, rule: SafetyRule,
                   vehicle=None) -> str:
    """Why the filter ``rule`` did not let ``model_action`` through (``paths``: each action's 1 s
    path; ``others`` (K, 7) the other cars; ``vehicle``: the ego, for the braking rule's paths):
    ``ramp`` when it passes once the cars on the access ramp are left out, ``traffic`` otherwise."""
    highway = others[others[:, 2] <= RAMP_Y]
    if len(highway) == len(others):
        return "traffic"
    if not len(highway):
        return "ramp"
    return "ramp" if model_action in allowed_actions(paths, highway, rule, vehicle) else "traffic"


def agreement_episode(planner: WorldModelPlanner, expert: OptimisticPlanner, n_vehicles: int, seed: int,
                      horizon: int, target_speeds: tuple[float, ...]) -> list[dict[str, Any]]:
    """One episode; a record per decision: the three actions, the override's cause, the ego's speed."""
    env = highway_merge_v0.parallel_env(n_vehicles=n_vehicles, idm_vehicles="others", ramp_vehicle=True,
                                        horizon=horizon, target_speeds=target_speeds)
    env.reset(seed=seed)
    planner.reset()
    expert.reset()
    out, previous = [], None
    while env.agents:
        played = planner.act(env, EGO)
        target = planner.last_prediction[:, 0].mean(axis=0)
        model = inverse_plan(env.scenario.fleet[0], target, env.scenario.available_actions(0),
                             planner.cfg.match_scale)
        plan = expert.plan(env.scenario, 0, previous_action=previous)
        state = env.state()
        rec = {"model": model, "played": played, "expert": plan[0] if plan else played,
               "speed": float(state[0, 3]), "cause": None}
        if played != model:
            paths = action_paths(env.scenario.fleet[0], env.scenario.available_actions(0))
            rec["cause"] = override_cause(paths, np.delete(state, 0, axis=0), model, planner.cfg.safety_rule,
                                          env.scenario.fleet[0])
        out.append(rec)
        previous = played
        env.step({EGO: played})
    return out


def summarise(n_vehicles: int, records: list[dict[str, Any]]) -> dict[str, Any]:
    d = len(records)
    share = lambda f: sum(1 for r in records if f(r)) / d      # noqa: E731 - a one-line tally
    triples = Counter((ACTIONS[r["model"]], ACTIONS[r["played"]], ACTIONS[r["expert"]]) for r in records)
    return {"n_vehicles": n_vehicles, "decisions": d,
            "model_agrees": share(lambda r: r["model"] == r["expert"]),
            "played_agrees": share(lambda r: r["played"] == r["expert"]),
            "overridden": share(lambda r: r["played"] != r["model"]),
            "overridden_expert_choice": share(lambda r: r["played"] != r["model"] == r["expert"]),
            "overridden_by_ramp": share(lambda r: r["cause"] == "ramp"),
            "overridden_by_traffic": share(lambda r: r["cause"] == "traffic"),
            "speed": float(np.mean([r["speed"] for r in records])),
            "triples": [{"model": m, "played": p, "expert": e, "share": c / d}
                        for (m, p, e), c in triples.most_common(TOP_TRIPLES)]}


def main(argv: list[str] | None = None) -> int:
    from dizco_agent.driving.train import DEFAULT_MODEL, load_world_model
    p = argparse.ArgumentParser(prog="python -m benchmarks.driving_agreement", description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", default="composed", choices=("composed", "nearest"))
    p.add_argument("--n-vehicles", default="2,8", help="e.g. 2-8 or 2,4,8")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=20_000, help="first seed (the driving tuning seeds)")
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--budget", type=int, default=75, help="the expert's tree-search budget")
    p.add_argument("--world-model", default=str(DEFAULT_MODEL), help="exported model stem")
    p.add_argument("--samples", type=int, default=4)
    p.add_argument("--sampler-steps", type=int, default=4)
    p.add_argument("--safety-ttc", type=float, default=4.0, help="the planner's filter (0: off)")
    p.add_argument("--safety-brake-gap", type=float, default=0.0, metavar="M",
                   help="the braking rule for the cars ahead (as benchmarks.driving; 0: off)")
    p.add_argument("--safety-strict-lane-change", action="store_true",
                   help="with the braking rule: lane changes keep the time to collision ahead too")
    p.add_argument("--target-speeds", type=float, nargs="+", default=[10.0, 15.0, 20.0, 25.0, 30.0], metavar="V",
                   help=f"vehicle_0's speed grid (merge-v0: {' '.join(f'{v:g}' for v in TARGET_SPEEDS)})")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    try:
        ns = _n_list(a.n_vehicles)
        for n in ns:
            highway_merge_v0.parallel_env(n_vehicles=n, idm_vehicles="others", target_speeds=tuple(a.target_speeds))
        if a.episodes < 1:
            raise ValueError("--episodes must be >= 1")
        cfg = DrivingPlannerConfig(mode=a.mode, samples=a.samples, safety_ttc=a.safety_ttc,
                                   safety_brake_gap=a.safety_brake_gap,
                                   safety_strict_lane_change=a.safety_strict_lane_change,
                                   sampler=SamplerConfig(steps=a.sampler_steps), seed=a.seed)
        expert = OptimisticPlanner(TreeSearchConfig(budget=a.budget,
                                                    lane_change_cost=ExpertDataConfig.lane_change_cost))
        model, _ = load_world_model(a.world_model)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    planner = WorldModelPlanner(model, cfg)
    from tqdm import tqdm
    rows = []
    with tqdm(total=len(ns) * a.episodes, desc="driving agreement") as bar:
        for n in ns:
            records = []
            for e in range(a.episodes):
                records += agreement_episode(planner, expert, n, a.seed + e, a.horizon, tuple(a.target_speeds))
                bar.update(1)
            rows.append(summarise(n, records))
    if a.json:
        command = module_command("benchmarks.driving_agreement", argv)
        atomic_write_json(Path(a.json), {"command": command, "mode": a.mode, "episodes": a.episodes, "seed": a.seed,
                                         "safety_ttc": a.safety_ttc, "safety": asdict(cfg.safety_rule),
                                         "rows": rows})
    print(f"{'N':>2s} {'decisions':>9s} {'model=expert':>12s} {'played=expert':>13s} {'overridden':>10s} "
          f"{'of expert':>9s} {'ramp':>5s} {'traffic':>7s} {'speed':>6s}")
    for r in rows:
        print(f"{r['n_vehicles']:2d} {r['decisions']:9d} {r['model_agrees']:12.1%} {r['played_agrees']:13.1%} "
              f"{r['overridden']:10.1%} {r['overridden_expert_choice']:9.1%} {r['overridden_by_ramp']:5.1%} "
              f"{r['overridden_by_traffic']:7.1%} {r['speed']:6.1f}")
        for t in r["triples"]:
            print(f"     model {t['model']:10s} played {t['played']:10s} expert {t['expert']:10s} {t['share']:6.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
