"""Fig. 6: driving with N = 2..8 vehicles, the world model composed over N - 1 vehicles vs baselines.

    python -m benchmarks.driving --episodes 20 --json benchmarks/results/driving.json \
        --png benchmarks/results/driving.png

vehicle_0 is driven by each method among N - 1 highway-env IDM/MOBIL drivers, vehicle 1 on the
access ramp (merge-v0's scene plus N - 2 highway cars). Methods:

- ``dizco_composed``: the world model trained on two-vehicle scenes, composed over every other
  vehicle (eq. 5), with the inverse planner (``dizco_agent.driving.planner``);
- ``dizco_nearest``: the same model conditioned on the nearest vehicle only (not composed);
  with ``--safety-ttc T`` the world-model planners play only actions that keep a constant-velocity
  time-to-collision of T seconds where one does (our addition; off by default), and with
  ``--safety-brake-gap G`` as well the cars ahead are checked for braking room instead
  (``dizco_agent.driving.safety``; not better, see docs/driving_results.md), a lane change too
  for the time to collision with ``--safety-strict-lane-change``; ``--max-distance M`` and
  ``--guidance W`` set which cars the sum runs over and each one's weight (measured: no change,
  docs/driving_results.md);
- ``dizco_product`` (opt-in, not in the default methods): the same model composed over every
  other vehicle as a product of per-vehicle action distributions (eq. 4; planner mode "product",
  which lets one vehicle veto an action);
- ``tree_search``: the expert that made the training data (``baselines.tree_search``);
- ``idm``: highway-env's own IDM/MOBIL driving vehicle_0 (an ``idm_agents`` env);
- ``ppo``: SB3 PPO trained on N = 2 (``dizco_agent.driving.ppo``).

Per (method, N): ``episodes`` episodes on the seeds ``seed .. seed + episodes - 1`` (the same
scenes for every method; disjoint from the expert data's seeds 0..). Reported, with standard
errors over episodes: ``reward`` (vehicle_0's merge reward averaged over its decisions),
``return`` (the same summed - not plotted: an episode ends at the road end, so on this road the
return grows with the time taken and a slow driver collects more), ``distance`` (metres driven
along the road), ``speed`` (mean speed over its decisions, m/s) and ``collision_rate`` (fraction
of episodes where it crashed). ``--json``
writes ``{"rows": [{"method", "n_vehicles", "reward", "reward_se", "distance", "speed",
"collision_rate", "episodes", "setup", "command", ...the other standard errors}]}`` after every
row (``command``: the command line that made the row; rows older than the field have none), and a
rerun with the same file keeps finished rows whose ``setup`` (driver knobs, model file digests,
seeds) is unchanged (resumable; a retrained model's rows are recomputed).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.config_cli import module_command
from dizco_agent.driving.dataset import ExpertDataConfig
from dizco_envs import highway_merge_v0
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.code_version import code_version
from dizco_envs.highway.scenario import IDLE, TARGET_SPEEDS

METHODS = ("dizco_composed", "dizco_nearest", "tree_search", "idm", "ppo", "dizco_product")
DEFAULT_METHODS = METHODS[:5]
EGO = "vehicle_0"
METRICS = ("reward", "return", "distance", "speed", "collision_rate")
PLOTTED = ("reward", "distance", "speed", "collision_rate")


class IDMDriver:
    """highway-env's IDM/MOBIL at the wheel: the env drives vehicle_0 (``idm_agents``), actions are ignored."""

    name = "idm"
    env_kwargs = {"idm_agents": (0,)}

    def reset(self) -> None:
        pass

    def act(self, env, agent: str) -> int:
        return IDLE


def make_driver(method: str, args: argparse.Namespace):
    if method == "tree_search":
        from baselines.tree_search import TreeSearchConfig, TreeSearchExpert
        return TreeSearchExpert(TreeSearchConfig(budget=args.budget, gamma=args.gamma,
                                                 lane_change_cost=args.lane_change_cost))
    if method == "idm":
        return IDMDriver()
    if method == "ppo":
        from dizco_agent.driving.ppo import PPODriver
        return PPODriver(args.ppo)
    from dizco_agent.config import SamplerConfig
    from dizco_agent.driving.planner import DrivingPlannerConfig, WorldModelPlanner
    from dizco_agent.driving.train import load_world_model
    model, _ = load_world_model(args.world_model)
    cfg = DrivingPlannerConfig(mode=method.split("_", 1)[1], samples=_samples(method, args), safety_ttc=args.safety_ttc,
                               safety_brake_gap=args.safety_brake_gap, safety_lead_decel=args.safety_lead_decel,
                               safety_strict_lane_change=args.safety_strict_lane_change,
                               product_prior=args.product_prior, **_composition(args),
                               sampler=SamplerConfig(steps=args.sampler_steps), seed=args.seed)
    return WorldModelPlanner(model, cfg)


