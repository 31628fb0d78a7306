"""``python -m benchmarks.driving`` on tiny budgets: every method, the JSON schema, the plot, resuming."""
from __future__ import annotations

import json

import pytest
import torch

from benchmarks import driving
from dizco_agent.driving.train import export_world_model
from dizco_agent.driving.world_model import DrivingWorldModel, DrivingWorldModelConfig

KEYS = {"method", "n_vehicles", "reward", "reward_se", "distance", "speed", "collision_rate", "episodes"}


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("driving_models")
    torch.manual_seed(0)
    wm = export_world_model(DrivingWorldModel(DrivingWorldModelConfig(horizon=4, base_channels=8, cond_dim=16)),
                            root / "wm", command="test")
    from stable_baselines3 import PPO
    from dizco_envs import highway_merge_v0
    ppo = PPO("MlpPolicy", highway_merge_v0.single_agent_env(n_vehicles=2), n_steps=64, batch_size=32, device="cpu")
    ppo.save(str(root / "ppo.zip"))
    return wm, root / "ppo.zip"


def test_all_methods_json_png_and_resume(tmp_path, models, monkeypatch):
    wm, ppo = models
    out, png = tmp_path / "driving.json", tmp_path / "driving.png"
    args = ["--n-vehicles", "2,3", "--episodes", "2", "--horizon", "3", "--budget", "5", "--samples", "1",
            "--sampler-steps", "1", "--world-model", str(wm), "--ppo", str(ppo), "--json", str(out),
            "--png", str(png), "--no-progress"]
    assert driving.main(args) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {(r["method"], r["n_vehicles"]) for r in rows} == {(m, n) for m in driving.DEFAULT_METHODS for n in (2, 3)}
    for r in rows:
        assert KEYS <= set(r) and r["episodes"] == 2 and 0 <= r["collision_rate"] <= 1 and r["speed"] > 0
    assert png.stat().st_size > 10_000
    # A rerun with the same file keeps the finished rows instead of playing them again.
    monkeypatch.setattr(driving, "run_episode", lambda *a, **k: pytest.fail("finished rows were replayed"))
    assert driving.main(args) == 0
    # A changed setup (here the expert's lane-change cost) replays that method's rows only.
    played = []
    monkeypatch.setattr(driving, "run_episode", lambda drv, n, *a, **k: played.append((drv.name, n)) or
                        {m: 0.0 for m in driving.METRICS} | {"speed": 1.0})
    assert driving.main(args + ["--lane-change-cost", "0.5"]) == 0
    assert sorted(set(played)) == [("tree_search", 2), ("tree_search", 3)]
    rows = json.loads(out.read_text())["rows"]
    assert {r["setup"]["lane_change_cost"] for r in rows if r["method"] == "tree_search"} == {0.5}
    # The opt-in product planner adds its rows and leaves the other methods' rows as they are.
    played.clear()
    assert driving.main(args + ["--lane-change-cost", "0.5", "--methods", "dizco_product",
                                "--product-samples", "2"]) == 0
    assert sorted(set(played)) == [("dizco_product", 2), ("dizco_product", 3)]
    after = json.loads(out.read_text())["rows"]
    assert [r for r in after if r["method"] != "dizco_product"] == rows
    assert {r["setup"]["samples"] for r in after if r["method"] == "dizco_product"} == {2}
    # The braking rule is part of a world-model row's setup: switching it on replays those rows only.
    played.clear()
    assert driving.main(args + ["--lane-change-cost", "0.5", "--methods", "dizco_composed", "--safety-ttc", "4",
                                "--safety-brake-gap", "5", "--safety-lead-decel"]) == 0
    assert sorted(set(played)) == [("dizco_composed", 2), ("dizco_composed", 3)]
    braked = [r for r in json.loads(out.read_text())["rows"] if r["method"] == "dizco_composed"]
    assert {(r["setup"]["safety_brake_gap"], r["setup"]["safety_lead_decel"]) for r in braked} == {(5.0, True)}
    assert all("safety_strict_lane_change" not in r["setup"] for r in braked)
    played.clear()
    assert driving.main(args + ["--lane-change-cost", "0.5", "--methods", "dizco_composed", "--safety-ttc", "4",
                                "--safety-brake-gap", "5", "--safety-strict-lane-change"]) == 0
    assert sorted(set(played)) == [("dizco_composed", 2), ("dizco_composed", 3)]
    strict = [r for r in json.loads(out.read_text())["rows"] if r["method"] == "dizco_composed"]
    assert {r["setup"].get("safety_strict_lane_change") for r in strict} == {True}
    assert all("--safety-strict-lane-change" in r["command"] and r["command"].startswith("python -m benchmarks.driving")
               for r in strict)
    # So are the composition's guidance weight and distance cutoff; at their defaults neither is
    # recorded, so rows made before the knobs keep matching.
    assert all("guidance" not in r["setup"] and "max_distance" not in r["setup"] for r in strict)
    played.clear()
    assert driving.main(args + ["--lane-change-cost", "0.5", "--methods", "dizco_composed", "--guidance", "0.5",
                                "--max-distance", "40"]) == 0
    assert sorted(set(played)) == [("dizco_composed", 2), ("dizco_composed", 3)]
    tuned = [r for r in json.loads(out.read_text())["rows"] if r["method"] == "dizco_composed"]
    assert {(r["setup"]["guidance"], r["setup"]["max_distance"]) for r in tuned} == {(0.5, 40.0)}


