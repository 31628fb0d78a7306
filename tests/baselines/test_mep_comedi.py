"""MEP's population-entropy bonus and prioritized sampling; CoMeDi's mixed cross-play env."""
from __future__ import annotations

import numpy as np
import pytest

from baselines.comedi import CrossPlayMinVecEnv
from baselines.mep import PopulationEntropyBonus, PrioritizedPartner
from dizco_envs.overcooked.observations import ObsType
from dizco_envs.sb3_vec import SelfPlayVecEnv


class _Fixed:
    """A stub member: always the same action, with known action probabilities."""

    obs_type = ObsType.LOSSLESS
    stateless = True

    def __init__(self, action: int, p: float = 0.5):
        self.action, self.p, self.name = action, p, f"fixed{action}"

    def reset(self):
        pass

    def probs(self, obs):
        out = np.full((len(obs), 6), (1 - self.p) / 5)
        out[:, self.action] = self.p
        return out

    def act_batch(self, obs):
        return np.full(len(obs), self.action)


def test_entropy_bonus_is_minus_log_of_the_population_mean():
    env = PopulationEntropyBonus(SelfPlayVecEnv(2, horizon=10, shaped_coef=0.0), [_Fixed(4, 0.5), _Fixed(0, 0.9)],
                                 alpha=1.0)
    env.reset()
    _, rewards, _, _ = env.step(np.full(4, 4))   # STAY: probabilities 0.5 and 0.02 -> mean 0.26
    np.testing.assert_allclose(rewards, -np.log(0.26), rtol=1e-5)


def test_ramped_entropy_bonus_grows_as_the_shaping_anneals_out():
    members = [_Fixed(4, 0.5), _Fixed(0, 0.9)]
    env = PopulationEntropyBonus(SelfPlayVecEnv(2, horizon=10, shaped_coef=1.0), members, alpha=1.0, ramp=True)
    env.reset()
    _, rewards, _, _ = env.step(np.full(4, 4))   # STAY gets no shaped reward: the bonus alone
    np.testing.assert_allclose(rewards, 0.0, atol=1e-7)   # full shaping: no bonus yet
    env.set_attr("shaped_coef", 0.25)
    _, rewards, _, _ = env.step(np.full(4, 4))
    np.testing.assert_allclose(rewards, 0.75 * -np.log(0.26), rtol=1e-5)
    env.set_attr("shaped_coef", 0.0)
    _, rewards, _, _ = env.step(np.full(4, 4))
    np.testing.assert_allclose(rewards, -np.log(0.26), rtol=1e-5)


def test_prioritized_sampling_favours_the_partner_scored_worst_with():
    pop = PrioritizedPartner([_Fixed(0), _Fixed(1), _Fixed(2)], num_kitchens=3, seed=0, beta=3.0)
    pop.assignment[:] = [0, 1, 2]
    pop.record(np.array([100.0, 20.0, 60.0]), np.array([True, True, True]))
    w = pop.update_weights()
    assert w.argmax() == 1 and w.argmin() == 0
    np.testing.assert_allclose(w, np.array([1, 27, 8]) / 36)


def test_crossplay_min_env_rewards_and_slots():
    env = CrossPlayMinVecEnv(8, [_Fixed(5)], horizon=30, xp_frac=0.25, mp_frac=0.25, xp_coef=0.5, shaped_coef=0.0)
    assert (env.n_sp, env.n_xp, env.n_mp) == (4, 2, 2) and env.num_envs == 12
    obs = env.reset()
    assert obs.shape == (12, 8, 5, 26)
    seats = env.seats.copy()
    # Put a ready soup in the hands of every cross-play learner, facing the window: it delivers.
    s = env.kitchens.state
    layout = env.kitchens.layout
    for i, k in enumerate(env.others[: env.n_xp]):
        p = env.seats[i]
        s.pos[k, p], s.facing[k, p] = layout.cell(6, 2), 2
        s.pos[k, 1 - p] = layout.cell(1, 1)
        s.held[k, p], s.held_ings[k, p], s.held_tick[k, p] = 4, 1, 20
    actions = np.full(12, 4)
    actions[8:10] = 5   # the cross-play learner slots interact
    _, rewards, dones, _ = env.step(actions)
    np.testing.assert_allclose(rewards[8:10], -10.0)   # -0.5 x 20: a shared success is penalised
    assert not dones.any()
    for _ in range(29):
        _, _, dones, infos = env.step(np.full(12, 4))
    assert dones.all() and all("terminal_observation" in i for i in infos)
    np.testing.assert_array_equal(env.seats, 1 - seats)


