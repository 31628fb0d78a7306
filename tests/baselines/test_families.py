"""The family recipes: each is a list of PPO configs trained in order; orders and warm starts matter."""
import pytest

from baselines.families import FAMILIES
from baselines.populations import POOLS

GENERATIVE = ("gamma_vae", "gamma_vae_ha")      # GAMMA's partner sources: VAEs, not pools of checkpoints


@pytest.mark.parametrize("layout", ["counter_circuit", "multi_strategy"])
def test_every_family_names_known_pools_and_earlier_warm_starts(layout):
    for family in FAMILIES.values():
        cfgs = family.configs(layout)
        names = [c.name for c in cfgs]
        assert len(set(names)) == len(names) and all(c.layout == layout for c in cfgs)
        for i, c in enumerate(cfgs):
            assert c.partners in ("", *POOLS, *GENERATIVE)
            assert c.entropy_pool in ("", *POOLS) and c.xp_min_pool in ("", *POOLS)
            if c.init_from in names:                      # warm start inside a family: trained before
                assert names.index(c.init_from) < i


def test_comedi_members_after_the_first_start_competent():
    cfgs = FAMILIES["comedi"].configs("counter_circuit")
    members = [c for c in cfgs if c.xp_min_pool]
    assert members[0].init_from == ""
    # Every later member starts at a competent policy: member 0's, or another self-play seed's
    # (a different convention), never from scratch.
    starts = [c.init_from for c in members[1:]]
    assert all(s == members[0].name or s.startswith("sp_s") for s in starts)
    assert {s for s in starts if s.startswith("sp_s")} == {"sp_s1", "sp_s2"}
    assert cfgs[-1].partners == "comedi_pool" and cfgs[-1].snapshots == (1.0,)


def test_multi_strategy_comedi_members_start_at_every_self_play_seed():
    from baselines.families import SELFPLAY_SEEDS
    members = [c for c in FAMILIES["comedi"].configs("multi_strategy") if c.xp_min_pool]
    starts = {c.init_from for c in members if c.init_from.startswith("sp_s")}
    assert starts == {f"sp_s{s}" for s in SELFPLAY_SEEDS["multi_strategy"] if s > 0}
    assert [c.seed for c in members] == [400 + k for k in range(len(members))]


def test_jointly_trained_mep_members_each_rebuild_the_whole_population():
    """Any member's recorded command trains the population: each member's config, grouped, gives
    back exactly the family's member configs."""
    from baselines.mep_joint import group
    cfgs = FAMILIES["mep"].configs("counter_circuit")
    joint = [c for c in cfgs if c.entropy_peers]
    assert len(joint) >= 3 and all(c.entropy_pool == "" for c in joint)
    for c in joint:
        assert group(c) == joint
    assert cfgs[-1].name == "mep" and cfgs.index(joint[-1]) < len(cfgs) - 1
    assert not any(c.entropy_peers for c in FAMILIES["mep"].configs("multi_strategy"))


def test_families_only_trains_the_named_runs(monkeypatch):
    from baselines import families
    trained = []
    monkeypatch.setattr(families, "train", lambda cfg, workers=1: trained.append(cfg.name))
    assert families.main(["comedi", "--layout", "multi_strategy", "--only", "comedi_s4", "comedi"]) == 0
    assert trained == ["comedi_s4", "comedi"]                  # the family's order, not the flag's
    with pytest.raises(SystemExit):
        families.main(["comedi", "--only", "comedi_s9"])


def test_expert_warm_start_per_layout():
    assert FAMILIES["expert"].configs("counter_circuit")[0].init_from == "fcp"
    assert FAMILIES["expert"].configs("multi_strategy")[0].init_from == "ppo_bc"


@pytest.mark.parametrize("layout", ["counter_circuit", "multi_strategy"])
def test_every_shipped_ppo_checkpoint_is_what_its_family_command_rebuilds(layout):
    """The family command is the rebuild recipe: a shipped actor made with another budget or seed
    (trained by hand, say) would not be reproduced by it."""
    import json

    from baselines.ppo import CHECKPOINTS, command_line
    checked = 0
    for family in FAMILIES.values():
        for cfg in family.configs(layout):
            meta = CHECKPOINTS / layout / f"{cfg.name}.json"
            if meta.exists():
                assert json.loads(meta.read_text())["command"] == command_line(cfg), cfg.name
                checked += 1
    assert checked >= 10


@pytest.mark.parametrize("family, layout", [("comedi", "counter_circuit"), ("comedi", "multi_strategy"),
                                            ("mep", "counter_circuit"), ("mep", "multi_strategy"),
                                            ("gamma_ha", "counter_circuit"), ("expert", "multi_strategy")])
def test_warm_started_best_responses_follow_the_experts_recipe(family, layout):
    best_response = FAMILIES[family].configs(layout)[-1]
    assert best_response.init_from in ("fcp", "ppo_bc")
    assert best_response.shaping_frac == 0.0 and best_response.learning_rate == 3e-4


def test_a_best_response_from_scratch_keeps_the_shaped_reward():
    [gamma_ha] = FAMILIES["gamma_ha"].configs("multi_strategy")
    assert gamma_ha.init_from == "" and gamma_ha.shaping_frac > 0
