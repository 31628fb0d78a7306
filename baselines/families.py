"""One command per family of trained policies; each rebuilds its checkpoints from scratch.

    python -m baselines.families selfplay --layout counter_circuit
    python -m baselines.families fcp --layout counter_circuit      # needs the self-play family
    python -m baselines.families ppo_bc --layout counter_circuit   # needs bc_train
    python -m baselines.families expert --layout counter_circuit   # needs the training population

Runs are resumable (see ``baselines.ppo``): rerunning a family continues unfinished runs and
skips finished ones. Budgets are in learner samples; wall times on a 2-core machine at about
14,000 samples/s (self-play) are in each family's description.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from typing import Callable

from .ppo import PPOConfig, train

# Self-play seeds per layout; they are also FCP's partner pool (init/mid/final of each). Multi-
# strategy has six: with three its FCP scored 27.5 with bc_train and 17 with the human proxy, FCP
# (Strouse et al. 2021) draws its strength from many seeds, and counter circuit's FCP must stay as
# it is (it is that layout's expert's warm start).
SELFPLAY_SEEDS = {"counter_circuit": (0, 1, 2), "multi_strategy": (0, 1, 2, 3, 4, 5)}
DEFAULT_SEEDS = (0, 1, 2)              # seeds of a layout missing from a per-layout seed table
# Multi-Strategy is a smaller kitchen (6x5): its self-play return plateaus sooner.
SP_STEPS = {"counter_circuit": 8_000_000, "multi_strategy": 5_000_000}


@dataclass(frozen=True)
class Family:
    description: str
    configs: Callable[[str], list[PPOConfig]]


BASE = PPOConfig(num_kitchens=64, batch_size=6400)


def _selfplay(layout: str) -> list[PPOConfig]:
    steps = SP_STEPS.get(layout, 8_000_000)
    return [replace(BASE, layout=layout, name=f"sp_s{s}", seed=s, total_steps=steps)
            for s in SELFPLAY_SEEDS.get(layout, DEFAULT_SEEDS)]


def _warm_started(cfg: PPOConfig, init: str) -> PPOConfig:
    """``cfg`` started at the shipped actor ``init``: a policy that already cooks needs no shaped reward
    to find soups, and a lower learning rate keeps its skills while it adapts (the expert's recipe)."""
    return replace(cfg, init_from=init, shaping_frac=0.0, learning_rate=3e-4)


def _warm_started_where(cfg: PPOConfig, inits: dict[str, str]) -> PPOConfig:
    """``cfg`` warm-started at ``inits[layout]`` on the layouts that table names; from scratch elsewhere."""
    init = inits.get(cfg.layout)
    return cfg if init is None else _warm_started(cfg, init)


def _vs_pool(name: str, pool: str, steps: int | dict[str, int], seed: int = 100,
             prioritized_beta: float = 0.0) -> Callable[[str], list[PPOConfig]]:
    """One best response to ``pool``; ``steps`` is its budget, or a budget per layout;
    ``prioritized_beta`` > 0 samples the partners it does worst with more often (MEP's stage 2)."""
    def configs(layout: str) -> list[PPOConfig]:
        budget = steps[layout] if isinstance(steps, dict) else steps
        return [replace(BASE, layout=layout, name=name, seed=seed, partners=pool, total_steps=budget,
                        prioritized_beta=prioritized_beta, snapshots=(1.0,))]
    return configs


# FCP's budget: counter circuit's stays 5M (its FCP is that layout's expert's warm start); on
# multi-strategy the return with the pool was 26-49 at 5M, and MEP's best response there gained
# most from 15M.
FCP_STEPS = {"counter_circuit": 5_000_000, "multi_strategy": 15_000_000}

# GAMMA-HA's budget: its return with the VAE's partners was still rising at 5M samples (counter
# circuit 12-18, multi-strategy 49-53), so it trains 15M (multi-strategy: 93.9 over the training
# partners and 100.0 with bc_train at 15M, 51.4 and 35.0 at 5M). On counter circuit, still rising
# at 15M (57-62), a 30M run ended lower (35 with the VAE's partners; training partners 29.4 -> 23.3,
# bc_train 35.0 -> 22.5), so it stays 15M.
GAMMA_HA_STEPS = {"counter_circuit": 15_000_000, "multi_strategy": 15_000_000}
# GAMMA-HA's warm start per layout (absent: from scratch). GAMMA's cooperator trains 150M samples
# on a GPU, ours 15M: on counter circuit, from scratch, it ended at 56 with the VAE's partners and
# scored 29.4 over the training partners. Started at FCP's competent policy with the expert's
# warm-start recipe (sparse reward, learning rate 3e-4), the VAE's human-like partners adapt a
# player that already cooks: 58.5 over the training partners and 60.0 with bc_train (from scratch
# 29.4 / 35.0), so it is shipped by that rule. Needs the fcp family.
GAMMA_HA_INIT = {"counter_circuit": "fcp"}


def _gamma_ha(layout: str) -> list[PPOConfig]:
    [cfg] = _vs_pool("gamma_ha", "gamma_vae_ha", GAMMA_HA_STEPS, seed=601)(layout)
    return [_warm_started_where(cfg, GAMMA_HA_INIT)]

# Members per layout. Multi-strategy has six, not three: FCP there gained most from a pool of six
# self-play seeds instead of three, and one of the first three members learnt nothing (mep_s2 ends
# at a self-play return of 0). On counter circuit members 3-5 were trained too and all three
# learnt nothing (self-play return 0 throughout; without the bonus member 3's seed and budget reach
# 79 in self-play: the bonus is against earlier members that already cook, so it pays a newcomer for
# the actions they do not take; docs/agent_results.md), so that layout keeps three. New members are not training
# partners (the manifest lists counter circuit's members 0-2).
MEP_SEEDS = {"counter_circuit": (0, 1, 2), "multi_strategy": (0, 1, 2, 3, 4, 5)}
MEP_STEPS = 4_000_000


def _mep_population(layout: str) -> list[PPOConfig]:
    # Members are trained in order: each one's entropy bonus is against those before it.
    return [replace(BASE, layout=layout, name=f"mep_s{s}", seed=200 + s, total_steps=MEP_STEPS,
                    entropy_pool="mep_members", entropy_alpha=0.01) for s in MEP_SEEDS.get(layout, DEFAULT_SEEDS)]


# Members trained jointly from scratch (baselines.mep_joint), as MEP proper does: early on every
# member is near uniform, so the bonus is level until conventions exist. On counter circuit all four
# learn (self-play 97-156), where members trained in order lost four of six; a best response to
# their checkpoints alone (15M samples) scored 78.8 over the training partners and 70.0 with bc_train
# against the shipped one's 83.3 / 67.5 (it lost on MEP's members trained in order, which are
# training partners: 89.2 -> 75.8), so it is not shipped and the best response stays on mep_pool. One
# to both populations (mep_all_pool) scored 58.6 / 35.0: not shipped either.
MEP_JOINT_SEEDS = {"counter_circuit": (0, 1, 2, 3)}
MEP_JOINT_ROUND_STEPS = 500_000


def _mep_joint_population(layout: str) -> list[PPOConfig]:
    names = tuple(f"mep_joint_s{k}" for k in MEP_JOINT_SEEDS.get(layout, ()))
    return [replace(BASE, layout=layout, name=n, seed=210 + k, total_steps=MEP_STEPS, entropy_peers=names,
                    round_steps=MEP_JOINT_ROUND_STEPS, entropy_alpha=0.01) for k, n in enumerate(names)]


# The best response's budget: at 5M samples its return with the pool was still climbing (counter
# circuit 48, multi-strategy 26-44); at 15M (30 min on one core) it is 84 and 89.
MEP_BR_STEPS = 15_000_000
# The best response's warm start per layout (absent: from scratch). Started at FCP's policy with the
# expert's recipe (as GAMMA-HA on counter circuit), the training partners went 83.3 -> 86.4 (CC) and
# 115.0 -> 120.3 (MS), bc_train 67.5 -> 72.5 and 65.0 -> 100.0, so it is shipped by that rule.
# Needs the fcp family.
MEP_BR_INIT = {"counter_circuit": "fcp", "multi_strategy": "fcp"}


def _mep(layout: str) -> list[PPOConfig]:
    [br] = _vs_pool("mep", "mep_pool", MEP_BR_STEPS, seed=300, prioritized_beta=3.0)(layout)
    return _mep_population(layout) + _mep_joint_population(layout) + [_warm_started_where(br, MEP_BR_INIT)]


# Member k's warm start. Trained from scratch, the cross-play penalty (-0.5 x team reward with a
# competent earlier member) was learnt before cooking was: on counter circuit both later members
# settled on blocking the kitchen and scored 0 in self-play too. Members 1 and 2 therefore start at
# member 0's weights; the self-play kitchens (twice the cross-play ones) keep them cooking while
# cross-play pushes them away - but not far: cross-play with member 0 stayed at 115-130 against
# 135-160 in self-play, one convention, and the best response to them overfitted it. Members 3 and
# 4 start at the other self-play seeds' final policies, competent conventions that score about 0
# with member 0 (the self-play cross-play matrix), so the cross-play term starts satisfied and the
# mixed-play kitchens teach them to finish what the earlier members started. Needs the self-play
# family. Multi-strategy has six self-play seeds, and its five members scored 0 with bc_train: members
# 5-7 start at the other three (every seed, none picked), more conventions for the best response.
_COMEDI_FIRST_FIVE = ("", "comedi_s0", "comedi_s0", "sp_s1", "sp_s2")
COMEDI_WARM_STARTS = {"counter_circuit": _COMEDI_FIRST_FIVE,
                      "multi_strategy": _COMEDI_FIRST_FIVE + ("sp_s3", "sp_s4", "sp_s5")}
# The best response samples the members it does worst with (MEP's prioritization) for MEP's 15M
# samples: sampling the pool uniformly for 5M, its return with the pool plateaued at 30-35 on
# counter circuit from 3M on; prioritized it reaches 102 at 15M. Uniform for 15M (as FCP samples)
# was not better by the training-partner rule: counter circuit 59.5 -> 64.5 over the partners but
# bc_train 50.0 -> 37.5, multi-strategy 61.4 -> 58.3 (bc_train 0.0 -> 2.5).
COMEDI_BR_STEPS = 15_000_000
# The best response's warm start per layout (absent: from scratch). From scratch it scored 59.5 / 61.4
# over the training partners and 50.0 / 0.0 with bc_train (CC / MS): its members, all trained by
# self-play-like objectives, hold none of the human games' play, so it never met that play either.
# Started at FCP's policy with the expert's warm-start recipe (as GAMMA-HA on counter circuit), it
# keeps FCP's skill with many partners and adapts to the members: 73.3 / 112.0 and 60.0 / 77.5,
# shipped by that rule. Needs the fcp family.
COMEDI_BR_INIT = {"counter_circuit": "fcp", "multi_strategy": "fcp"}


def _comedi(layout: str) -> list[PPOConfig]:
    members = [replace(BASE, layout=layout, name=f"comedi_s{s}", seed=400 + s, total_steps=4_000_000,
                       xp_min_pool="comedi_members", xp_coef=0.5, init_from=start)
               for s, start in enumerate(COMEDI_WARM_STARTS.get(layout, _COMEDI_FIRST_FIVE))]
    [br] = _vs_pool("comedi", "comedi_pool", COMEDI_BR_STEPS, seed=500, prioritized_beta=3.0)(layout)
    return members + [_warm_started_where(br, COMEDI_BR_INIT)]


# The expert's starting policy. Trained from scratch against the 24 partners (8M samples) the
# counter-circuit expert scored 0 with 9 of them and 34 on average; started at FCP's competent
# policy and sampling the partners it does worst with (MEP's prioritization), it keeps FCP's
# skills and adapts to the rest. On multi-strategy FCP scores 0 with bc_train and the FCP-started
# expert only 12.5, so it starts at PPO_BC there (47.5 with bc_train) instead.
EXPERT_INIT = {"counter_circuit": "fcp", "multi_strategy": "ppo_bc"}


def _expert(layout: str) -> list[PPOConfig]:
    [cfg] = _vs_pool("expert", "training_population", 3_000_000, prioritized_beta=3.0)(layout)
    return [_warm_started(cfg, EXPERT_INIT.get(layout, "fcp"))]


def _counts(seeds: dict[str, tuple[int, ...]]) -> str:
    """'counter_circuit: 3, multi_strategy: 6' for a per-layout seed table (family descriptions)."""
    return ", ".join(f"{layout}: {len(s)}" for layout, s in seeds.items())


FAMILIES: dict[str, Family] = {
    "gamma": Family("GAMMA (Liang et al. 2024): best response to partners sampled from the population VAE "
                    "(z ~ N(0, I)); needs python -m baselines.gamma data / train first",
                    _vs_pool("gamma", "gamma_vae", 5_000_000, seed=600)),
    "gamma_ha": Family("GAMMA-HA: best response to the VAE fine-tuned on human train chunks (multi_strategy: "
                       "bc_train's), z from their posteriors; counter_circuit: warm-started from FCP (needs that "
                       "family); needs baselines.gamma train --ha first (multi_strategy: with --ha-stand-ins bc_train)",
                       _gamma_ha),
    "comedi": Family(f"CoMeDi-style: members ({_counts(COMEDI_WARM_STARTS)}) minimising cross-play with earlier ones "
                     "(with mixed play), then the best response to their checkpoints, warm-started from FCP "
                     "(needs that family)", _comedi),
    "mep": Family(f"MEP: members ({_counts(MEP_SEEDS)}) with the population-entropy bonus, trained in order, and "
                  f"members trained jointly ({_counts(MEP_JOINT_SEEDS)}); then the prioritized best response to the "
                  "init/mid/final checkpoints of those trained in order, warm-started from FCP (needs that "
                  "family)", _mep),
    "selfplay": Family(f"self-play seeds ({_counts(SELFPLAY_SEEDS)}) x 5-8M samples (~7-11 min each)", _selfplay),
    "fcp": Family("FCP: best response to the self-play seeds' init/mid/final checkpoints",
                  _vs_pool("fcp", "fcp_pool", FCP_STEPS)),
    "ppo_bc": Family("PPO_BC (Carroll et al. 2019): best response to bc_train",
                     _vs_pool("ppo_bc", "bc_train", 4_000_000)),
    "expert": Family("the expert cooperator: best response to the whole training population, warm-started from "
                     "FCP (multi_strategy: PPO_BC; needs that family) with prioritized partner sampling, sparse reward",
                     _expert),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("family", choices=sorted(FAMILIES))
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="train only these runs of the family (the others must be shipped already)")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes for the members of a round of a jointly trained MEP population")
    args = parser.parse_args(argv)
    configs = FAMILIES[args.family].configs(args.layout)
    if args.only:
        unknown = sorted(set(args.only) - {c.name for c in configs})
        if unknown:
            parser.error(f"--only: {', '.join(unknown)} not in family {args.family!r}; "
                         f"its runs: {', '.join(c.name for c in configs)}")
        configs = [c for c in configs if c.name in args.only]
    for cfg in configs:
        print(f"== {args.family}: {cfg.layout}/{cfg.name}")
        train(cfg, workers=args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