def test_idm_row_is_highway_env_driving():
    eps = [driving.run_episode(driving.IDMDriver(), 2, seed, horizon=4) for seed in (0, 1)]
    row = driving.summarise("idm", 2, eps)
    assert row["collision_rate"] == 0 and row["reward_se"] >= 0 and row["distance"] > 50


@pytest.mark.parametrize("argv, message", [(["--n-vehicles", "11"], "n_vehicles"),
                                           (["--methods", "ppo", "--ppo", "missing.zip"], "no PPO model"),
                                           (["--methods", "dizco_composed", "--safety-brake-gap", "5"],
                                            "brake_gap needs ttc > 0"),
                                           (["--methods", "dizco_composed", "--safety-ttc", "4",
                                             "--safety-strict-lane-change"], "strict_lane_change needs brake_gap"),
                                           (["--methods", "dizco_composed", "--max-distance", "0"],
                                            "max_distance must be > 0"),
                                           (["--methods", "dizco_nearest", "--guidance", "-1"],
                                            "guidance must be >= 0")])
def test_bad_arguments(argv, message, capsys):
    assert driving.main(argv + ["--no-progress"]) == 2
    assert message in capsys.readouterr().err


def test_driving_probe_reads_what_the_shipped_model_predicts(tmp_path, capsys):
    from benchmarks import driving_probe
    out = tmp_path / "probe.json"
    assert driving_probe.main(["--samples", "8", "--json", str(out)]) == 0
    rows = {r["scene"]: r for r in json.loads(out.read_text())["rows"]}
    assert [rows[s]["others"] for s in ("unconditional", "ahead", "beside", "composed")] == [0, 1, 1, 2]
    assert all(0.0 <= r["left_lane"] <= 1.0 and 0.0 <= r["braked"] <= 1.0 for r in rows.values())
    # The shipped model swerves round a slow car ahead and stays in lane with a car beside.
    assert rows["ahead"]["left_lane"] > rows["unconditional"]["left_lane"]
    assert rows["beside"]["left_lane"] < rows["ahead"]["left_lane"]
    assert "composed" in capsys.readouterr().out


def test_driving_tables_of_the_docs_are_the_benchmark_json():
    """The README's (and the driving record's) N-vehicle table is the shipped JSON rounded, not typed in."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    rows = json.loads((root / "benchmarks/results/driving_grid5_ttc4.json").read_text())["rows"]
    cell = {(r["method"], r["n_vehicles"]): f"{r['reward']:.2f}, {100 * r['collision_rate']:.0f}%" for r in rows}
    methods = ("dizco_composed", "dizco_nearest", "tree_search", "idm", "ppo")
    for doc in ("README.md", "docs/driving_results.md"):
        text = root.joinpath(doc).read_text()
        for n in (2, 4, 6, 8):
            line = f"| {n} | " + " | ".join(cell[(m, n)] for m in methods) + " |"
            assert line in text, f"{doc}'s driving row for N = {n} is not the JSON's: {line}"
