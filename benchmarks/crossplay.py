"""Cross-play matrix of the shipped policies (population, baselines, human proxy).

    python -m benchmarks.crossplay --layout counter_circuit [--episodes 20] [--policies a b c]
                                   [--json PATH] [--png PATH] [--rerun a b]

Cell (i, j) is the team reward of policy i with policy j over ``--episodes`` 400-step episodes
in each seating (i as player_0, then as player_1), reported as mean ± std over both seatings
together; the matrix is symmetric by construction. The human proxy's column is the zero-shot
score with the held-out human stand-in. Seeds are fixed and printed.

A pair's games depend only on the two policies, which of them sits first (the earlier in the
list) and the seed, so ``--rerun`` replays only the pairs that involve the named policies (those
retrained) or policies missing from the ``--json`` file, and copies every other cell from it: the
result is the full run's, in a fraction of its time.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from baselines import registry
from baselines.evaluate import play_pair
from dizco_envs.atomic_file import atomic_write_json

RESULTS = Path(__file__).resolve().parent / "results"


def reusable_cells(old: dict, layout: str, names: list[str], episodes: int, seed: int,
                   rerun: list[str]) -> dict[tuple[str, str], tuple[float, float]]:
    """Cells of an earlier result that a run of ``names`` would reproduce: (a, b) -> (mean, std),
    for a before b in both lists and neither of them in ``rerun``."""
    got = (old.get("layout"), old.get("episodes_per_seating"), old.get("seed"))
    if got != (layout, episodes, seed):
        raise ValueError(f"the earlier cross-play is of (layout, episodes, seed) = {got}, not "
                         f"{(layout, episodes, seed)}; its cells cannot be reused")
    unknown = sorted(set(rerun) - set(names))
    if unknown:
        raise ValueError(f"--rerun {', '.join(unknown)}: not among the policies of this run")
    kept = [n for n in names if n in old["policies"] and n not in rerun]
    at = {n: old["policies"].index(n) for n in kept}
    if sorted(kept, key=at.get) != kept:
        raise ValueError("the earlier cross-play lists its policies in another order; seats would differ")
    return {(a, b): (old["mean"][at[a]][at[b]], old["std"][at[a]][at[b]])
            for i, a in enumerate(kept) for b in kept[i:]}


def crossplay(layout: str, names: list[str], episodes: int, seed: int,
              reuse: dict[tuple[str, str], tuple[float, float]] | None = None) -> dict:
    """The matrix over ``names``; ``reuse`` holds cells already played (``reusable_cells``)."""
    n, reuse = len(names), reuse or {}
    mean, std = np.zeros((n, n)), np.zeros((n, n))
    pairs = [(i, j) for i in range(n) for j in range(i, n)]
    todo = []
    for i, j in pairs:
        if (names[i], names[j]) in reuse:
            cell_mean, cell_std = reuse[names[i], names[j]]
            mean[i, j] = mean[j, i] = cell_mean
            std[i, j] = std[j, i] = cell_std
        else:
            todo.append((i, j))
    for i, j in tqdm(todo, desc=f"cross-play {layout}", unit="pair"):
        # Two instances even for self-pairs: stateful policies keep memory per seat.
        a0, b1 = registry.load(names[i], layout, seed=seed), registry.load(names[j], layout, seed=seed + 1)
        first = play_pair(layout, a0, b1, episodes, seed=seed)
        b0, a1 = registry.load(names[j], layout, seed=seed + 2), registry.load(names[i], layout, seed=seed + 3)
        second = play_pair(layout, b0, a1, episodes, seed=seed + 1)
        returns = np.array(first.returns + second.returns)
        mean[i, j] = mean[j, i] = returns.mean()
        std[i, j] = std[j, i] = returns.std()
    return {"layout": layout, "policies": names, "episodes_per_seating": episodes, "seed": seed,
            "mean": mean.round(2).tolist(), "std": std.round(2).tolist()}


def plot(result: dict, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names, mean = result["policies"], np.array(result["mean"])
    fig, ax = plt.subplots(figsize=(0.6 * len(names) + 3, 0.6 * len(names) + 2))
    im = ax.imshow(mean, cmap="viridis")
    ax.set_xticks(range(len(names)), names, rotation=70, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f"{mean[i, j]:.0f}", ha="center", va="center", fontsize=6,
                    color="white" if mean[i, j] < mean.max() * 0.6 else "black")
    fig.colorbar(im, ax=ax, label="team reward (400 steps)")
    ax.set_title(f"Cross-play, {result['layout']} ({result['episodes_per_seating']} episodes per seating)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def markdown(result: dict) -> str:
    names = result["policies"]
    proxy = names.index("human_proxy") if "human_proxy" in names else None
    lines = ["| policy | self-play | with human_proxy |", "|---|---|---|"]
    for i, name in enumerate(names):
        sp = f"{result['mean'][i][i]:.1f} ± {result['std'][i][i]:.1f}"
        hp = "" if proxy is None else f"{result['mean'][i][proxy]:.1f} ± {result['std'][i][proxy]:.1f}"
        lines.append(f"| {name} | {sp} | {hp} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per seating and pair")
    parser.add_argument("--policies", nargs="+", help="names to include (default: every shipped final policy)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--png", type=Path)
    parser.add_argument("--rerun", nargs="+", metavar="NAME",
                        help="replay only the pairs of these policies (and of policies new to --json); "
                             "copy the other cells from --json")
    args = parser.parse_args(argv)
    import torch
    torch.set_num_threads(1)
    names = args.policies or [n for n in registry.available(args.layout) if not n.endswith(("_init", "_mid"))]
    reuse = None
    if args.rerun:
        if not (args.json and args.json.exists()):
            parser.error("--rerun needs an existing --json file to copy the other cells from")
        try:
            reuse = reusable_cells(json.loads(args.json.read_text()), args.layout, names, args.episodes,
                                   args.seed, args.rerun)
        except ValueError as err:
            parser.error(str(err))
    result = crossplay(args.layout, names, args.episodes, args.seed, reuse)
    print(f"seed {args.seed}; {args.episodes} episodes per seating per pair, 400 steps each")
    print(markdown(result))
    png = args.png or RESULTS / f"crossplay_{args.layout}.png"
    plot(result, png)
    print(f"plot: {png}")
    if args.json:
        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
