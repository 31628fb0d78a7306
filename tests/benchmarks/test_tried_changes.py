"""``python -m benchmarks.tried_changes``: every stored comparison pairs, and the README's table is its output."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import tried_changes as tc

README = Path(__file__).resolve().parents[2] / "README.md"


def _ablation(results: Path, stem: str, layout: str, returns, variant=tc.SEARCH, seed=0):
    seeds = {"agent": [seed + i for i in range(len(returns))], "env": [seed] * len(returns)}
    cell = {"variant": variant, "partner": tc.PARTNER, "returns": list(returns), "seeds": seeds}
    (results / f"{stem}_{layout}.json").write_text(json.dumps({"layout": layout, "cells": [cell]}))


def test_every_comparison_of_the_record_finds_its_files_and_pairs():
    assert tc.missing_stems() == []
    rows = tc.measure_all()
    assert len(rows) == len(tc.RECORD)
    for row in rows:
        assert any(s is not None for s in row["layouts"].values()), f"{row['label']}: measured on no layout"


def test_readme_table_is_the_recomputed_one():
    table = tc.markdown(tc.measure_all())
    assert table in README.read_text(), "README's table is stale: paste `python -m benchmarks.tried_changes --markdown`"


def test_paired_difference_pools_blocks_and_skips_a_layout_not_run(tmp_path):
    _ablation(tmp_path, "base", "counter_circuit", [10, 20, 30, 40])
    _ablation(tmp_path, "base_s1", "counter_circuit", [0, 0], seed=1000)
    _ablation(tmp_path, "base", "multi_strategy", [50, 50])
    _ablation(tmp_path, "cand", "counter_circuit", [20, 20, 40, 40])
    _ablation(tmp_path, "cand_s1", "counter_circuit", [20, 0], seed=1000)
    record = (tc.Comparison("x", ("base", "base_s1"), ("cand", "cand_s1")),)
    [row] = tc.measure_all(record, tmp_path)
    cc = row["layouts"]["counter_circuit"]
    d = np.array([10, 0, 10, 0, 20, 0], float)
    assert cc["episodes"] == 6
    assert cc["difference"] == pytest.approx(d.mean())
    assert cc["difference_se"] == pytest.approx(d.std(ddof=1) / np.sqrt(6))
    assert row["layouts"]["multi_strategy"] is None           # the candidate was not run there
    assert "(not run)" in tc.markdown([row])


def test_a_stem_that_names_no_file_is_an_error_naming_it(tmp_path, capsys):
    _ablation(tmp_path, "base", "counter_circuit", [1, 2])
    with pytest.raises(ValueError, match="cnad"):
        tc.measure_all((tc.Comparison("typo", ("base",), ("cnad",)),), tmp_path)
    assert tc.main(["--results", str(tmp_path), "--json", str(tmp_path / "o.json"),
                    "--png", str(tmp_path / "o.png")]) == 2
    assert "no result file" in capsys.readouterr().err


def test_unpaired_seeds_are_refused(tmp_path):
    _ablation(tmp_path, "base", "counter_circuit", [1, 2])
    _ablation(tmp_path, "cand", "counter_circuit", [1, 2], seed=1000)
    with pytest.raises(ValueError, match="same episodes"):
        tc.measure_all((tc.Comparison("x", ("base",), ("cand",)),), tmp_path)


def test_cli_writes_json_and_png(tmp_path):
    out, png = tmp_path / "t.json", tmp_path / "t.png"
    assert tc.main(["--json", str(out), "--png", str(png)]) == 0
    doc = json.loads(out.read_text())
    assert [r["label"] for r in doc["rows"]] == [c.label for c in tc.RECORD]
    assert png.stat().st_size > 10_000


def test_paired_spread_is_the_median_sd_per_game_of_the_comparisons_big_enough():
    def row(se, n):
        return {"layouts": {"counter_circuit": {"difference_se": se, "episodes": n}, "multi_strategy": None}}
    rows = [row(5.0, 16), row(10.0, 16), row(2.0, 64), row(100.0, 8)]      # n = 8 is left out
    assert tc.paired_spread(rows) == pytest.approx(20.0)                   # median of 20, 40, 16
    assert tc.paired_spread([row(1.0, 8)]) is None
    assert "median standard deviation of 20.0" in tc.markdown(
        [{"label": "x", "outcome": tc.Outcome.DROPPED, "layouts": {
            "counter_circuit": {"candidate_mean": 1.0, "difference": 0.0, "difference_se": 5.0, "episodes": 16},
            "multi_strategy": None}}] * 2 + [{"label": "y", "outcome": tc.Outcome.DROPPED, "layouts": {
            "counter_circuit": {"candidate_mean": 1.0, "difference": 0.0, "difference_se": 5.0, "episodes": 16},
            "multi_strategy": None}}])


def test_a_layout_with_some_blocks_missing_is_an_error_unless_partial(tmp_path):
    for stem in ("base", "cand"):
        _ablation(tmp_path, stem, "counter_circuit", [1, 2])
        _ablation(tmp_path, stem, "multi_strategy", [1, 2])
    _ablation(tmp_path, "base_s1", "counter_circuit", [3, 4], seed=1000)
    _ablation(tmp_path, "cand_s1", "counter_circuit", [5, 6], seed=1000)   # no multi_strategy block
    whole = tc.Comparison("x", ("base", "base_s1"), ("cand", "cand_s1"))
    with pytest.raises(ValueError, match="1 of its 2 candidate blocks exist on multi_strategy"):
        tc.measure_all((whole,), tmp_path)
    [row] = tc.measure_all((tc.Comparison("x", ("base", "base_s1"), ("cand", "cand_s1"), partial=True),), tmp_path)
    assert row["layouts"]["counter_circuit"]["episodes"] == 4 and row["layouts"]["multi_strategy"]["episodes"] == 2
