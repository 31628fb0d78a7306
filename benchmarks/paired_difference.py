"""Paired difference of two agents over the same episodes: the selection statistic of the ablations.

    python -m benchmarks.paired_difference --baseline A_seed0.json A_seed1000.json \
        --candidate B_seed0.json B_seed1000.json [--partner bc_train] [--json out.json]
        [--variant V | --baseline-variant V1 --candidate-variant V2]

Each file is an ablation JSON (``benchmarks.ablations ...``, one cell per variant and partner,
its per-episode ``returns`` and ``seeds``; in the real-time ablation's, the runtime mode is the
variant). Every candidate cell is paired with the baseline cell of the same partner and layout
that was played on exactly the same seeds and episode count (common random numbers: the same
kitchens, partner draws and agent seeds), episode by episode; several files per side pool several
seed blocks (n = 16 at seed 0 plus n = 32 at seed 1000 gives n = 48), or both layouts. Reported:
each side's mean, the mean paired difference and its standard error (std of the differences over
sqrt(n)). Why paired: over the same episodes most of the variance (the partner's draws, the
kitchen's luck) is shared, so the standard error of the difference is far below that of either
mean. A cell without a baseline on its seeds is an error, never silently compared unpaired.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dizco_envs.atomic_file import atomic_write_json


def load_cells(paths: Sequence[str | Path], partner: str, variant: str | None = None) -> list[dict[str, Any]]:
    """The cells of ``partner`` (and ``variant``, when given) of every file: one per file, with
    ``returns`` and ``seeds``; an error names the file where there is none or more than one."""
    cells = []
    for path in paths:
        try:
            doc = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a readable ablation JSON ({e})") from None
        cells_of = _cells(doc)
        found = [c for c in cells_of if c.get("partner") == partner
                 and (variant is None or c.get("variant") == variant)]
        if len(found) != 1:
            names = sorted({c.get("variant") for c in cells_of if c.get("partner") == partner})
            raise ValueError(f"{path}: {len(found)} cells with partner {partner!r}"
                             + (f" and variant {variant!r}" if variant else "")
                             + (f" (variants: {', '.join(map(str, names))}; pick one with --variant, or per side "
                                "with --baseline-variant / --candidate-variant)" if names else ""))
        cell = found[0]
        if "returns" not in cell or "seeds" not in cell:
            raise ValueError(f"{path}: the {partner!r} cell has no per-episode returns and seeds")
        # The layout goes with the cell: both layouts' runs share their seeds, and pairing a
        # counter circuit episode with a multi-strategy one would compare nothing.
        cells.append({**cell, "layout": doc.get("layout"), "file": str(path)})
    return cells


def _cells(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """A document's cells: ``cells`` of the offline ablations, or the real-time ablation's ``rows``,
    whose runtime mode (async_lookahead, sync, ...) plays the part of the variant."""
    if "cells" in doc:
        return doc["cells"]
    return [{**row, "variant": row.get("mode")} for row in doc.get("rows", [])]


def pair(baseline: list[dict[str, Any]], candidate: list[dict[str, Any]]) -> list[tuple[dict, dict]]:
    """Each candidate cell with the baseline cell of the same layout, seeds and episode count."""
    out = []
    for c in candidate:
        match = [b for b in baseline if b["layout"] == c["layout"] and b["seeds"] == c["seeds"]
                 and len(b["returns"]) == len(c["returns"])]
        if not match:
            raise ValueError(f"{c['file']}: no baseline cell was played on its layout {c['layout']!r} and seeds "
                             f"{c['seeds']} ({len(c['returns'])} episodes); pairing needs the same episodes")
        if len(match) > 1:
            raise ValueError(f"{c['file']}: {len(match)} baseline cells ({', '.join(b['file'] for b in match)}) "
                             "were played on its layout and seeds; pass one per block")
        out.append((match[0], c))
    return out


def paired_stats(pairs: list[tuple[dict, dict]]) -> dict[str, float]:
    b = np.concatenate([np.asarray(p[0]["returns"], np.float64) for p in pairs])
    c = np.concatenate([np.asarray(p[1]["returns"], np.float64) for p in pairs])
    d = c - b
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    return {"episodes": int(len(d)), "baseline_mean": float(b.mean()), "candidate_mean": float(c.mean()),
            "difference": float(d.mean()), "difference_se": se}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.paired_difference", description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", nargs="+", required=True, help="ablation JSONs of the baseline")
    p.add_argument("--candidate", nargs="+", required=True, help="ablation JSONs of the candidate")
    p.add_argument("--partner", default="bc_train")
    p.add_argument("--variant", default=None, help="the cell's variant, where a file has several")
    p.add_argument("--baseline-variant", default=None,
                   help="the baseline's variant, where it differs (default --variant)")
    p.add_argument("--candidate-variant", default=None,
                   help="the candidate's variant, where it differs (default --variant)")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    try:
        pairs = pair(load_cells(a.baseline, a.partner, a.baseline_variant or a.variant),
                     load_cells(a.candidate, a.partner, a.candidate_variant or a.variant))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    blocks = [{"baseline": b["file"], "candidate": c["file"], **paired_stats([(b, c)])} for b, c in pairs]
    pooled = paired_stats(pairs)
    for row in blocks + [{"baseline": "pooled", "candidate": "", **pooled}]:
        print(f"{row['baseline']:>40s}  n={row['episodes']:3d}  baseline {row['baseline_mean']:6.1f}  "
              f"candidate {row['candidate_mean']:6.1f}  "
              f"difference {row['difference']:+6.1f} ± {row['difference_se']:.1f}")
    if a.json:
        atomic_write_json(Path(a.json), {"partner": a.partner, "blocks": blocks, "pooled": pooled})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
