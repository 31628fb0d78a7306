"""Each benchmark command runs end to end with tiny settings and its output parses."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import crossplay, env_speed


def test_crossplay_tiny(tmp_path, capsys):
    out, png = tmp_path / "xp.json", tmp_path / "xp.png"
    crossplay.main(["--layout", "counter_circuit", "--episodes", "1", "--policies", "scripted_onion_first",
                    "human_proxy", "--json", str(out), "--png", str(png)])
    result = json.loads(out.read_text())
    assert result["policies"] == ["scripted_onion_first", "human_proxy"]
    mean = result["mean"]
    assert mean[0][1] == mean[1][0] and len(mean) == 2
    assert png.stat().st_size > 1000
    assert "| scripted_onion_first |" in capsys.readouterr().out


def test_crossplay_rerun_replays_only_named_pairs_and_equals_a_full_run(tmp_path, monkeypatch):
    three = ["scripted_lazy", "scripted_noisy", "scripted_onion_first"]
    args = ["--layout", "counter_circuit", "--episodes", "1", "--png", str(tmp_path / "xp.png")]
    full, part = tmp_path / "full.json", tmp_path / "part.json"
    crossplay.main(args + ["--policies", *three, "--json", str(full)])
    crossplay.main(args + ["--policies", three[0], three[2], "--json", str(part)])
    played = []
    real = crossplay.play_pair
    monkeypatch.setattr(crossplay, "play_pair", lambda *a, **k: played.append(1) or real(*a, **k))
    # scripted_noisy is new to part.json and scripted_lazy is "retrained": the 5 pairs with either
    # are replayed (two seatings each), the one of neither (onion-first with itself) copied.
    crossplay.main(args + ["--policies", *three, "--json", str(part), "--rerun", "scripted_lazy"])
    assert len(played) == 2 * 5
    assert json.loads(part.read_text()) == json.loads(full.read_text())
    with pytest.raises(SystemExit):     # other episodes: the cells are not reusable
        crossplay.main(["--layout", "counter_circuit", "--episodes", "2", "--policies", *three,
                        "--json", str(part), "--rerun", "scripted_lazy"])
    with pytest.raises(ValueError, match="another order"):
        crossplay.reusable_cells(json.loads(full.read_text()), "counter_circuit", three[::-1], 1, 0, [])


def test_env_speed_tiny(tmp_path):
    out = tmp_path / "speed.json"
    env_speed.main(["--seconds", "0.05", "--num-envs", "8", "--json", str(out)])
    rates = json.loads(out.read_text())["rates"]
    assert rates["ours_pettingzoo_step"] > 0 and rates["ours_batched_dynamics"] > 0


def test_latency_tiny(tmp_path):
    from benchmarks import latency
    out = tmp_path / "lat.json"
    latency.main(["--repeats", "1", "--threads", "1", "--json", str(out)])
    doc = json.loads(out.read_text())
    assert doc["command"] == f"python -m benchmarks.latency --repeats 1 --threads 1 --json {out}"
    rows = doc["configs"]
    assert [(r["name"], r["I"], r["J"], r["H"]) for r in rows] == [
        ("realtime", 5, 2, 32), ("paper", 10, 5, 32), ("realtime_partner_composed", 5, 2, 32),
        ("realtime_partner_joint", 5, 2, 32), ("realtime_agent", 5, 2, 32)]
    assert [(r["partner_condition"], r["world_conditioning"]) for r in rows[2:]] == [
        (True, "composed"), (True, "joint"), (True, "joint")]
    assert all(r["median_ms"] > 0 and r["p95_ms"] >= r["median_ms"] for r in rows)
    # unset: the proposer's 4 steps; the real-time agent grounds 8 actions per plan, the offline planner 1
    assert all(r["sampler_steps"] == r["world_sampler_steps"] == 4 for r in rows[:-1])
    assert [r["plan_steps"] for r in rows] == [1, 1, 1, 1, 8]
    agent = rows[-1]   # RuntimeConfig's real-time planner: one world-model step, no CFG on the reward-to-go
    assert (agent["sampler_steps"], agent["world_sampler_steps"], agent["proposer_guidance"]) == (4, 1, 1.0)
    assert rows[-2]["proposer_guidance"] == 1.5


def test_readme_latency_table_is_the_shipped_json():
    """Each row of the README's latency table is the two layouts' JSON rounded, not typed in."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    readme = root.joinpath("README.md").read_text()
    docs = {layout: {c["name"]: c for c in json.loads(
        (root / f"benchmarks/results/latency_{layout}.json").read_text())["configs"]}
        for layout in ("counter_circuit", "multi_strategy")}
    rows = {"realtime": "real-time (I = 5, J = 2), unconditional partner",
            "realtime_partner_joint": "real-time, partner condition joined with the plan's",
            "realtime_partner_composed": "real-time, partner condition composed with the plan's",
            "realtime_agent": "`realtime_agent`", "paper": "the paper's (I = 10, J = 5)"}
    for name, label in rows.items():
        [line] = [ln for ln in readme.splitlines() if ln.startswith(f"| {label}")]
        cells = [f"{round(docs[lay][name]['median_ms'])} / {round(docs[lay][name]['p95_ms'])}"
                 for lay in ("counter_circuit", "multi_strategy")]
        assert line.endswith(f"| {cells[0]} | {cells[1]} |"), f"README's latency row {name!r}: {line}"


