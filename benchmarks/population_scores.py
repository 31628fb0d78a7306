"""How well each cooperator plays with the TRAINING population (never the held-out partners).

    python -m benchmarks.population_scores --layout counter_circuit [--policies expert fcp ...]
                                           [--episodes 4] [--seed 7] [--json PATH [--merge]]

For every policy: the team reward with each partner of the layout's manifest
(``baselines.training_population``), ``--episodes`` 400-step episodes in each seat, and over the
partners their mean, how many partners it scores 0 with, and the score with ``bc_train``. This is
the yardstick used to choose the expert that generates DiZCo's data (``baselines.families
expert``): the held-out human proxy is not consulted, so choosing by it leaks nothing.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from baselines import registry
from baselines.evaluate import play_both_seats
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.overcooked.layouts import available_layouts

COOPERATORS = ("expert", "fcp", "mep", "comedi", "gamma", "gamma_ha", "ppo_bc")


def population_scores(layout: str, policy: str, episodes: int, seed: int) -> dict:
    partners = [e.name for e in registry.training_population(layout) if e.name != policy]
    ego = registry.load(policy, layout=layout)
    per = {}
    for name in partners:
        first, second = play_both_seats(layout, ego, registry.load(name, layout=layout), episodes=episodes, seed=seed)
        per[name] = float(np.mean(first.returns + second.returns))
    values = np.array(list(per.values()))
    return {"policy": policy, "mean": float(values.mean()), "zeros": int((values == 0).sum()),
            "partners": len(values), "bc_train": per.get("bc_train"), "per_partner": per}


def merge_rows(old: dict, new: dict) -> dict:
    """``old`` with ``new``'s rows in place of the same policies' (appended when new); the two
    must be measured alike, or one table would mix episode counts or seeds."""
    for key in ("layout", "episodes_per_seat", "seed"):
        if old.get(key) != new[key]:
            raise SystemExit(f"error: cannot merge: the existing JSON has {key} = {old.get(key)!r}, "
                             f"this run {new[key]!r}")
    fresh = {r["policy"]: r for r in new["rows"]}
    rows = [fresh.pop(r["policy"], r) for r in old["rows"]]
    return {**old, "rows": rows + list(fresh.values())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit", choices=available_layouts())
    parser.add_argument("--policies", nargs="+", help=f"default: the shipped ones of {', '.join(COOPERATORS)}")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per seat and partner")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--merge", action="store_true",
                        help="replace these policies' rows in an existing --json (same layout, episodes and seed)")
    args = parser.parse_args(argv)
    if args.merge and not args.json:
        parser.error("--merge needs --json")
    shipped = registry.available(args.layout)
    names = args.policies or [n for n in COOPERATORS if n in shipped]
    missing = [n for n in names if n not in shipped]
    if missing:
        raise SystemExit(f"error: {missing} are not shipped for {args.layout!r}; shipped: {', '.join(shipped)}")
    rows = [population_scores(args.layout, n, args.episodes, args.seed)
            for n in tqdm(names, desc=f"population scores {args.layout}", unit="policy")]
    print(f"{args.layout}: team reward with each training partner, {args.episodes} episodes per seat, "
          f"seed {args.seed}\n")
    print("| policy | mean over partners | partners scored 0 with | with bc_train |\n|---|---|---|---|")
    for r in rows:
        bc = "" if r["bc_train"] is None else f"{r['bc_train']:.1f}"
        print(f"| {r['policy']} | {r['mean']:.1f} | {r['zeros']}/{r['partners']} | {bc} |")
    if args.json:
        doc = {"layout": args.layout, "episodes_per_seat": args.episodes, "seed": args.seed, "rows": rows}
        if args.merge and args.json.exists():
            doc = merge_rows(json.loads(args.json.read_text()), doc)
        atomic_write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
