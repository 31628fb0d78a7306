"""Every change to the DiZCo agent that was measured with ``bc_train``, as paired differences, from the stored JSON.

    python -m benchmarks.tried_changes [--json PATH] [--png PATH] [--markdown]

The agent's defaults were each chosen by a rule fixed before its run, judged with the training
partner ``bc_train`` on the default's own seeds (``docs/agent_results.md`` has the rules and the
commands). This reads those runs back from ``benchmarks/results/`` and recomputes, for each
comparison of ``RECORD``, the paired difference candidate - baseline, episode by episode
(``benchmarks.paired_difference``), so the summary in the README is derived from the per-episode
returns, not typed in. The PNG is a forest plot: one row per comparison, a point and its +-1 and
+-2 standard-error bars per layout; green rows became the default, grey ones did not, blue ones
are checks (nothing was chosen from them).

Glossary: a *stem* names a result without its layout: ``ablation_search_rule_pg1`` stands for
``ablation_search_rule_pg1_{layout}.json``. A *variant* names the cell inside a file ("learned /
grounded" in the search-rule ablation, the runtime mode "async_lookahead" in the real-time one).
A stem may be missing for one layout (a change run on one layout only): that layout then has no
cell for the comparison. Several stems per side pool several seed blocks.
"""
from __future__ import annotations

import argparse
import enum
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from dizco_envs.atomic_file import atomic_write_json

from .paired_difference import load_cells, pair, paired_stats

RESULTS = Path(__file__).resolve().parent / "results"
LAYOUTS = ("counter_circuit", "multi_strategy")
PARTNER = "bc_train"
SEARCH = "learned / grounded"          # the search-rule ablation's cell for the shipped rule
REALTIME = "async_lookahead"           # the real-time ablation's cell for the agent a person plays with


class Outcome(enum.Enum):
    SHIPPED = "became the default"
    DROPPED = "not shipped"
    CHECK = "check (nothing chosen from it)"


@dataclass(frozen=True)
class Comparison:
    """One candidate against the default it was judged against, from stored ablation JSONs."""

    label: str
    baseline: tuple[str, ...]
    candidate: tuple[str, ...]
    outcome: Outcome = Outcome.DROPPED
    baseline_variant: str = SEARCH
    candidate_variant: str = SEARCH
    # True where a candidate's seed blocks were run on only some layouts (the perfect world model's
    # seeds 1000.. on Counter Circuit only); otherwise a layout with some blocks missing is an error.
    partial: bool = False


def _sr(*names: str) -> tuple[str, ...]:
    return tuple(f"ablation_search_rule_{n}" for n in names)


def _rt(*names: str) -> tuple[str, ...]:
    return tuple("ablation_realtime_bc_train" + (f"_{n}" if n else "") for n in names)


def _realtime(label: str, baseline: tuple[str, ...], candidate: tuple[str, ...],
              outcome: Outcome = Outcome.DROPPED) -> Comparison:
    """A comparison of real-time ablation runs (stems from ``_rt``; their cells are the asynchronous agent's)."""
    return Comparison(f"real time: {label}", baseline, candidate, outcome, REALTIME, REALTIME)


# In the order the defaults changed. Each baseline is the default of its day: a plan every 2 steps
# with grounded scoring (``grounded``), then every step (``replan1``), then with the joined
# conditions (``joint``, the shipped default; ``joint_s1000`` is it on seeds 1000..).
_OLD, _REPLAN1, _JOINT = _sr("grounded"), _sr("replan1"), _sr("joint")


def _both_seed_sets(label: str, stem: str, note: str = "") -> Comparison:
    """A candidate run on the default's two seed sets (``stem`` on seeds 0.., ``stem_s1000`` on 1000..)."""
    return Comparison(f"{label} (seeds 0.. and 1000..{'; ' + note if note else ''})", _JOINT + _sr("joint_s1000"),
                      _sr(stem, f"{stem}_s1000"))