@pytest.mark.parametrize("workers", [1, 2])
def test_zsc_table_tiny(tmp_path, capsys, monkeypatch, workers):
    import dizco_agent.policy
    from benchmarks import zsc_table
    monkeypatch.setattr(dizco_agent.policy, "CHECKPOINTS", tmp_path / "none")   # as if no DiZCo models shipped
    out = tmp_path / "zsc.json"
    zsc_table.main(["--episodes", "1", "--layouts", "counter_circuit", "--methods", "bc_train", "proposer_only",
                    "--workers", str(workers), "--json", str(out)])
    doc = json.loads(out.read_text())
    rows = {(r["method"], r["partner"]): r for r in doc["rows"]}
    bc = rows[("bc_train", "human_proxy")]
    assert bc["shipped"] and bc["episodes"] == 2
    assert len(bc["returns"]) == 2 and np.mean(bc["returns"]) == pytest.approx(bc["mean"])   # one per episode
    assert bc["returns"][0] == bc["as_player_0"][0] and bc["returns"][1] == bc["as_player_1"][0]
    assert not rows[("proposer_only", "human_proxy")]["shipped"]          # never filled in
    assert rows[("proposer_only", "human_proxy")]["paper"] == 56.8
    assert "counter_circuit" in doc["proxy"] and len(doc["seeds"]) == 4
    assert bc["command"].startswith("python -m benchmarks.zsc_table --episodes 1 --layouts counter_circuit")
    assert set(bc["code"]) == {"commit", "dirty"}
    assert "| bc_train |" in capsys.readouterr().out


def test_zsc_table_merge_fills_in_one_method_at_a_time(tmp_path, capsys):
    from benchmarks import zsc_table
    out = tmp_path / "zsc.json"
    base = ["--episodes", "1", "--layouts", "counter_circuit", "--workers", "1", "--json", str(out)]
    zsc_table.main(base + ["--methods", "bc_train"])
    first = json.loads(out.read_text())["rows"]
    zsc_table.main(base + ["--methods", "self_play", "--merge"])
    doc = json.loads(out.read_text())
    assert doc["merged"] and {r["method"] for r in doc["rows"]} == {"bc_train", "self_play"}
    assert [r for r in doc["rows"] if r["method"] == "bc_train"] == first    # kept as they were
    # Another layout of a method already in the table adds its rows and keeps the first layout's.
    zsc_table.main(["--episodes", "1", "--layouts", "multi_strategy", "--workers", "1", "--json", str(out),
                    "--methods", "bc_train", "--merge"])
    rows = json.loads(out.read_text())["rows"]
    assert [r for r in rows if r["method"] == "bc_train" and r["layout"] == "counter_circuit"] == first
    assert {r["layout"] for r in rows if r["method"] == "bc_train"} == {"counter_circuit", "multi_strategy"}
    tables = capsys.readouterr().out.split("wall time")
    assert "| bc_train |" in tables[1] and "| self_play |" in tables[1]
    assert "counter_circuit (ours)" in tables[2] and "multi_strategy (ours)" in tables[2]
    with pytest.raises(SystemExit, match="episodes per seat"):
        zsc_table.main(["--episodes", "2"] + base[2:] + ["--methods", "bc_train", "--merge"])