def _composition(args: argparse.Namespace) -> dict[str, float]:
    """The composition knobs given on the command line (None: the planner config's default; the
    planner module, and torch with it, is imported only for the world-model methods)."""
    return {k: v for k, v in (("guidance", args.guidance), ("max_distance", args.max_distance)) if v is not None}


def _samples(method: str, args: argparse.Namespace) -> int:
    """World-model trajectories per decision (per vehicle condition for the product planner)."""
    return args.product_samples if method == "dizco_product" else args.samples


def _digest(path: str | Path) -> str:
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def driver_setup(method: str, args: argparse.Namespace) -> dict[str, Any]:
    """Everything that decides a row besides N and the episode count: a rerun keeps a row only
    when its setup is unchanged, so a retrained model or a new knob never reuses stale rows."""
    common = {"seed": args.seed, "horizon": args.horizon}
    if tuple(args.target_speeds) != TARGET_SPEEDS:           # rows made before the knob keep matching
        common["target_speeds"] = list(args.target_speeds)
    per_method = {
        "tree_search": lambda: {"budget": args.budget, "gamma": args.gamma, "lane_change_cost": args.lane_change_cost},
        "idm": lambda: {},
        "ppo": lambda: {"ppo": _digest(args.ppo)},
    }
    def world_model() -> dict:
        out = {"world_model": _digest(Path(args.world_model).with_suffix(".safetensors")),
               "samples": _samples(method, args), "sampler_steps": args.sampler_steps,
               "safety_ttc": args.safety_ttc}
        if args.safety_brake_gap > 0:                         # rows made before the knob keep matching
            out.update(safety_brake_gap=args.safety_brake_gap, safety_lead_decel=args.safety_lead_decel)
        if args.safety_strict_lane_change:                    # likewise
            out["safety_strict_lane_change"] = True
        from dizco_agent.driving.planner import DrivingPlannerConfig
        out.update({k: v for k, v in _composition(args).items()       # likewise
                    if v != getattr(DrivingPlannerConfig, k)})
        return out
    setup = {**common, **per_method.get(method, world_model)()}
    if method == "dizco_product":
        setup["product_prior"] = args.product_prior
    return setup


def run_episode(driver, n_vehicles: int, seed: int, horizon: int = 40,
                target_speeds: tuple[float, ...] = TARGET_SPEEDS) -> dict[str, float]:
    """One episode of ``driver`` at the wheel of vehicle_0; its metrics."""
    env = highway_merge_v0.parallel_env(n_vehicles=n_vehicles, idm_vehicles="others", ramp_vehicle=True,
                                        horizon=horizon, target_speeds=target_speeds,
                                        **getattr(driver, "env_kwargs", {}))
    env.reset(seed=seed)
    driver.reset()
    ret, speeds, info = 0.0, [], {}
    while env.agents:
        _, rewards, _, _, infos = env.step({EGO: driver.act(env, EGO)})
        info = infos[EGO]
        ret += rewards[EGO]
        speeds.append(info["speed"])
    return {"reward": ret / len(speeds), "return": ret, "distance": info["distance"], "speed": float(np.mean(speeds)),
            "collision_rate": float(info["crashed"])}


def summarise(method: str, n_vehicles: int, episodes: list[dict[str, float]]) -> dict[str, Any]:
    row: dict[str, Any] = {"method": method, "n_vehicles": n_vehicles, "episodes": len(episodes)}
    for m in METRICS:
        v = np.array([e[m] for e in episodes], np.float64)
        row[m] = float(v.mean())
        row[f"{m}_se"] = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return row