# The real-time default of its day: a plan every 2 ticks (``_RT``, seeds 0..), then a plan every tick
# (``_RT_EVERY_TICK``, the shipped one, on the virtual clock's seeds 2000.. and 3000..).
_RT, _RT_EVERY_TICK = _rt(""), _rt("virtual1_replan16_seed2000", "virtual1_replan16_seed3000")
RECORD: tuple[Comparison, ...] = (
    Comparison("grounded scoring (against scoring the imagined frames)", _OLD, _OLD, Outcome.SHIPPED,
               baseline_variant="learned / paper"),
    Comparison("a plan every step (against every 2)", _OLD, _REPLAN1, Outcome.SHIPPED),
    Comparison("plan and partner conditions joined (against eq. 3)", _REPLAN1, _JOINT, Outcome.SHIPPED),
    _realtime("one world-model step, no reward-to-go CFG (seeds 1000..)", _rt("shipped_seed1000"),
              _rt("fast_seed1000"), Outcome.SHIPPED),
    _realtime("re-plan as soon as a plan lands (threshold 16), on the virtual clock at one tick "
              "(seeds 2000.. and 3000..)", _rt("virtual1_shipped_seed2000", "virtual1_shipped_seed3000"),
              _RT_EVERY_TICK, Outcome.SHIPPED),
    # Dropped, judged against the default of their day.
    Comparison("rank by the mean over J (plan every 2)", _OLD, _sr("grounded_mean"),
               candidate_variant="learned / grounded_mean"),
    Comparison("the same, with a warm start (plan every 2)", _OLD, _sr("grounded_mean"),
               candidate_variant="learned / grounded_mean_warm"),
    Comparison("ground 8 steps, the rest on the frames (plan every 2)", _OLD, _sr("grounded_steps"),
               candidate_variant="learned / grounded_8"),
    Comparison("ground 16 steps, the rest on the frames (plan every 2)", _OLD, _sr("grounded_steps"),
               candidate_variant="learned / grounded_16"),
    Comparison("grounded ties broken by the imagined frames", _REPLAN1, _sr("tiebreak"),
               candidate_variant="learned / grounded_tiebreak"),
    Comparison("a discount of 0.9 per step", _REPLAN1, _sr("discount"),
               candidate_variant="learned / grounded_discount"),
    Comparison("R also pays useful pick-ups", _REPLAN1, _sr("pickups"), candidate_variant="learned / grounded_pickups"),
    Comparison("8 grounded steps, then a learned state value", _REPLAN1, _sr("value"),
               candidate_variant="learned / grounded_value"),
    Comparison("4 grounded steps, then a learned state value", _REPLAN1, _sr("value4"),
               candidate_variant="learned / grounded_value4"),
    Comparison("more candidates (I = 10, J = 1)", _REPLAN1, _sr("i10_j1")),
    Comparison("world-model guidance 2 instead of 1", _REPLAN1, _sr("wg2")),
    Comparison("grounded ties broken by the candidates' vote", _REPLAN1, _sr("vote"),
               candidate_variant="learned / grounded_vote"),
    Comparison("one imagined future per candidate (J = 1)", _JOINT, _sr("j1")),
    Comparison("a two-step proposer sampler", _JOINT, _sr("steps2")),
    Comparison("a one-step world model", _JOINT, _sr("wm1")),
    Comparison("reward-to-go guidance 1 instead of 1.5 (no CFG)", _JOINT, _sr("pg1")),
    Comparison("reward-to-go guidance 2.5", _JOINT, _sr("pg25")),
    Comparison("8 proposer sampler steps instead of 4", _JOINT, _sr("steps8")),
    Comparison("a reward-to-go of 100 instead of 80", _JOINT, _sr("rtg100")),
    Comparison("a reward-to-go that shrinks with the time left", _JOINT, _sr("rtgscaled")),
    Comparison("a ladder of reward-to-go targets over the candidates", _JOINT, _sr("rtgladder")),
    Comparison("common random numbers across the world-model simulations", _JOINT, _sr("crn")),
    Comparison("the proposer's DAgger fine-tune: 20000 steps instead of 8000", _JOINT, _sr("proposer20k")),
    Comparison("the proposer's DAgger fine-tune: 4000 steps", _JOINT, _sr("proposer4k")),
    Comparison("the paper's offline search budget (I = 10, J = 5)", _JOINT, _sr("i10_j5")),
    _both_seed_sets("proposer noise carried into the next search", "shifted"),
    _both_seed_sets("proposer temperature 0.5", "t05", "futility stop after Counter Circuit"),
    _both_seed_sets("proposer temperature 1.5", "t15"),
    _both_seed_sets("lock breaker, K = 6, facing counted", "u6", "broke no lock"),
    _both_seed_sets("lock breaker, K = 6, cell and hands still", "u6c"),
    _both_seed_sets("lock breaker, K = 6, then aside up to 4 ticks", "u6h4"),
    _both_seed_sets("the proposer's DAgger labels from a learner re-planning every step", "dp1"),
    _realtime("re-plan as soon as a plan lands (threshold 16; wall clock, seeds 1000..; its first rule)",
              _rt("shipped_rerun_seed1000"), _rt("replan16_seed1000")),
    _realtime("two world-model sampler steps, virtual clock (seeds 2000.. and 3000..)", _RT_EVERY_TICK,
              _rt("virtual1_world2_seed2000", "virtual1_world2_seed3000")),
    _realtime("one candidate and one simulation, the proposer's draw alone (virtual clock; a check)",
              _RT_EVERY_TICK, _rt("virtual1_i1_j1_seed2000", "virtual1_i1_j1_seed3000"), Outcome.CHECK),
    _realtime("J = 1", _RT, _rt("j1")),
    _realtime("a two-step proposer sampler", _RT, _rt("steps2")),
    _realtime("two torch threads instead of one", _RT, _rt("threads2")),
    # What the bc_train cells are worth to inference (a check), and what a stranger's inference is judged against.
    Comparison("inference with bc_train left out of its hypotheses", _JOINT, _sr("loo"), Outcome.CHECK),
    Comparison("unconditional, against inference with bc_train left out", _sr("loo"), _sr("uncond")),
    Comparison("tempered posterior T = 16, bc_train left out (against T = 1)", _sr("loo"), _sr("loo_t16")),
    Comparison("a perfect world model (the true rules, a copy of the partner)", _REPLAN1 + _sr("default_s1000"),
               _sr("engine_replan1", "engine_s1000_grounded"), Outcome.CHECK, candidate_variant="engine / grounded",
               partial=True),
)


