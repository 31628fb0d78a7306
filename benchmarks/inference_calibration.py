"""How well online partner inference predicts a partner it has never seen, by posterior temperature.

    python -m benchmarks.inference_calibration --layout counter_circuit [--partner bc_train]
        [--ego scripted_counter_passer] [--episodes 4] [--temperatures 1 2 4 ...] [--json PATH] [--png PATH]

Why: DiZCo conditions its world model on the training partners that best explain the real
partner's last K steps (``PartnerInference``). Its posterior sums K log-likelihoods, so at
temperature 1 it is nearly one-hot: it bets everything on one training partner, although a
stranger (the human proxy, a person) is none of them. A tempered posterior (log-likelihoods
divided by T, a "power posterior") hedges over the partners that explain it about as well.
Which T? The one whose posterior predictive best forecasts the stranger's NEXT action - a
question about prediction, answered without playing DiZCo and without the held-out partners.

The stranger is a training partner (default ``bc_train``, the one made from human play) left
out of the hypotheses, as ``--leave-partner-out`` does on the search ablation. ``--ego`` plays
with it (default: the layout's data expert, which DiZCo imitates) for ``--episodes`` games in
each seat. At every step with evidence, the forecast of the partner's action is the one the
planner would use: the top-k partners of the tempered posterior over the last K steps (``mix``),
their action distributions weighted by the posterior. Reported per T: the mean log predictive
probability of the partner's action (the set of actions that explain the transition; higher is
better), the share of steps whose most probable action is in that set, and the posterior's mean
largest weight (1: one partner); and, for comparison, how often the partner repeats the action
it last took (the look-ahead's guess, ``RuntimeConfig.lookahead``). Every T is scored on the
same games (the partners' action distributions do not depend on T), so the comparison is paired.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
from tqdm import tqdm

from baselines.config_cli import module_command
from baselines import registry
from dizco_agent.planning.partner_inference import InferenceConfig, PartnerInference
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.overcooked.constants import DEFAULT_HORIZON
from dizco_envs.overcooked.layouts import available_layouts
from dizco_envs.overcooked.observations import encode
from dizco_envs.overcooked.vector import OvercookedVectorEnv

# The scripted expert whose games DiZCo's data are (its world model and proposer imitate it).
DATA_EXPERT = MappingProxyType({"counter_circuit": "scripted_counter_passer", "multi_strategy": "scripted_onion_first"})
TEMPERATURES = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)


def record_game(layout: str, ego, partner, inference: PartnerInference, ego_seat: int, seed: int,
                horizon: int = DEFAULT_HORIZON) -> tuple[np.ndarray, list[np.ndarray]]:
    """One game of ``ego`` (in ``ego_seat``) with ``partner``, the inference fed every step as the
    agent feeds it. Returns each scored step's (P, 6) hypothesis action distributions and the
    partner actions that explain that step's transition (non-empty)."""
    vec = OvercookedVectorEnv(1, layout=layout, horizon=horizon, encode_obs=False)
    vec.reset(seed=seed)
    for k, policy in enumerate((ego, partner)):
        if hasattr(policy, "seed"):
            policy.seed(seed + k)
        policy.reset()
    inference.reset()
    seats = (ego, partner) if ego_seat == 0 else (partner, ego)
    probs, observed = [], []
    for _ in range(horizon):
        state = vec.state.copy()
        actions = np.empty((1, 2), np.int64)
        for seat, policy in enumerate(seats):
            actions[:, seat] = policy.act_batch(encode(vec.layout, vec.state, policy.obs_type, horizon)[:, seat])
        vec.step(actions)
        seen, p = inference.update_transition(state, vec.state, ego_seat, int(actions[0, ego_seat]))
        if seen.size:
            probs.append(p)
            observed.append(seen)
    return np.stack(probs), observed


def score_temperatures(probs: np.ndarray, observed: list[np.ndarray], temperatures, window: int,
                       top_k: int) -> list[dict]:
    """Forecast step t from steps t-window..t-1 (as ``PartnerInference.mix`` does) for every T;
    ``probs`` (S, P, 6), ``observed`` S action sets. Steps with no evidence yet are skipped."""
    lik = np.array([p[:, a].sum(axis=1) for p, a in zip(probs, observed)])    # (S, P)
    loglik = np.log(lik)
    rows = []
    for temp in temperatures:
        logp, hits, peak = [], [], []
        for t in range(1, len(probs)):
            z = loglik[max(0, t - window): t].sum(axis=0) / temp
            post = np.exp(z - z.max())
            post /= post.sum()
            top = np.argsort(-post, kind="stable")[: min(top_k, len(post))]
            w = post[top] / post[top].sum()
            forecast = w @ probs[t][top]                                       # (6,)
            logp.append(np.log(forecast[observed[t]].sum()))
            hits.append(int(np.argmax(forecast)) in set(observed[t].tolist()))
            peak.append(w.max())
        rows.append({"temperature": float(temp), "log_predictive": float(np.mean(logp)),
                     "top1_accuracy": float(np.mean(hits)), "mean_top_weight": float(np.mean(peak)),
                     "steps": len(logp)})
    return rows


