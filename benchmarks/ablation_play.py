"""The ablations that play episodes: search budget, planning horizon, proposer, partner conditioning,
and the search rule with the learned and a perfect world model.

Why together: all four are "the same agent with one knob changed, against the evaluation
partners", so they share one loop (``run_cells``), one cell format (``play_cell``) and one
table layout (rows = the knob, columns = partners). Each command module function is
``add_<name>(parser)``, ``run_<name>(args, models) -> dict``, ``markdown_<name>(result)`` and
``plot_<name>(result, png)``; ``benchmarks.ablations`` wires them to subcommands.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterable

import numpy as np
from tqdm import tqdm

from dizco_agent.config import Aggregate, PartnerMode

from .ablation_common import (HELD_OUT, PROPOSERS, WORLD_MODELS, Models, Variant, add_common, add_planner,
                              check_engine_partner, fmt, hypotheses_for, hypotheses_without, new_figure, planner_from,
                              play_cell, save_figure, training_partners)

PARTNER_MODES = tuple(m.value for m in PartnerMode)


@dataclass(frozen=True)
class SearchRule:
    """How the search picks among its candidates (``PlannerConfig.aggregate`` / ``warm_start`` /
    ``score_grounded``)."""

    aggregate: Aggregate
    warm_start: bool
    grounded: bool = False
    grounded_steps: int | None = None
    frame_tiebreak: bool = False
    discount: float = 1.0
    pickup_shaping: bool = False
    value_steps: int | None = None
    vote_tiebreak: bool = False


SEARCH_RULES = {"paper": SearchRule(Aggregate.MAX, False),      # Algorithm 1: the best of I x J
                "mean": SearchRule(Aggregate.MEAN, False),      # the best mean over J
                "mean_warm": SearchRule(Aggregate.MEAN, True),  # ... and the last plan as a candidate
                "grounded": SearchRule(Aggregate.MAX, False, True),   # Algorithm 1 on the real successors
                "grounded_mean": SearchRule(Aggregate.MEAN, False, True),
                "grounded_mean_warm": SearchRule(Aggregate.MEAN, True, True),
                # the first 8 / 16 steps on their real successors, the rest on the imagined frames
                "grounded_8": SearchRule(Aggregate.MAX, False, True, 8),
                "grounded_16": SearchRule(Aggregate.MAX, False, True, 16),
                # all grounded; ties on the real successors broken by the imagined frames' return
                "grounded_tiebreak": SearchRule(Aggregate.MAX, False, True, None, True),
                # all grounded; step k's reward weighted by 0.9 ** k
                "grounded_discount": SearchRule(Aggregate.MAX, False, True, discount=0.9),
                # all grounded; R also pays dish and ingredient pick-ups
                "grounded_pickups": SearchRule(Aggregate.MAX, False, True, pickup_shaping=True),
                # the first 8 steps grounded, then the learned value V of the 8th real successor
                "grounded_value": SearchRule(Aggregate.MAX, False, True, value_steps=8),
                # the same with 4 grounded steps: less of the open-loop drift before V
                "grounded_value4": SearchRule(Aggregate.MAX, False, True, value_steps=4),
                # all grounded; ties broken by the candidates' vote on the first action
                "grounded_vote": SearchRule(Aggregate.MAX, False, True, vote_tiebreak=True)}
PROPOSER_ALONE = "proposer alone"


def run_cells(models: Models, args: argparse.Namespace, jobs: Iterable[tuple[dict, Variant, str]], desc: str) -> list:
    """Play every (labels, variant, partner) job; a cell is the labels plus ``play_cell``'s stats."""
    jobs = list(jobs)
    cells = []
    for labels, variant, partner in tqdm(jobs, desc=desc, unit="cell"):
        cell = play_cell(models, args.layout, variant, partner, args.episodes, args.steps, args.seed)
        cells.append({**labels, "partner": partner, **cell})
    return cells


def _find(cells: list, partner: str, **labels) -> dict | None:
    return next((c for c in cells if c["partner"] == partner and all(c[k] == v for k, v in labels.items())), None)