def _files(stems: Sequence[str], layout: str, results: Path) -> list[Path]:
    return [f for f in (results / f"{s}_{layout}.json" for s in stems) if f.exists()]


def missing_stems(record: Sequence[Comparison] = RECORD, results: Path = RESULTS) -> list[str]:
    """Stems that name no file on any layout: a typo or a result that was never kept."""
    stems = {s for c in record for s in c.baseline + c.candidate}
    return sorted(s for s in stems if not any(_files((s,), lay, results) for lay in LAYOUTS))


def measure(comparison: Comparison, layout: str, results: Path = RESULTS) -> dict | None:
    """The paired statistics of ``comparison`` on ``layout``, or None where it was not run there."""
    candidate = _files(comparison.candidate, layout, results)
    if not candidate:
        return None
    if len(candidate) < len(comparison.candidate) and not comparison.partial:
        raise ValueError(f"{comparison.label!r}: {len(candidate)} of its {len(comparison.candidate)} candidate "
                         f"blocks exist on {layout}; a missing block would silently shrink n")
    pairs = pair(load_cells(_files(comparison.baseline, layout, results), PARTNER, comparison.baseline_variant),
                 load_cells(candidate, PARTNER, comparison.candidate_variant))
    return paired_stats(pairs)


def measure_all(record: Sequence[Comparison] = RECORD, results: Path = RESULTS) -> list[dict]:
    missing = missing_stems(record, results)
    if missing:
        raise ValueError(f"no result file under {results.name}/ for: {', '.join(missing)}")
    return [{"label": c.label, "outcome": c.outcome,
             "layouts": {lay: measure(c, lay, results) for lay in LAYOUTS}} for c in record]