def calibrate(layout: str, partner: str, ego: str, episodes: int, seed: int, temperatures,
              cfg: InferenceConfig = InferenceConfig(), horizon: int = DEFAULT_HORIZON,
              progress: bool = True) -> dict:
    held = [name for name in (partner, ego) if name in registry.HELD_OUT]
    if held:
        raise ValueError(f"calibration plays training partners only; {held[0]!r} is held out")
    population = registry.training_population(layout)
    hypotheses = [e for e in population if e.name != partner]
    if len(hypotheses) == len(population):
        raise ValueError(f"{partner!r} is not a training partner of {layout}: nothing is left out")
    # The partners' observations and the transitions' recovery use the games' own horizon.
    inference = PartnerInference(layout, partners=hypotheses, cfg=replace(cfg, horizon=horizon))
    ego_policy = registry.load(ego, layout=layout, seed=seed)
    partner_policy = registry.load(partner, layout=layout, seed=seed + 1)
    games = [(seat, seed + 1000 * seat + e) for seat in (0, 1) for e in range(episodes)]
    probs, observed = [], []
    for seat, game_seed in tqdm(games, desc=f"{layout} games", disable=not progress):
        p, o = record_game(layout, ego_policy, partner_policy, inference, seat, game_seed, horizon)
        probs.append(p)
        observed.append(o)
    per_game = [score_temperatures(p, o, temperatures, cfg.window, cfg.top_k) for p, o in zip(probs, observed)]
    rows = []
    for k, temp in enumerate(temperatures):
        logp = np.array([g[k]["log_predictive"] for g in per_game])
        rows.append({"temperature": float(temp), "log_predictive": float(logp.mean()),
                     "log_predictive_se": float(logp.std(ddof=1) / np.sqrt(len(logp))) if len(logp) > 1 else 0.0,
                     "top1_accuracy": float(np.mean([g[k]["top1_accuracy"] for g in per_game])),
                     "mean_top_weight": float(np.mean([g[k]["mean_top_weight"] for g in per_game]))})
    # The look-ahead's forecast (``DizcoPolicy._predict``): the partner repeats the action it was
    # last seen to take (the first of a set that explains the step), for comparison.
    repeat = [int(o[t - 1][0]) in set(o[t].tolist()) for o in observed for t in range(1, len(o))]
    base = np.array([g[0]["log_predictive"] for g in per_game])
    for k, row in enumerate(rows):   # paired with the first temperature, game by game
        diff = np.array([g[k]["log_predictive"] for g in per_game]) - base
        row["paired_vs_first"] = float(diff.mean())
        row["paired_vs_first_se"] = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else 0.0
    best = max(rows, key=lambda r: r["log_predictive"])
    return {"layout": layout, "partner": partner, "ego": ego, "episodes_per_seat": episodes, "seed": seed,
            "window": cfg.window, "top_k": cfg.top_k, "epsilon": cfg.epsilon, "hypotheses": len(hypotheses),
            "rows": rows, "best_temperature": best["temperature"],
            "repeat_last_accuracy": float(np.mean(repeat))}


def plot(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    temps = [r["temperature"] for r in result["rows"]]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    axes[0].errorbar(temps, [r["log_predictive"] for r in result["rows"]],
                     yerr=[r["log_predictive_se"] for r in result["rows"]], marker="o", capsize=3)
    axes[0].set_ylabel("mean log p(partner's next action)")
    axes[1].plot(temps, [r["mean_top_weight"] for r in result["rows"]], marker="o")
    axes[1].set_ylabel("posterior's largest weight (top-k)")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xlabel("posterior temperature T")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{result['layout']}: forecasting {result['partner']} left out of the hypotheses")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit", choices=available_layouts())
    parser.add_argument("--partner", default="bc_train", help="the training partner left out (the stranger)")
    parser.add_argument("--ego", help="who plays with it (default: the layout's data expert)")
    parser.add_argument("--episodes", type=int, default=4, help="games per seat")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--temperatures", type=float, nargs="+", default=list(TEMPERATURES))
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if any(t <= 0 for t in args.temperatures):
        parser.error("--temperatures must be positive")
    ego = args.ego or DATA_EXPERT.get(args.layout)
    if ego is None:
        parser.error(f"no data expert known for {args.layout}; pass --ego")
    try:
        result = calibrate(args.layout, args.partner, ego, args.episodes, args.seed, args.temperatures,
                           progress=not args.no_progress)
    except ValueError as e:
        parser.error(str(e))
    result["command"] = module_command("benchmarks.inference_calibration", argv)
    for r in result["rows"]:
        print(f"T = {r['temperature']:6.1f}  log p = {r['log_predictive']:.4f} ± {r['log_predictive_se']:.4f}"
              f"  (paired vs T = {result['rows'][0]['temperature']:g}: {r['paired_vs_first']:+.4f} ± "
              f"{r['paired_vs_first_se']:.4f})  top-1 {r['top1_accuracy']:.3f}  top weight {r['mean_top_weight']:.3f}")
    print(f"best temperature: {result['best_temperature']:g}; the partner repeating its last action: "
          f"top-1 {result['repeat_last_accuracy']:.3f}")
    if args.png:
        plot(result, args.png)
        result["png"] = str(args.png)
    if args.json:
        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