def plot(rows: list[dict[str, Any]], path: str | Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    titles = {"reward": "mean reward (per decision)", "distance": "total distance (m)",
              "speed": "average speed (m/s)", "collision_rate": "collision rate"}
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    for ax, m in zip(axes, PLOTTED):
        for method in dict.fromkeys(r["method"] for r in rows):
            rs = sorted((r for r in rows if r["method"] == method), key=lambda r: r["n_vehicles"])
            ax.errorbar([r["n_vehicles"] for r in rs], [r[m] for r in rs], yerr=[r[f"{m}_se"] for r in rs],
                        marker="o", capsize=3, label=method)
        ax.set(title=titles[m], xlabel="number of vehicles N")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Highway merge: world model trained on N = 2, evaluated on N vehicles (standard errors)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _n_list(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def main(argv: list[str] | None = None) -> int:
    from dizco_agent.driving.ppo import DEFAULT_PPO
    from dizco_agent.driving.train import DEFAULT_MODEL
    p = argparse.ArgumentParser(prog="python -m benchmarks.driving", description=__doc__.split("\n\n")[0])
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), choices=METHODS)
    p.add_argument("--n-vehicles", default="2-8", help="e.g. 2-8 or 2,4,8")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=10_000, help="first evaluation seed")
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--budget", type=int, default=75, help="tree-search budget")
    p.add_argument("--gamma", type=float, default=0.7, help="tree-search discount")
    p.add_argument("--lane-change-cost", type=float, default=ExpertDataConfig.lane_change_cost,
                   help="tree-search lane-change cost (default: the expert that made the world model's data)")
    p.add_argument("--world-model", default=str(DEFAULT_MODEL), help="exported model stem")
    p.add_argument("--ppo", default=str(DEFAULT_PPO), help="SB3 PPO .zip")
    p.add_argument("--samples", type=int, default=4, help="world-model trajectories per decision")
    p.add_argument("--sampler-steps", type=int, default=4)
    p.add_argument("--safety-ttc", type=float, default=0.0,
                   help="world-model planners: the inverse planner's time-to-collision filter in seconds "
                        "(0: off, the paper's planner; see dizco_agent.driving.planner)")
    p.add_argument("--safety-brake-gap", type=float, default=0.0, metavar="M",
                   help="with --safety-ttc: check the cars ahead for braking room instead, keeping a bumper gap "
                        "of M metres while braking (0: off; dizco_agent.driving.safety)")
    p.add_argument("--safety-lead-decel", action="store_true",
                   help="with --safety-brake-gap: extrapolate the cars ahead with their observed deceleration")
    p.add_argument("--safety-strict-lane-change", action="store_true",
                   help="with --safety-brake-gap: a lane change keeps the time-to-collision margin to the cars "
                        "ahead too, and when no action is safe the fallback keeps the lane")
    p.add_argument("--guidance", type=float, default=None, metavar="W",
                   help="world-model planners: guidance weight w of each vehicle condition (default, eq. 5: 1)")
    p.add_argument("--max-distance", type=float, default=None, metavar="M",
                   help="world-model planners: vehicles farther than M metres are not conditioned on "
                        "(default: highway-env's perception distance)")
    p.add_argument("--product-samples", type=int, default=16,
                   help="dizco_product: trajectories per vehicle condition (their votes estimate p(a | c_k))")
    p.add_argument("--product-prior", type=float, default=1.0,
                   help="dizco_product: exponent of eq. 4's 1 / p(a)^(K - 1) (0: plain product)")
    p.add_argument("--target-speeds", type=float, nargs="+", default=list(TARGET_SPEEDS), metavar="V",
                   help="m/s grid of vehicle_0's FASTER / SLOWER (merge-v0: 20 25 30)")
    p.add_argument("--json", default=None, help="results file (rows kept on rerun: resumable)")
    p.add_argument("--png", default=None, help="Fig. 6-style plot")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        ns = _n_list(a.n_vehicles)
        for n in ns:
            highway_merge_v0.parallel_env(n_vehicles=n, idm_vehicles="others",
                                          target_speeds=tuple(a.target_speeds))     # validates N and the grid
        if a.episodes < 1:
            raise ValueError("--episodes must be >= 1")
        drivers = {m: make_driver(m, a) for m in a.methods}
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    setups = {m: driver_setup(m, a) for m in a.methods}
    command, code = module_command("benchmarks.driving", argv), code_version()
    rows: list[dict[str, Any]] = []
    if a.json and Path(a.json).exists():
        # Rows of methods not run now stay as they are; those of the methods run are kept only where
        # they are still valid (same episodes and setup), and the rest is recomputed.
        rows = [r for r in json.loads(Path(a.json).read_text()).get("rows", []) if r["method"] not in setups
                or (r.get("episodes") == a.episodes and r.get("setup") == setups[r["method"]])]
    done = {(r["method"], r["n_vehicles"]) for r in rows if r["method"] in setups}
    todo = [(m, n) for m in a.methods for n in ns if (m, n) not in done]
    from tqdm import tqdm
    bar = tqdm(total=len(todo) * a.episodes, desc="driving benchmark", disable=a.no_progress)
    for method, n in todo:
        eps = []
        for e in range(a.episodes):
            eps.append(run_episode(drivers[method], n, a.seed + e, a.horizon, tuple(a.target_speeds)))
            bar.update(1)
        rows.append({**summarise(method, n, eps), "setup": setups[method], "command": command, "code": code})
        bar.set_postfix(method=method, n=n, reward=f"{rows[-1]['reward']:.2f}")
        if a.json:
            atomic_write_json(Path(a.json), {"rows": rows})
    bar.close()
    rows.sort(key=lambda r: (METHODS.index(r["method"]), r["n_vehicles"]))
    if a.json:
        atomic_write_json(Path(a.json), {"rows": rows})
    if a.png:
        plot(rows, a.png)
    print(f"{'method':16s} {'N':>2s} {'reward':>14s} {'distance':>9s} {'speed':>6s} {'collisions':>10s}")
    for r in rows:
        print(f"{r['method']:16s} {r['n_vehicles']:2d} {r['reward']:7.2f} ± {r['reward_se']:4.2f} "
              f"{r['distance']:9.1f} {r['speed']:6.2f} {r['collision_rate']:10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