def test_population_scores_use_the_training_manifest_only(tmp_path, capsys):
    from baselines import registry
    from benchmarks import population_scores
    out = tmp_path / "pop.json"
    population_scores.main(["--layout", "multi_strategy", "--policies", "fcp", "--episodes", "1", "--json", str(out)])
    row = json.loads(out.read_text())["rows"][0]
    manifest = [e.name for e in registry.training_population("multi_strategy")]
    assert sorted(row["per_partner"]) == sorted(manifest)                # every training partner, no held-out one
    assert row["mean"] == pytest.approx(np.mean(list(row["per_partner"].values())))
    assert row["zeros"] == sum(v == 0 for v in row["per_partner"].values())
    assert "| fcp |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="not shipped"):
        population_scores.main(["--layout", "multi_strategy", "--policies", "no_such_policy"])


def test_population_scores_merge_replaces_only_the_rerun_policies():
    from benchmarks.population_scores import merge_rows
    old = {"layout": "x", "episodes_per_seat": 4, "seed": 7,
           "rows": [{"policy": "fcp", "mean": 1.0}, {"policy": "comedi", "mean": 2.0}]}
    new = {"layout": "x", "episodes_per_seat": 4, "seed": 7,
           "rows": [{"policy": "comedi", "mean": 9.0}, {"policy": "mep", "mean": 3.0}]}
    merged = merge_rows(old, new)
    assert [(r["policy"], r["mean"]) for r in merged["rows"]] == [("fcp", 1.0), ("comedi", 9.0), ("mep", 3.0)]
    with pytest.raises(SystemExit, match="seed"):
        merge_rows(old, {**new, "seed": 8})


def test_zsc_table_paper_search_budget_row_is_opt_in():
    """The paper's offline budget (I = 10, J = 5) is a row of its own, left out of the main job."""
    from benchmarks import zsc_table
    method = next(m for m in zsc_table.METHODS if m.name == "dizco_i10_j5")
    assert not method.default and method.paper_key == "dizco"
    player = method.factory("counter_circuit", 3)
    agent = player.make()
    assert (agent.planner_cfg.num_candidates, agent.planner_cfg.sims_per_candidate) == (10, 5)
    assert agent.planner_cfg.partner_mode == "infer" and agent.planner_cfg.seed == 3
    assert not agent.planner_cfg.score_grounded and agent.planner_cfg.plan_steps == 2   # as measured
    agent.close()
    defaults = [m.name for m in zsc_table.METHODS if m.default]
    assert "dizco_i10_j5" not in defaults and "dizco_infer" in defaults


def test_zsc_table_default_replans_every_step_and_every_two_is_opt_in():
    from benchmarks import zsc_table
    method = next(m for m in zsc_table.METHODS if m.name == "dizco_replan2")
    assert not method.default and method.paper_key == "dizco"
    agent = method.factory("counter_circuit", 2).make()
    assert agent.planner_cfg.plan_steps == 2 and agent.planner_cfg.score_grounded
    agent.close()
    for name in ("dizco_infer", "dizco_uncond"):
        default = next(m for m in zsc_table.METHODS if m.name == name).factory("counter_circuit", 2).make()
        assert default.planner_cfg.plan_steps == 1
        default.close()


def test_zsc_table_frame_scoring_row_is_opt_in_and_the_default_scores_grounded():
    from benchmarks import zsc_table
    method = next(m for m in zsc_table.METHODS if m.name == "dizco_frames")
    assert not method.default and method.paper_key == "dizco"
    default = next(m for m in zsc_table.METHODS if m.name == "dizco_infer").factory("multi_strategy", 5).make()
    assert default.planner_cfg.score_grounded
    default.close()
    agent = method.factory("multi_strategy", 5).make()
    assert not agent.planner_cfg.score_grounded and agent.planner_cfg.partner_mode == "infer"
    assert (agent.planner_cfg.num_candidates, agent.planner_cfg.sims_per_candidate) == (5, 2)
    assert agent.planner_cfg.plan_steps == 2                  # as measured, whatever the default
    agent.close()


def test_zsc_table_learned_value_row_is_opt_in_and_loads_the_shipped_value():
    from benchmarks import zsc_table
    method = next(m for m in zsc_table.METHODS if m.name == "dizco_value")
    assert not method.default and method.paper_key == "dizco"
    agent = method.factory("multi_strategy", 4).make()
    assert agent.planner_cfg.value_steps == 8 and agent.planner_cfg.score_grounded and agent.value is not None
    agent.close()
    default = next(m for m in zsc_table.METHODS if m.name == "dizco_infer").factory("multi_strategy", 4).make()
    assert default.planner_cfg.value_steps is None and default.value is None
    default.close()
