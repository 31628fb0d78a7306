"""Real time: the asynchronous agent on a fixed wall-clock tick vs the synchronous agent.

Why: the paper's claim (section 4.2) is that the action queue hides the planner's latency at
the game's tick rate. Measured here, not asserted: a single kitchen is stepped by a loop that
ticks every 1 / ``--fps`` seconds (6.7 steps/s by default, the live game's rate). Each tick
the agent's ``act`` returns at once (``RuntimeConfig(synchronous=False)``: the queued action,
or STAY on an underrun while a plan is still in flight) and the partner acts as in any game.
The synchronous agent plays the same episodes with ticks that wait for its plans (no fixed
rate: the offline evaluation setting), so the score difference is the price of real time.

Per mode and partner: team reward, underruns per episode (ticks the queue was empty) and
their rate, stale planned steps dropped (ticks that passed while a plan ran), plans per
episode, planner latency (median / p95 over all plans), late ticks (the loop itself overran
its period, e.g. the partner's network and the planner thread competing for the CPU) and
the achieved steps/s. Both seats, ``--episodes`` each, seeds fixed.

``--simulated-latency K`` plays the asynchronous modes on a virtual clock instead
(``RuntimeConfig.simulated_latency``): every plan lands exactly K ticks after it started and the
loop waits for it, so the games are reproducible from their seeds, independent of the machine's
load, and can run beside other jobs (K = 2 is how late a plan lands in real time here).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from baselines import registry
from dizco_agent.config import PlannerConfig
from dizco_agent.runtime_config import RuntimeConfig
from dizco_envs.overcooked.observations import encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv

from .ablation_common import (Models, Variant, add_common, add_planner, build_agent, hypotheses_for, new_figure,
                              planner_from, save_figure, summarize)

# async_lookahead: asynchronous, each plan made from where the queued actions take the ego while
# it plans (RuntimeConfig.lookahead); async: the paper's runtime, which drops the stale steps.
MODES = ("async", "async_lookahead", "sync")


def add_realtime(p: argparse.ArgumentParser) -> None:
    add_common(p, episodes=3, partners=("human_proxy",))
    add_planner(p)
    p.add_argument("--fps", type=float, default=6.7, help="tick rate of the asynchronous agent's game loop")
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    p.add_argument("--replan-threshold", type=int, default=RuntimeConfig().replan_threshold)
    p.add_argument("--async-sampler-steps", type=int, default=RuntimeConfig().async_sampler_steps,
                   help="sampler steps of the asynchronous modes' planner (default: the runtime's; "
                        "the synchronous mode keeps --sampler-steps)")
    p.add_argument("--async-world-sampler-steps", type=_none_or(int), default=RuntimeConfig().async_world_sampler_steps,
                   help="world-model sampler steps of the asynchronous modes' planner (default: the runtime's; "
                        "'none': the planner's, --world-sampler-steps)")
    p.add_argument("--async-proposer-guidance", type=_none_or(float), default=RuntimeConfig().async_proposer_guidance,
                   help="the asynchronous modes' CFG weight on the reward-to-go (default: the runtime's; "
                        "'none': the planner's, --proposer-guidance)")
    p.add_argument("--simulated-latency", type=int, default=None, metavar="K",
                   help="play the asynchronous modes on a virtual clock: each plan lands exactly K ticks "
                        "after it started (reproducible; no wall clock)")


def _none_or(kind: type) -> Callable[[str], Any]:
    """An argparse type: ``kind``, or None for 'none' (a runtime field left to the planner)."""
    def parse(text: str) -> Any:
        return None if text.lower() == "none" else kind(text)
    parse.__name__ = kind.__name__   # argparse names the type in its error message
    return parse


def play_episode(agent, partner, layout: str, steps: int, seed: int, agent_seat: int, period: float | None) -> dict:
    """One episode in a tick loop; ``period`` None: no clock (each tick takes what it takes)."""
    vec = OvercookedVectorEnv(1, layout=layout, horizon=steps, encode_obs=False)
    vec.reset(seed=seed)
    agent.reset()
    partner.reset()
    players = (agent, partner) if agent_seat == 0 else (partner, agent)
    total, late, tick_ms = 0.0, 0, []
    start = deadline = time.perf_counter()
    for _ in range(steps):
        t0 = time.perf_counter()
        views: dict = {}
        actions = np.empty((1, 2), np.int64)
        for seat, policy in enumerate(players):
            if policy.obs_type not in views:
                views[policy.obs_type] = encode(vec.layout, vec.state, policy.obs_type, steps)
            actions[:, seat] = policy.act_batch(views[policy.obs_type][:, seat])
        _, reward, *_ = vec.step(actions)
        total += float(reward[0])
        tick_ms.append((time.perf_counter() - t0) * 1000)
        if period:
            deadline += period
            wait = deadline - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            else:                                  # overran: count it, do not try to catch up
                late += 1
                deadline = time.perf_counter()
    wall = time.perf_counter() - start
    agent.runtime.wait()                           # a plan still in flight lands in the stats
    s = agent.runtime.stats
    return {"return": total, "underruns": s.underruns, "ticks": s.ticks, "stale_dropped": s.stale_dropped,
            "plans": s.plans, "planner_errors": s.planner_errors, "latencies_ms": list(s.latencies_ms),
            "late_ticks": late, "steps_per_s": steps / wall, "tick_ms": tick_ms}


def run_mode(models: Models, args: argparse.Namespace, planner: PlannerConfig, mode: str, partner_name: str) -> dict:
    variant = Variant(planner, hypotheses=hypotheses_for(args.layout, planner))
    runtime = RuntimeConfig(synchronous=mode == "sync", replan_threshold=args.replan_threshold,
                            lookahead=mode == "async_lookahead", async_sampler_steps=args.async_sampler_steps,
                            async_world_sampler_steps=args.async_world_sampler_steps,
                            async_proposer_guidance=args.async_proposer_guidance,
                            simulated_latency=None if mode == "sync" else args.simulated_latency)
    virtual = runtime.simulated_latency is not None
    period = None if mode == "sync" or virtual else 1.0 / args.fps
    episodes: list[list[dict]] = [[], []]
    for seat in (0, 1):
        agent = build_agent(models, args.layout, variant, args.steps, args.seed + 2 * seat,
                            agent=f"player_{seat}", runtime=runtime)
        partner = registry.load(partner_name, layout=args.layout, agent=f"player_{1 - seat}",
                                seed=args.seed + 2 * seat + 1)
        for e in range(args.episodes):
            if hasattr(partner, "seed"):
                partner.seed(args.seed + 2 * seat + 1 + 100 * e)
            episodes[seat].append(play_episode(agent, partner, args.layout, args.steps, args.seed + 100 * e + seat,
                                               seat, period))
        agent.close()
    flat = episodes[0] + episodes[1]
    lat = np.concatenate([np.asarray(e["latencies_ms"], float) for e in flat] + [np.zeros(0)])
    ticks = np.concatenate([np.asarray(e["tick_ms"], float) for e in flat])
    def per(key):
        return summarize([e[key] for e in flat])
    return {"mode": mode, "partner": partner_name, "fps": None if mode == "sync" or virtual else args.fps,
            "runtime": asdict(runtime), **summarize([e["return"] for e in flat]),
            "returns": [e["return"] for e in flat],
            "as_player_0": summarize([e["return"] for e in episodes[0]]),
            "as_player_1": summarize([e["return"] for e in episodes[1]]),
            "underruns": per("underruns"), "underrun_rate": float(sum(e["underruns"] for e in flat) /
                                                                  max(1, sum(e["ticks"] for e in flat))),
            "stale_dropped": per("stale_dropped"), "plans": per("plans"), "late_ticks": per("late_ticks"),
            "steps_per_s": per("steps_per_s"), "planner_errors": int(sum(e["planner_errors"] for e in flat)),
            "latency_ms": {"median": float(np.median(lat)) if lat.size else None,
                           "p95": float(np.percentile(lat, 95)) if lat.size else None, "n": int(lat.size)},
            "tick_ms": {"median": float(np.median(ticks)), "p95": float(np.percentile(ticks, 95)),
                        "n": int(ticks.size)},
            "seeds": {"agent": [args.seed, args.seed + 2], "partner": [args.seed + 1, args.seed + 3],
                      "env": "seed + 100 * episode + seat"}}


def run_realtime(args: argparse.Namespace, models: Models) -> dict:
    if args.fps <= 0:
        raise SystemExit("error: --fps must be positive")
    if args.simulated_latency is not None and args.simulated_latency < 1:
        raise SystemExit(f"error: --simulated-latency must be >= 1 ticks, got {args.simulated_latency}")
    planner = planner_from(args, models)   # one config for every row, and the one the JSON records
    rows = [run_mode(models, args, planner, m, p) for p in args.partners for m in args.modes]
    return {"planner": asdict(planner), "fps": args.fps,
            "simulated_latency": args.simulated_latency, "partners": args.partners,
            "modes": args.modes, "rows": rows}


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{x:.0f}"


def markdown_realtime(result: dict) -> str:
    lines = ["| mode | partner | team reward | underruns / episode | underrun rate | stale dropped / episode "
             "| plans / episode | planner ms (median / p95) | late ticks / episode | steps/s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        if r["mode"] == "sync":
            mode = "sync (ticks wait)"
        elif r["runtime"]["simulated_latency"] is not None:
            k = r["runtime"]["simulated_latency"]
            mode = f"{r['mode']} @ virtual clock, plans land {k} tick{'s' if k > 1 else ''} late"
        else:
            mode = f"{r['mode']} @ {r['fps']:g} steps/s"
        lines.append(f"| {mode} | {r['partner']} | {r['mean']:.1f} ± {r['std']:.1f} (n={r['episodes']}) "
                     f"| {r['underruns']['mean']:.1f} ± {r['underruns']['std']:.1f} | {r['underrun_rate']:.3f} "
                     f"| {r['stale_dropped']['mean']:.1f} | {r['plans']['mean']:.1f} "
                     f"| {_ms(r['latency_ms']['median'])} / {_ms(r['latency_ms']['p95'])} "
                     f"| {r['late_ticks']['mean']:.1f} | {r['steps_per_s']['mean']:.1f} |")
    return "\n".join(lines)


def plot_realtime(result: dict, png: Path) -> None:
    plt, fig, axes = new_figure(2, width=4.5)
    rows = result["rows"]
    labels = [f"{r['mode']}\n{r['partner']}" for r in rows]
    x = np.arange(len(rows))
    axes[0].bar(x, [r["mean"] for r in rows], yerr=[r["std"] for r in rows], capsize=3)
    axes[0].set_ylabel("team reward (mean ± std)")
    axes[0].set_title(f"score (n={rows[0]['episodes']} per bar)", fontsize=9)
    axes[1].bar(x, [r["underrun_rate"] for r in rows], color="tab:red")
    for xi, r in zip(x, rows):
        axes[1].text(xi, r["underrun_rate"], f"p95 {_ms(r['latency_ms']['p95'])} ms", ha="center", va="bottom",
                     fontsize=7)
    axes[1].set_ylabel("underrun rate (empty-queue ticks / ticks)")
    clock = (f"plans land {result['simulated_latency']} tick(s) late (virtual clock)"
             if result.get("simulated_latency") else f"at {result['fps']:g} steps/s")
    axes[1].set_title(f"async ticks {clock}; sync ticks wait", fontsize=9)
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7)
    save_figure(plt, fig, png, result)