def _pivot(cells: list, key: str, rows: list, partners: list, title: str) -> str:
    lines = [f"| {title} | " + " | ".join(partners) + " |", "|---|" + "---|" * len(partners)]
    for r in rows:
        lines.append(f"| {r} | " + " | ".join(fmt(_find(cells, p, **{key: r})) for p in partners) + " |")
    return "\n".join(lines)


def _errorbar_lines(ax, xs: list, cells: list, x_key: str, series: list, series_key: str, label_fmt: str) -> None:
    """One line per series value (mean over x, std as error bars); missing points are gaps."""
    for s in series:
        pts = [next((c for c in cells if c[x_key] == x and c[series_key] == s), None) for x in xs]
        means = [np.nan if c is None else c["mean"] for c in pts]
        stds = [np.nan if c is None else c["std"] for c in pts]
        ax.errorbar(xs, means, yerr=stds, marker="o", capsize=3, label=label_fmt.format(s))


def _log2_reward_axes(ax, xs: list, xlabel: str, title: str) -> None:
    """A log2 x axis ticked at ``xs``, team reward on y, title and legend."""
    ax.set_xscale("log", base=2)
    ax.set_xticks(xs, [str(x) for x in xs])
    ax.set_xlabel(xlabel)
    ax.set_ylabel("team reward (mean ± std)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def _grouped_bars(ax, groups: list, bars: list, cells: list, bar_key: str) -> None:
    width = 0.8 / max(len(bars), 1)
    for k, b in enumerate(bars):
        pts = [_find(cells, g, **{bar_key: b}) for g in groups]
        means = [0 if c is None else c["mean"] for c in pts]
        stds = [0 if c is None else c["std"] for c in pts]
        x = np.arange(len(groups)) + (k - (len(bars) - 1) / 2) * width
        ax.bar(x, means, width, yerr=stds, capsize=3, label=b)
        for xi, c in zip(x, pts):
            if c is None:
                ax.text(xi, 0, "n/a", ha="center", va="bottom", fontsize=6, rotation=90)
    ax.set_xticks(np.arange(len(groups)), groups, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("team reward (mean ± std)")
    ax.legend(fontsize=7)


# -- search budget (Fig. 5a) -----------------------------------------------------------------

def add_search_budget(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=10, partners=("human_proxy",))
    add_planner(p)
    p.add_argument("--grid-candidates", type=int, nargs="+", default=[1, 2, 5, 10], help="values of I")
    p.add_argument("--grid-sims", type=int, nargs="+", default=[1, 2, 5], help="values of J")


def run_search_budget(args: argparse.Namespace, models: Models) -> dict:
    base = planner_from(args, models)
    hyps = hypotheses_for(args.layout, base)
    jobs = [({"I": i, "J": j}, Variant(replace(base, num_candidates=i, sims_per_candidate=j), hypotheses=hyps), p)
            for p in args.partners for i in args.grid_candidates for j in args.grid_sims]
    return {"planner": asdict(base), "partners": args.partners,
            "grid": {"I": args.grid_candidates, "J": args.grid_sims},
            "cells": run_cells(models, args, jobs, "search budget")}


def markdown_search_budget(result: dict) -> str:
    out = []
    sims = result["grid"]["J"]
    for p in result["partners"]:
        out += [f"partner {p}: rows I (candidates), columns J (simulations per candidate)",
                "| I \\ J | " + " | ".join(str(j) for j in sims) + " |", "|---|" + "---|" * len(sims)]
        for i in result["grid"]["I"]:
            out.append(f"| {i} | " + " | ".join(fmt(_find(result["cells"], p, I=i, J=j)) for j in sims) + " |")
    return "\n".join(out)


def plot_search_budget(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure(len(result["partners"]))
    for ax, p in zip(axes, result["partners"]):
        cells = [c for c in result["cells"] if c["partner"] == p]
        _errorbar_lines(ax, result["grid"]["I"], cells, "I", result["grid"]["J"], "J", "J = {}")
        _log2_reward_axes(ax, result["grid"]["I"], "candidate plans I",
                          f"Search budget vs {p} (n={cells[0]['episodes']} per point)")
    save_figure(plt, fig, png, result)


# -- planning horizon (Fig. 5b) --------------------------------------------------------------

def add_horizon(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=10, partners=HELD_OUT)
    add_planner(p)
    p.add_argument("--horizons", type=int, nargs="+", default=[4, 8, 16, 32], help="values of H_plan")


def run_horizon(args: argparse.Namespace, models: Models) -> dict:
    base = planner_from(args, models)
    bad = [h for h in args.horizons if not 1 <= h <= base.horizon]
    if bad:
        raise SystemExit(f"error: H_plan values {bad} are outside [1, {base.horizon}] (the model's horizon)")
    hyps = hypotheses_for(args.layout, base)
    jobs = [({"plan_steps": h}, Variant(replace(base, plan_steps=h), hypotheses=hyps), p)
            for p in args.partners for h in args.horizons]
    return {"planner": asdict(base), "partners": args.partners, "horizons": args.horizons,
            "cells": run_cells(models, args, jobs, "planning horizon")}


def markdown_horizon(result: dict) -> str:
    return _pivot(result["cells"], "plan_steps", result["horizons"], result["partners"], "H_plan")


def plot_horizon(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure()
    ax = axes[0]
    _errorbar_lines(ax, result["horizons"], result["cells"], "plan_steps", result["partners"], "partner", "{}")
    _log2_reward_axes(ax, result["horizons"], "planning horizon H_plan (actions executed per plan)",
                      f"Planning horizon (n={result['cells'][0]['episodes']} per point)")
    save_figure(plt, fig, png, result)


# -- proposer (Fig. 4a and the proposer alone) -----------------------------------------------

def add_proposer(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=10, partners=HELD_OUT)
    add_planner(p)
    p.add_argument("--proposers", nargs="+", default=list(PROPOSERS), choices=PROPOSERS)


def run_proposer(args: argparse.Namespace, models: Models) -> dict:
    base = planner_from(args, models)
    hyps = hypotheses_for(args.layout, base)
    jobs = [({"proposer": k}, Variant(base, proposer=k, hypotheses=hyps), p)
            for p in args.partners for k in args.proposers]
    return {"planner": asdict(base), "partners": args.partners, "proposers": args.proposers,
            "cells": run_cells(models, args, jobs, "proposer")}


def markdown_proposer(result: dict) -> str:
    return _pivot(result["cells"], "proposer", result["proposers"], result["partners"], "proposer")


def plot_proposer(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure()
    _grouped_bars(axes[0], result["partners"], result["proposers"], result["cells"], "proposer")
    axes[0].set_title(f"Proposer ablation: same world model and search; proposer_only = no search "
                      f"(n={result['cells'][0]['episodes']} per bar)", fontsize=8)
    save_figure(plt, fig, png, result)


# -- partner conditioning --------------------------------------------------------------------

def add_partner(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=10, partners=HELD_OUT)
    add_planner(p, partner_mode=False)
    p.add_argument("--modes", nargs="+", default=list(PARTNER_MODES), choices=PARTNER_MODES)
    p.add_argument("--train-partners", nargs="*",
                   help="training partners to evaluate with (default: the whole manifest; none: pass no names)")


def run_partner(args: argparse.Namespace, models: Models) -> dict:
    entries = training_partners(args.layout)
    by_name = {e.name: e for e in entries}
    names = [e.name for e in entries] if args.train_partners is None else args.train_partners
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise SystemExit(f"error: {unknown} are not in the training manifest; valid: {', '.join(by_name)}")
    held = [p for p in args.partners if p not in by_name]
    base = planner_from(args, models, partner_mode="unconditional")
    jobs = []
    for partner in held + names:
        for mode in args.modes:
            if mode == "oracle" and partner not in by_name:
                continue                     # a held-out partner has no training id
            variant = Variant(replace(base, partner_mode=mode), hypotheses=tuple(entries) if mode == "infer" else (),
                              oracle_partner=by_name[partner].partner_id if mode == "oracle" else None)
            jobs.append(({"mode": mode, "partner_kind": "training" if partner in by_name else "held_out",
                          "partner_id": by_name[partner].partner_id if partner in by_name else None}, variant, partner))
    return {"planner": asdict(base), "partners": held + names, "held_out_partners": held, "training_partners": names,
            "modes": args.modes, "hypotheses": [{"name": e.name, "partner_id": e.partner_id} for e in entries],
            "cells": run_cells(models, args, jobs, "partner conditioning")}


def markdown_partner(result: dict) -> str:
    return _pivot(result["cells"], "mode", result["modes"], result["partners"], "mode")


def plot_partner(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure(width=max(6.0, 1.2 * len(result["partners"])))
    _grouped_bars(axes[0], result["partners"], result["modes"], result["cells"], "mode")
    axes[0].set_title(f"Partner conditioning (oracle = true id, training partners only; "
                      f"n={result['cells'][0]['episodes']} per bar)", fontsize=8)
    save_figure(plt, fig, png, result)


# -- search rule, with the learned and a perfect world model ----------------------------------

def add_search_rule(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=8, partners=("bc_train",))
    add_planner(p)
    p.add_argument("--rules", nargs="+", default=list(SEARCH_RULES), choices=list(SEARCH_RULES))
    p.add_argument("--world-models", nargs="+", default=list(WORLD_MODELS), choices=WORLD_MODELS,
                   help="engine = the true rules with a copy of the partner (training partners only)")
    p.add_argument("--no-proposer-alone", action="store_true", help="leave out the no-search reference row")
    p.add_argument("--leave-partner-out", action="store_true",
                   help="partner inference without the evaluation partner among its hypotheses (it meets a "
                        "training partner as it would a stranger)")


def run_search_rule(args: argparse.Namespace, models: Models) -> dict:
    if "engine" in args.world_models:          # before any cell plays, not an hour in
        for partner in args.partners:
            try:
                check_engine_partner(partner)
            except ValueError as e:
                raise SystemExit(f"error: {e}; pass --world-models learned to evaluate with it") from None
    base = planner_from(args, models)
    hyps = hypotheses_for(args.layout, base)
    rows, jobs = [], []
    for wm in args.world_models:
        for name in args.rules:
            rule = SEARCH_RULES[name]
            row = f"{wm} / {name}"
            rows.append(row)
            cfg = replace(base, aggregate=rule.aggregate, warm_start=rule.warm_start, score_grounded=rule.grounded,
                          grounded_steps=rule.grounded_steps, frame_tiebreak=rule.frame_tiebreak,
                          discount=rule.discount, pickup_shaping=rule.pickup_shaping,
                          value_steps=rule.value_steps, vote_tiebreak=rule.vote_tiebreak)
            jobs += [({"variant": row, "world_model": wm, "rule": name},
                      Variant(cfg, hypotheses=hypotheses_without(hyps, p) if args.leave_partner_out else hyps,
                              world_model=wm, engine_partner=p if wm == "engine" else None), p)
                     for p in args.partners]
    if not args.no_proposer_alone:
        rows.append(PROPOSER_ALONE)
        jobs += [({"variant": PROPOSER_ALONE, "world_model": None, "rule": None},
                  Variant(base, proposer="proposer_only"), p) for p in args.partners]
    return {"planner": asdict(base), "partners": args.partners, "rules": args.rules,
            "world_models": args.world_models, "variants": rows, "leave_partner_out": args.leave_partner_out,
            "cells": run_cells(models, args, jobs, "search rule")}


def markdown_search_rule(result: dict) -> str:
    return _pivot(result["cells"], "variant", result["variants"], result["partners"], "world model / rule")


def plot_search_rule(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure(width=max(6.0, 1.5 * len(result["partners"]) + 3))
    _grouped_bars(axes[0], result["partners"], result["variants"], result["cells"], "variant")
    axes[0].set_title(f"Search rule with the learned and a perfect (engine) world model "
                      f"(n={result['cells'][0]['episodes']} per bar)", fontsize=8)
    save_figure(plt, fig, png, result)
