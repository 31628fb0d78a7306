"""Every ablation command runs end to end with tiny untrained models and its JSON parses.

Tiny settings: 1 episode per seat (2 per cell) of a few steps, small I and J; the point is the
whole path (agents, partners, seeds, JSON schema, PNG), not the numbers.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines import registry
from benchmarks import ablation_common, ablations
from dizco_agent.config import PlannerConfig, SamplerConfig
from dizco_agent.runtime_config import RuntimeConfig

TINY = ["--untrained-tiny", "--layout", "counter_circuit"]
PLAY = TINY + ["--episodes", "1", "--steps", "12", "--num-candidates", "2", "--sims", "1", "--plan-steps", "4",
               "--sampler-steps", "2"]
HEADER = {"ablation", "layout", "command", "seed", "episodes_per_seat", "episode_steps", "models", "torch_threads",
          "wall_s", "png"}
CELL = {"partner", "mean", "std", "episodes", "returns", "as_player_0", "as_player_1", "seeds"}
MANIFEST = [registry.PartnerEntry("scripted_onion_first", 0), registry.PartnerEntry("scripted_lazy", 1)]


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _run(name: str, args: list[str], tmp_path, capsys) -> tuple[dict, str]:
    out, png = tmp_path / f"{name}.json", tmp_path / f"{name}.png"
    assert ablations.main([name, *args, "--json", str(out), "--png", str(png)]) == 0
    doc = json.loads(out.read_text())
    assert HEADER <= doc.keys() and doc["ablation"] == name and doc["models"]["source"] == "untrained-tiny"
    assert doc["png"] == png.name and png.stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "WARNING: UNTRAINED TINY MODELS" in printed and "seed 0" in printed
    return doc, printed


def _check_cells(cells: list, n: int) -> None:
    assert cells and all(CELL <= c.keys() for c in cells)
    assert all(c["episodes"] == n == len(c["returns"]) and c["as_player_0"]["episodes"] == n // 2 for c in cells)


def test_search_budget(tmp_path, capsys):
    doc, printed = _run("search_budget", PLAY + ["--grid-candidates", "1", "2", "--grid-sims", "1", "2",
                                                "--partner-mode", "unconditional"], tmp_path, capsys)
    assert doc["grid"] == {"I": [1, 2], "J": [1, 2]} and doc["partners"] == ["human_proxy"]
    assert sorted((c["I"], c["J"]) for c in doc["cells"]) == [(1, 1), (1, 2), (2, 1), (2, 2)]
    _check_cells(doc["cells"], 2)
    assert "| I \\ J | 1 | 2 |" in printed


def test_horizon(tmp_path, capsys):
    doc, printed = _run("horizon", PLAY + ["--horizons", "2", "4", "--partner-mode", "unconditional"], tmp_path, capsys)
    assert doc["horizons"] == [2, 4] and doc["partners"] == ["human_proxy", "scripted_human_like"]
    assert len(doc["cells"]) == 4 and doc["planner"]["horizon"] == 32
    _check_cells(doc["cells"], 2)
    assert "| H_plan | human_proxy | scripted_human_like |" in printed
    with pytest.raises(SystemExit, match="outside"):
        ablations.main(["horizon", *PLAY, "--horizons", "64", "--partner-mode", "unconditional",
                        "--json", str(tmp_path / "x.json"), "--png", str(tmp_path / "x.png")])


def test_proposer(tmp_path, capsys):
    doc, printed = _run("proposer", PLAY + ["--partners", "human_proxy", "--partner-mode", "unconditional"],
                        tmp_path, capsys)
    assert [c["proposer"] for c in doc["cells"]] == ["learned", "go_to_onion", "random", "proposer_only"]
    _check_cells(doc["cells"], 2)
    assert "| proposer_only |" in printed


def test_proposer_variants_are_what_they_say():
    from dizco_agent.planning.oracles import GoToOnionProposer, RandomProposer
    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    from dizco_agent.policy import DizcoPolicy, LearnedProposer
    models = ablation_common.load_models("counter_circuit", tiny=True)
    cfg = PlannerConfig(num_candidates=2, sims_per_candidate=1, partner_mode="unconditional")
    kinds = {k: ablation_common.build_agent(models, "counter_circuit", ablation_common.Variant(cfg, proposer=k),
                                            12, 0) for k in ablation_common.PROPOSERS}
    assert isinstance(kinds["learned"].proposer, LearnedProposer)
    assert isinstance(kinds["go_to_onion"].proposer, GoToOnionProposer)
    assert isinstance(kinds["random"].proposer, RandomProposer)
    alone = kinds["proposer_only"]
    assert isinstance(alone, ProposerOnlyPolicy) and not isinstance(alone, DizcoPolicy)   # no search at all


def test_search_rule(tmp_path, capsys):
    doc, printed = _run("search_rule", PLAY + ["--partners", "scripted_onion_first", "--partner-mode",
                                              "unconditional"], tmp_path, capsys)
    rules = ["paper", "mean", "mean_warm", "grounded", "grounded_mean", "grounded_mean_warm", "grounded_8",
             "grounded_16", "grounded_tiebreak", "grounded_discount", "grounded_pickups", "grounded_value",
             "grounded_value4", "grounded_vote"]
    assert doc["variants"] == [f"{wm} / {r}" for wm in ("learned", "engine") for r in rules] + ["proposer alone"]
    assert [c["variant"] for c in doc["cells"]] == doc["variants"]
    _check_cells(doc["cells"], 2)
    assert "| engine / mean_warm |" in printed
    with pytest.raises(SystemExit, match="held out"):      # the engine would plan with the proxy itself
        ablations.main(["search_rule", *PLAY, "--partners", "human_proxy", "--partner-mode", "unconditional",
                        "--json", str(tmp_path / "x.json"), "--png", str(tmp_path / "x.png")])


def test_search_rule_can_leave_the_partner_out_of_inference(tmp_path, capsys, monkeypatch):
    import dizco_agent.planning.partner_inference as inference_module
    seen = []
    real = inference_module.PartnerInference

    class Spy(real):
        def __init__(self, layout, partners=None, cfg=inference_module.InferenceConfig()):
            seen.append([e.name for e in partners])
            super().__init__(layout, partners=partners, cfg=cfg)
    monkeypatch.setattr(inference_module, "PartnerInference", Spy)
    args = PLAY + ["--partners", "scripted_onion_first", "--rules", "grounded", "--world-models", "learned",
                   "--no-proposer-alone", "--partner-mode", "infer"]
    manifest = [e.name for e in ablation_common.training_partners("counter_circuit")]
    assert "scripted_onion_first" in manifest
    doc, _ = _run("search_rule", args, tmp_path, capsys)
    assert doc["leave_partner_out"] is False and seen == [manifest] * 2             # one agent per seat
    seen.clear()
    doc, _ = _run("search_rule", args + ["--leave-partner-out"], tmp_path, capsys)
    assert doc["leave_partner_out"] is True
    assert seen == [[n for n in manifest if n != "scripted_onion_first"]] * 2


def test_search_rule_variants_are_what_they_say():
    from dizco_agent.config import Aggregate
    from dizco_agent.planning.oracles import EngineImaginer
    from dizco_agent.policy import LearnedImaginer
    models = ablation_common.load_models("counter_circuit", tiny=True)
    cfg = PlannerConfig(num_candidates=2, sims_per_candidate=1, partner_mode="unconditional",
                        aggregate=Aggregate.MEAN, warm_start=True)
    learned = ablation_common.build_agent(models, "counter_circuit", ablation_common.Variant(cfg), 12, 0)
    engine = ablation_common.build_agent(models, "counter_circuit", ablation_common.Variant(
        cfg, world_model="engine", engine_partner="bc_train"), 12, 0)
    assert isinstance(learned.imaginer, LearnedImaginer) and isinstance(engine.imaginer, EngineImaginer)
    assert engine.imaginer.partner.name == "bc_train" and engine.planner_cfg.warm_start
    from benchmarks.ablation_play import SEARCH_RULES
    assert SEARCH_RULES["grounded"].grounded and not SEARCH_RULES["paper"].grounded
    assert SEARCH_RULES["grounded_8"].grounded and SEARCH_RULES["grounded_8"].grounded_steps == 8
    tiebreak = SEARCH_RULES["grounded_tiebreak"]
    assert tiebreak.grounded and tiebreak.frame_tiebreak and tiebreak.grounded_steps is None
    vote = SEARCH_RULES["grounded_vote"]
    assert vote.grounded and vote.vote_tiebreak and not vote.frame_tiebreak
    # bc_train reads featurized observations: the engine encodes the imagined states for it
    from dizco_agent.planning.search import PartnerCondition
    from dizco_envs import overcooked_v0
    obs, _ = overcooked_v0.parallel_env(obs_type="lossless").reset(seed=0)
    futures = engine.imaginer.imagine(obs["player_0"], np.zeros((2, 5), np.int64), PartnerCondition(), 2, seed=0)
    assert futures.shape == (2, 2, 5, 20, 8, 5) and np.isfinite(futures).all()
    with pytest.raises(ValueError, match="needs a training partner"):
        ablation_common.build_agent(models, "counter_circuit", ablation_common.Variant(
            cfg, world_model="engine", engine_partner="human_proxy"), 12, 0)


def test_partner(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(registry, "training_population", lambda layout: list(MANIFEST))
    doc, printed = _run("partner", PLAY + ["--partners", "human_proxy", "--train-partners", "scripted_lazy"],
                        tmp_path, capsys)
    got = sorted((c["mode"], c["partner"], c["partner_kind"]) for c in doc["cells"])
    assert got == [("infer", "human_proxy", "held_out"), ("infer", "scripted_lazy", "training"),
                   ("oracle", "scripted_lazy", "training"),        # no true id for a held-out partner
                   ("unconditional", "human_proxy", "held_out"), ("unconditional", "scripted_lazy", "training")]
    assert next(c for c in doc["cells"] if c["mode"] == "oracle")["partner_id"] == 1
    assert doc["hypotheses"] == [{"name": "scripted_onion_first", "partner_id": 0},
                                 {"name": "scripted_lazy", "partner_id": 1}]
    _check_cells(doc["cells"], 2)
    assert "| oracle | — |" in printed


def test_partner_without_manifest(tmp_path, monkeypatch):
    def missing(layout):
        raise FileNotFoundError("no training population manifest; build it with "
                                "python -m baselines.registry --layout counter_circuit --write-manifest")
    monkeypatch.setattr(registry, "training_population", missing)
    with pytest.raises(SystemExit, match="--write-manifest"):
        ablations.main(["partner", *PLAY, "--json", str(tmp_path / "x.json"), "--png", str(tmp_path / "x.png")])


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    from dizco_agent.config import DataConfig
    from dizco_agent.dataset import generate
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("shards")
    generate(DataConfig(expert="scripted_onion_first", episodes_per_partner=2, episodes_per_shard=2, horizon=40),
             out=folder, partners=["scripted_onion_first", "scripted_lazy"], progress=False)
    return folder


def test_world_model(tmp_path, capsys, shards):
    doc, printed = _run("world_model", TINY + ["--data", str(shards), "--windows", "3", "--control-windows", "2",
                                               "--sampler-steps", "2"], tmp_path, capsys)
    acc, ctl = doc["accuracy"], doc["controllability"]
    assert acc["steps"] == list(range(1, 33)) and acc["windows"] == 3 and acc["cells_per_frame"] == 20 * 8 * 5
    for curve in (acc["state_match"], acc["mismatch_cells"], acc["persistence"]["state_match"]):
        assert len(curve["mean"]) == len(curve["std"]) == 32 and curve["n"] == 3
    assert all(0 <= v <= 1 for v in acc["state_match"]["mean"])
    ego = acc["ego_first_step_wrong"]
    assert ego["n"] == 3 and 0 <= ego["moved"] <= 3
    assert all(v is None or 0 <= v <= 1 for v in (ego["when_moved"], ego["when_still"]))
    assert ctl["overall"]["n"] == 2 * 6 and ctl["true_first_action"]["n"] == 2
    assert [a["action"] for a in ctl["per_action"]] == ["NORTH", "SOUTH", "EAST", "WEST", "STAY", "INTERACT"]
    assert all(a["exact_rate"] <= a["rate"] for a in ctl["per_action"])
    assert "| conditioning first action |" in printed


def test_world_model_held_out_of_another_dataset(tmp_path, capsys, shards):
    doc, _ = _run("world_model", TINY + ["--held-out-of", str(shards), "--windows", "1", "--control-windows", "1",
                                         "--sampler-steps", "2"], tmp_path, capsys)
    assert doc["data"].startswith("held-out split of") and shards.name in doc["data"]
    assert doc["episodes_in_data"] == 2            # one of the two episodes of each partner
    with pytest.raises(SystemExit, match="not 'multi_strategy'"):
        ablations.main(["world_model", *TINY, "--layout", "multi_strategy", "--held-out-of", str(shards),
                        "--json", str(tmp_path / "x.json"), "--png", str(tmp_path / "x.png")])


def test_world_model_needs_the_dataset(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)        # no runs/<layout>/data here
    with pytest.raises(SystemExit, match="dizco data dizco"):
        ablations.main(["world_model", *TINY, "--json", str(tmp_path / "x.json"), "--png", str(tmp_path / "x.png")])


def test_realtime(tmp_path, capsys):
    doc, printed = _run("realtime", PLAY + ["--fps", "200", "--partner-mode", "unconditional",
                                            "--async-sampler-steps", "1", "--world-sampler-steps", "3"],
                          tmp_path, capsys)
    rows = {r["mode"]: r for r in doc["rows"]}
    assert set(rows) == {"async", "async_lookahead", "sync"} and doc["fps"] == 200
    for r in rows.values():
        assert r["episodes"] == 2 and r["plans"]["mean"] >= 1 and r["planner_errors"] == 0
        assert {"underruns", "underrun_rate", "stale_dropped", "latency_ms", "late_ticks", "steps_per_s"} <= r.keys()
    assert rows["sync"]["underruns"]["mean"] == 0 and rows["sync"]["stale_dropped"]["mean"] == 0
    assert rows["async"]["runtime"]["synchronous"] is False and rows["sync"]["fps"] is None
    assert rows["async_lookahead"]["runtime"]["lookahead"] is True and rows["async"]["runtime"]["lookahead"] is False
    assert all(r["runtime"]["async_sampler_steps"] == 1 for r in rows.values())   # recorded; sync ignores it
    assert doc["planner"]["world_sampler_steps"] == 3 and doc["planner"]["sampler"]["steps"] == 2
    assert "async @ 200 steps/s" in printed and "async_lookahead @ 200 steps/s" in printed


def test_realtime_on_a_virtual_clock_is_reproducible(tmp_path, capsys):
    args = PLAY + ["--partner-mode", "unconditional", "--modes", "async_lookahead", "--simulated-latency", "2"]
    runs = []
    for k in range(2):
        (tmp_path / str(k)).mkdir()
        doc, printed = _run("realtime", args, tmp_path / str(k), capsys)
        runs.append(doc["rows"][0])
    row = runs[0]
    assert doc["simulated_latency"] == 2 and row["runtime"]["simulated_latency"] == 2 and row["fps"] is None
    assert "virtual clock, plans land 2 ticks late" in printed
    # every plan lands 2 ticks after it started, so at least the first plan's ticks fall back
    assert row["underruns"]["mean"] >= 2 and row["plans"]["mean"] >= 1 and row["planner_errors"] == 0
    same = ("returns", "underruns", "stale_dropped", "plans")
    assert [runs[0][k] for k in same] == [runs[1][k] for k in same]
    with pytest.raises(SystemExit, match="--simulated-latency must be >= 1"):
        ablations.main(["realtime", *PLAY, "--simulated-latency", "0", "--json", str(tmp_path / "x.json"),
                        "--png", str(tmp_path / "x.png")])


def test_missing_models_name_the_training_command(tmp_path, monkeypatch):
    monkeypatch.setattr(ablation_common, "CHECKPOINTS", tmp_path)
    with pytest.raises(SystemExit, match="dizco_agent.train_models --layout counter_circuit --model world_model"):
        ablations.main(["search_budget", "--layout", "counter_circuit"])


def test_shipped_models_record_the_commands_of_their_checkpoints():
    import json
    models = ablation_common.load_models("counter_circuit", tiny=False, device="cpu")
    info = models.info()
    folder = ablation_common.CHECKPOINTS / "counter_circuit"
    for kind in ("world_model", "proposer", "value"):
        assert info["commands"][kind] == json.loads((folder / f"{kind}.json").read_text())["command"]
    assert info["commands"]["proposer"].startswith("python -m dizco_agent.train_models")
    assert "commands" not in ablation_common.load_models("counter_circuit", tiny=True).info()


def test_a_candidate_proposer_takes_the_shipped_ones_place_and_is_recorded(tmp_path):
    import json
    stem = ablation_common.CHECKPOINTS / "counter_circuit" / "proposer_round0"
    models = ablation_common.load_models("counter_circuit", tiny=False, device="cpu", need=("proposer",),
                                         proposer=stem)
    assert models.info()["commands"]["proposer"] == json.loads(stem.with_suffix(".json").read_text())["command"]
    assert models.info()["commands"]["proposer"] != json.loads(
        (stem.parent / "proposer.json").read_text())["command"]
    with pytest.raises(SystemExit, match="no exported proposer there"):
        ablation_common.load_models("counter_circuit", tiny=False, need=("proposer",), proposer=tmp_path / "nope")
    with pytest.raises(SystemExit, match="cannot go with --untrained-tiny"):
        ablation_common.load_models("counter_circuit", tiny=True, proposer=stem)


def test_proposer_only_policy_replans_every_plan_steps(tmp_path):
    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    from dizco_envs import overcooked_v0
    models = ablation_common.load_models("counter_circuit", tiny=True, need=("proposer",))
    cfg = PlannerConfig(plan_steps=4, sampler=SamplerConfig(steps=2))
    agent = ProposerOnlyPolicy("counter_circuit", models.proposer, cfg, RuntimeConfig(synchronous=True))
    env = overcooked_v0.parallel_env(horizon=12)
    obs, _ = env.reset(seed=0)
    actions = [agent.act(obs["player_0"])]
    for _ in range(11):
        obs, *_ = env.step({"player_0": actions[-1], "player_1": 4})
        actions.append(agent.act(obs["player_0"]))
    assert agent.runtime.stats.plans == 3 and agent.runtime.stats.underruns == 0
    assert agent.last_plan.shape == (32,) and all(0 <= a < 6 for a in actions)
    assert np.array_equal(actions[8:], agent.last_plan[:4])
    with pytest.raises(FileNotFoundError, match="--model proposer"):
        ProposerOnlyPolicy.from_pretrained("counter_circuit", root=tmp_path)
    with pytest.raises(ValueError, match="one kitchen per instance"):
        agent.act_batch(np.zeros((2, 8, 5, 26), np.float32))


def test_planner_flags_reach_the_planner_and_default_to_its_config():
    import argparse
    parser = argparse.ArgumentParser()
    ablation_common.add_common(parser, episodes=None, partners=None)
    ablation_common.add_planner(parser)
    models = ablation_common.load_models("counter_circuit", tiny=True, device="cpu")
    default = ablation_common.planner_from(parser.parse_args([]), models)
    reference = PlannerConfig()
    assert default.world_guidance == reference.world_guidance and default.reward_to_go == reference.reward_to_go
    assert default.proposer_guidance == reference.proposer_guidance
    assert default.partner_temperature == reference.partner_temperature
    cfg = ablation_common.planner_from(parser.parse_args(["--world-guidance", "2.5", "--reward-to-go", "60",
                                                          "--proposer-guidance", "1.0", "--partner-temperature",
                                                          "16"]), models)
    assert cfg.world_guidance == 2.5 and cfg.reward_to_go == 60.0 and cfg.proposer_guidance == 1.0
    assert cfg.partner_temperature == 16.0 and not cfg.reward_to_go_scaled
    assert ablation_common.planner_from(parser.parse_args(["--reward-to-go-scaled"]), models).reward_to_go_scaled
    assert not default.common_noise and default.candidate_rtg_scales == reference.candidate_rtg_scales == ()
    sampling = ablation_common.planner_from(parser.parse_args(["--common-noise", "--candidate-rtg-scales", "1", "1.25",
                                                               "0.75", "1.5", "0.5"]), models)
    assert sampling.common_noise and sampling.candidate_rtg_scales == (1.0, 1.25, 0.75, 1.5, 0.5)
    assert default.proposer_temperature == reference.proposer_temperature == 1.0
    assert ablation_common.planner_from(parser.parse_args(["--proposer-temperature", "0.5"]),
                                        models).proposer_temperature == 0.5
    # ... and on to the inference of the agent a cell builds
    hyps = tuple(registry.training_population("counter_circuit")[:2])
    agent = ablation_common.build_agent(models, "counter_circuit", ablation_common.Variant(cfg, hypotheses=hyps),
                                        steps=20, seed=0)
    assert agent.partner_inference.cfg.temperature == 16.0
