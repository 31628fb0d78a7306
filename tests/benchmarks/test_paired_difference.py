"""``python -m benchmarks.paired_difference``: pairing by seeds, pooling blocks, clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import paired_difference as pd


def _ablation(path, returns, seed, partner="bc_train", variant="learned / grounded", layout="counter_circuit"):
    seeds = {"agent": [seed, seed + 2], "partner": [seed + 1, seed + 3], "env": [seed, seed + 1]}
    cell = {"variant": variant, "partner": partner, "mean": float(np.mean(returns)), "returns": list(returns),
            "seeds": seeds}
    path.write_text(json.dumps({"ablation": "search_rule", "layout": layout, "cells": [cell]}))
    return str(path)


def test_pairs_blocks_by_seed_and_pools_them(tmp_path, capsys):
    base = [_ablation(tmp_path / "b0.json", [10, 20, 30, 40], 0), _ablation(tmp_path / "b1.json", [0, 0], 1000)]
    # listed in the other order: pairing goes by seeds, not by position
    cand = [_ablation(tmp_path / "c1.json", [20, 0], 1000), _ablation(tmp_path / "c0.json", [20, 20, 40, 40], 0)]
    out = tmp_path / "paired.json"
    assert pd.main(["--baseline", *base, "--candidate", *cand, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    d = np.array([20, 0, 10, 0, 10, 0], float)                     # candidate - baseline, episode by episode
    assert doc["pooled"]["episodes"] == 6
    assert doc["pooled"]["difference"] == pytest.approx(d.mean())
    assert doc["pooled"]["difference_se"] == pytest.approx(d.std(ddof=1) / np.sqrt(6))
    assert doc["pooled"]["baseline_mean"] == pytest.approx(100 / 6)
    assert [b["episodes"] for b in doc["blocks"]] == [2, 4]
    assert "pooled" in capsys.readouterr().out


def test_pairs_by_layout_where_both_layouts_share_their_seeds(tmp_path, capsys):
    base = [_ablation(tmp_path / "b_cc.json", [10, 20], 0), _ablation(tmp_path / "b_ms.json", [50, 50], 0,
                                                                       layout="multi_strategy")]
    cand = [_ablation(tmp_path / "c_ms.json", [60, 40], 0, layout="multi_strategy"),
            _ablation(tmp_path / "c_cc.json", [30, 40], 0)]
    out = tmp_path / "paired.json"
    assert pd.main(["--baseline", *base, "--candidate", *cand, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [(b["baseline"][-9:], b["difference"]) for b in doc["blocks"]] == [("b_ms.json", 0.0), ("b_cc.json", 20.0)]
    assert doc["pooled"]["difference"] == pytest.approx(np.mean([10, -10, 20, 20]))
    assert pd.main(["--baseline", *base, base[0], "--candidate", *cand]) == 2
    assert "2 baseline cells" in capsys.readouterr().err
    wrong = _ablation(tmp_path / "c_other.json", [30, 40], 0, layout="multi_strategy")
    assert pd.main(["--baseline", base[0], "--candidate", wrong]) == 2
    assert "its layout 'multi_strategy'" in capsys.readouterr().err


def test_refuses_what_cannot_be_paired(tmp_path, capsys):
    base = _ablation(tmp_path / "b.json", [10, 20], 0)
    other_seed = _ablation(tmp_path / "c.json", [10, 20], 7)
    assert pd.main(["--baseline", base, "--candidate", other_seed]) == 2
    assert "no baseline cell was played on its layout 'counter_circuit' and seeds" in capsys.readouterr().err
    fewer = _ablation(tmp_path / "f.json", [10], 0)
    assert pd.main(["--baseline", base, "--candidate", fewer]) == 2
    assert "same episodes" in capsys.readouterr().err
    assert pd.main(["--baseline", base, "--candidate", base, "--partner", "mep_s0"]) == 2
    assert "0 cells with partner 'mep_s0'" in capsys.readouterr().err
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    assert pd.main(["--baseline", base, "--candidate", str(broken)]) == 2
    assert "not a readable ablation JSON" in capsys.readouterr().err


def test_reads_the_shipped_selection_cells():
    shipped = "benchmarks/results/ablation_search_rule_replan1_counter_circuit.json"
    (cell,) = pd.load_cells([shipped], "bc_train")
    assert len(cell["returns"]) == cell["episodes"] == 16
    stats = pd.paired_stats([(cell, cell)])
    assert stats["difference"] == 0 and stats["baseline_mean"] == pytest.approx(cell["mean"])


def test_each_side_may_name_its_own_variant(tmp_path, capsys):
    base = _ablation(tmp_path / "b.json", [10, 20], 0, variant="learned / grounded")
    cand = _ablation(tmp_path / "c.json", [30, 20], 0, variant="engine / grounded")
    assert pd.main(["--baseline", base, "--candidate", cand, "--variant", "engine / grounded"]) == 2
    assert "variants: learned / grounded" in capsys.readouterr().err
    out = tmp_path / "paired.json"
    assert pd.main(["--baseline", base, "--candidate", cand, "--baseline-variant", "learned / grounded",
                    "--candidate-variant", "engine / grounded", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["pooled"]["difference"] == pytest.approx(10.0)


def test_reads_the_real_time_rows_with_their_mode_as_the_variant(tmp_path):
    seeds = {"agent": [0, 2], "partner": [1, 3], "env": "seed + 100 * episode + seat"}

    def realtime(path, by_mode):
        rows = [{"mode": m, "partner": "bc_train", "returns": r, "seeds": seeds} for m, r in by_mode.items()]
        path.write_text(json.dumps({"ablation": "realtime", "rows": rows}))
        return str(path)

    base = realtime(tmp_path / "b.json", {"async_lookahead": [0, 20], "sync": [40, 40]})
    cand = realtime(tmp_path / "c.json", {"async_lookahead": [20, 20]})
    with pytest.raises(ValueError, match="variants: async_lookahead, sync"):
        pd.load_cells([base], "bc_train")
    pairs = pd.pair(pd.load_cells([base], "bc_train", "async_lookahead"), pd.load_cells([cand], "bc_train"))
    assert pd.paired_stats(pairs)["difference"] == pytest.approx(10.0)
    shipped = "benchmarks/results/ablation_realtime_bc_train_virtual2_counter_circuit.json"
    (cell,) = pd.load_cells([shipped], "bc_train")
    assert cell["variant"] == "async_lookahead" and len(cell["returns"]) == 16