def paired_spread(rows: Sequence[dict], min_episodes: int = 16) -> float | None:
    """Median over the record of a paired difference's standard deviation per game (SE x sqrt(n)).

    Why: it says what a comparison of n games can resolve (2 x spread / sqrt(n) at two standard
    errors), so the size of a future run can be fixed from the record instead of guessed. Blocks of
    fewer than ``min_episodes`` games (the real-time rows' 8) are left out: their SE is too rough."""
    sd = [s["difference_se"] * s["episodes"] ** 0.5 for r in rows for s in r["layouts"].values()
          if s is not None and s["episodes"] >= min_episodes]
    return float(np.median(sd)) if sd else None


def markdown(rows: Sequence[dict]) -> str:
    """The README's table: candidate mean (paired difference +- SE, n) per layout."""
    def cell(s: dict | None) -> str:
        if s is None:
            return "(not run)"
        return f"{s['candidate_mean']:.1f} ({s['difference']:+.1f} ± {s['difference_se']:.1f}, n = {s['episodes']})"
    out = ["| change | outcome | Counter Circuit | Multi-Strategy |", "|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['label']} | {r['outcome'].value} | "
                   + " | ".join(cell(r["layouts"][lay]) for lay in LAYOUTS) + " |")
    sd = paired_spread(rows)
    if sd is not None:
        out += ["", *textwrap.wrap(
            f"Over these comparisons a paired difference has a median standard deviation of {sd:.1f} points "
            f"per game, so 16 games per layout resolve about ±{2 * sd / 16 ** 0.5:.0f} points at two standard "
            f"errors, 32 games about ±{2 * sd / 32 ** 0.5:.0f}, and ±5 needs about {round((2 * sd / 5) ** 2)} "
            "games.", width=100)]
    return "\n".join(out)


def plot(rows: Sequence[dict], png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    colour = {Outcome.SHIPPED: "tab:green", Outcome.DROPPED: "0.45", Outcome.CHECK: "tab:blue"}
    fig, axes = plt.subplots(1, len(LAYOUTS), figsize=(13, 0.32 * len(rows) + 1.6), sharey=True, squeeze=False)
    ys = list(range(len(rows)))[::-1]
    for ax, layout in zip(axes[0], LAYOUTS):
        for y, r in zip(ys, rows):
            s = r["layouts"][layout]
            if s is None:
                continue
            d, se, c = s["difference"], s["difference_se"], colour[r["outcome"]]
            ax.plot([d - 2 * se, d + 2 * se], [y, y], color=c, lw=1, alpha=0.5)
            ax.plot([d - se, d + se], [y, y], color=c, lw=3)
            ax.plot([d], [y], "o", color=c, ms=4)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"{layout}: candidate - baseline with {PARTNER}")
        ax.set_xlabel("paired difference in team reward (bars: 1 and 2 SE)")
        ax.grid(axis="x", alpha=0.3)
    axes[0][0].set_yticks(ys)
    axes[0][0].set_yticklabels([r["label"] for r in rows], fontsize=7)
    fig.text(0.01, 0.005, "green: became the default; grey: not shipped; blue: checks. Each row paired against the "
             "default of its day on the same seeds (benchmarks/tried_changes.py).", fontsize=7, color="gray")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.tried_changes", description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, default=RESULTS, help="where the ablation JSONs are")
    p.add_argument("--json", type=Path, default=RESULTS / "tried_changes.json")
    p.add_argument("--png", type=Path, default=RESULTS / "tried_changes.png")
    p.add_argument("--markdown", action="store_true", help="print the README's table instead of the plain one")
    a = p.parse_args(argv)
    try:
        rows = measure_all(RECORD, a.results)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.markdown:
        print(markdown(rows))
    else:
        for r in rows:
            cells = [f"{lay[:2]} {s['difference']:+6.1f} ± {s['difference_se']:4.1f} (n={s['episodes']:2d})"
                     if s else f"{lay[:2]} {'-':>20s}" for lay, s in r["layouts"].items()]
            print(f"{r['label'][:70]:70s} {r['outcome'].name.lower():8s} " + "  ".join(cells))
    atomic_write_json(a.json, {"partner": PARTNER, "paired_sd_per_game": paired_spread(rows),
                               "rows": [{**r, "outcome": r["outcome"].name.lower()} for r in rows]})
    plot(rows, a.png)
    print(f"wrote {a.json.name} and {a.png.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