def test_first_member_is_plain_selfplay():
    env = CrossPlayMinVecEnv(4, [], horizon=10)
    assert (env.n_sp, env.n_xp, env.n_mp) == (4, 0, 0) and env.num_envs == 8
    env.reset()
    _, rewards, dones, _ = env.step(np.full(8, 4))
    assert rewards.shape == (8,)


def test_a_member_trains_against_the_members_before_it_only():
    """Rebuilding member k with later members already shipped must not put them in its objective
    (the shipped checkpoints include all five CoMeDi members and three MEP members)."""
    from baselines.ppo import PPOConfig, make_env
    from baselines.populations import member_index, pool_names
    assert pool_names("comedi_members", "counter_circuit", before="comedi_s2") == ["comedi_s0", "comedi_s1"]
    assert pool_names("comedi_members", "counter_circuit", before="comedi_s0") == []
    assert pool_names("mep_members", "multi_strategy", before="mep_s1") == ["mep_s0"]
    assert "comedi_s4" in pool_names("comedi_members", "counter_circuit")
    assert member_index("comedi_s12") == 12
    with pytest.raises(ValueError, match="not a population member name"):
        member_index("comedi")
    first = make_env(PPOConfig(layout="counter_circuit", name="comedi_s0", xp_min_pool="comedi_members",
                               num_kitchens=8))
    assert first.partner is None and first.n_xp == first.n_mp == 0   # member 0: plain self-play


def test_joint_mep_members_learn_together_against_each_others_last_round(ppo_dirs, monkeypatch):
    """MEP trained jointly: each round a member's bonus is against its peers' snapshots of the round
    before, every member's command rebuilds the whole population, and a rerun trains nothing."""
    import json
    from dataclasses import replace

    import torch

    from baselines import mep_joint, ppo
    from baselines.neural import load_actor
    tmp_path = ppo_dirs
    cfg = ppo.PPOConfig(name="mepj_s1", seed=7, total_steps=240, round_steps=80, num_kitchens=2, n_steps=20,
                        batch_size=40, hidden=(16,), snapshots=(1.0,), checkpoint_every=10**9,
                        entropy_peers=("mepj_s0", "mepj_s1"))
    assert [(m.name, m.seed) for m in mep_joint.group(cfg)] == [("mepj_s0", 6), ("mepj_s1", 7)]
    seen: list[tuple[str, list[float]]] = []          # (member, its peers' first-layer weight sums)
    real_make_env = ppo.make_env

    def spy(c, entropy_members=None):
        seen.append((c.name, [float(next(m.actor.parameters()).detach().sum()) for m in entropy_members]))
        return real_make_env(c, entropy_members)
    monkeypatch.setattr(ppo, "make_env", spy)
    stem = ppo.train(cfg)
    assert stem == tmp_path / "checkpoints" / "counter_circuit" / "mepj_s1"
    # Init pass (no peers) and then three rounds per member, in order.
    assert [name for name, _ in seen] == ["mepj_s0", "mepj_s1"] * 4
    assert all(w == [] for _, w in seen[:2])
    for i, (name, w) in enumerate(seen[2:]):
        r = i // 2
        other = "mepj_s1" if name == "mepj_s0" else "mepj_s0"
        actor, _ = load_actor(tmp_path / "runs" / "counter_circuit" / other / f"peer_{r}")
        assert w == [float(next(actor.parameters()).sum())]    # the peer as it was after round r - 1
    snapshots = [load_actor(tmp_path / "runs" / "counter_circuit" / "mepj_s0" / f"peer_{r}")[0] for r in range(4)]
    assert not torch.equal(snapshots[0].head.weight, snapshots[3].head.weight)    # it learnt between rounds
    for name in ("mepj_s0", "mepj_s1"):
        meta = json.loads((tmp_path / "checkpoints" / "counter_circuit" / f"{name}.json").read_text())
        assert meta["stats"]["timesteps"] >= 240 and "--entropy-peers mepj_s0 mepj_s1" in meta["command"]
        assert meta["config"]["entropy_peers"] == ["mepj_s0", "mepj_s1"]
    seen.clear()
    ppo.train(mep_joint.group(cfg)[0])          # member 0's command: the population is trained already
    assert seen == []
    with pytest.raises(ValueError, match="must include the member itself"):
        mep_joint.group(replace(cfg, name="mepj_s2"))
    with pytest.raises(ValueError, match="trains through baselines.mep_joint"):
        real_make_env(cfg)
