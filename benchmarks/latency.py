"""Planning latency of DiZCo on this machine: one full Algorithm-1 call, end to end.

    python -m benchmarks.latency [--layout counter_circuit] [--repeats 20] [--threads 2] [--json PATH]

Each call: the proposer samples I plans, the world model imagines I x J futures of H = 32
steps in one batch (composed guidance over actions and partner), the plane reward scores their
real successors (grounded scoring, the default) and inverse dynamics grounds the best one's
executed prefix. Configs: ``realtime`` (I=5, J=2) and ``paper`` (I=10, J=5), both with the
unconditional partner (the world model's plan condition only); ``realtime_partner_composed`` and
``realtime_partner_joint`` plan with a partner condition as online partner inference gives one,
its guidance composed with the plan's (eq. 3, three denoiser variants per step) or joined with it
(``WorldConditioning.JOINT``, one); ``realtime_agent`` is the last as the asynchronous
runtime runs it (``RuntimeConfig.planner_for``: a one-step world model, no CFG on the
reward-to-go, 8 grounded actions), the plan a person playing with the agent waits for. Scoring
the partner's steps for the posterior is not in these figures: the asynchronous agent does it in
a thread of its own (``BackgroundInference``). Uses the shipped
models when present, else freshly initialised ones of the shipped configuration (latency does not
depend on the weights; said in the output). Targets on 2 CPU cores: <= 150 ms (one tick at ~6.7
steps/s) and <= 600 ms.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from baselines.config_cli import module_command
from dizco_agent.config import PlannerConfig, ProposerConfig, WorldConditioning, WorldModelConfig
from dizco_agent.policy import CHECKPOINTS, DizcoPolicy
from dizco_agent.runtime_config import RuntimeConfig
from dizco_envs import overcooked_v0
from dizco_envs.atomic_file import atomic_write_json
from dizco_envs.code_version import code_version


@dataclass(frozen=True)
class LatencyConfig:
    name: str
    num_candidates: int                 # I
    sims: int                           # J
    partner: bool = False               # plan with a partner condition (as partner inference does)
    conditioning: WorldConditioning = WorldConditioning.COMPOSED
    # The planner as the asynchronous runtime runs it (RuntimeConfig.planner_for: the real-time
    # agent's own sampler settings and its 8 grounded actions), not the offline planner's.
    as_runtime: bool = False


WARMUP_PLANS = 3
CONFIGS = (LatencyConfig("realtime", 5, 2), LatencyConfig("paper", 10, 5),
           LatencyConfig("realtime_partner_composed", 5, 2, partner=True),
           LatencyConfig("realtime_partner_joint", 5, 2, partner=True, conditioning=WorldConditioning.JOINT),
           LatencyConfig("realtime_agent", 5, 2, partner=True, conditioning=WorldConditioning.JOINT, as_runtime=True))


def _models(layout: str, shipped: bool):
    from dizco_agent.models.proposer import ActionProposer
    from dizco_agent.models.world_model import WorldModel
    if shipped:
        from dizco_agent.train import load_model
        world, _ = load_model(CHECKPOINTS / layout / "world_model", kind="world_model", layout=layout)
        proposer, _ = load_model(CHECKPOINTS / layout / "proposer", kind="proposer", layout=layout)
        return world.eval(), proposer.eval()
    return WorldModel(WorldModelConfig(layout=layout)).eval(), ActionProposer(ProposerConfig(layout=layout)).eval()


def measure(layout: str, repeats: int, seed: int = 0, world_sampler_steps: int | None = None) -> dict:
    shipped = (CHECKPOINTS / layout / "world_model.json").exists()
    world, proposer = _models(layout, shipped)
    env = overcooked_v0.parallel_env(layout=layout)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for c in CONFIGS:
        # A fixed training-partner id costs the world model what an inferred mix does (one id per row).
        cfg = replace(PlannerConfig(), num_candidates=c.num_candidates, sims_per_candidate=c.sims,
                      partner_mode="oracle" if c.partner else "unconditional", world_conditioning=c.conditioning,
                      world_sampler_steps=world_sampler_steps)
        if c.as_runtime:
            cfg = RuntimeConfig().planner_for(cfg)
        # Synchronous, so that no plan of the agent's own runs beside the one being timed.
        agent = DizcoPolicy(layout, world, proposer, cfg, RuntimeConfig(synchronous=True),
                            oracle_partner=0 if c.partner else None)
        agent.act(obs["player_0"])
        # Warm-up: the first plans of a config allocate and build the conv primitives of its
        # batch shapes; with one warm-up call the first config measured carried ~2x p95.
        for _ in range(WARMUP_PLANS):
            agent._plan((agent._state, np.stack(agent._history), agent._t))
        times = []
        for _ in range(repeats):
            a = rng.integers(6, size=2)
            obs, *_ = env.step({"player_0": int(a[0]), "player_1": int(a[1])})
            if not env.agents:
                obs, _ = env.reset()
            agent.act(obs["player_0"])
            context = (agent._state, np.stack(agent._history), agent._t)
            t0 = time.perf_counter()
            agent._plan(context)
            times.append((time.perf_counter() - t0) * 1000)
        agent.close()
        rows.append({"name": c.name, "I": c.num_candidates, "J": c.sims, "H": cfg.horizon,
                     "partner_condition": c.partner, "world_conditioning": c.conditioning.value,
                     "median_ms": float(np.median(times)),
                     "p95_ms": float(np.percentile(times, 95)), "repeats": repeats,
                     "sampler_steps": cfg.sampler.steps, "world_sampler_steps": cfg.world_sampler.steps,
                     "proposer_guidance": cfg.proposer_guidance, "plan_steps": cfg.plan_steps})
    params = {"world_model": sum(p.numel() for p in world.parameters()),
              "proposer": sum(p.numel() for p in proposer.parameters())}
    return {"layout": layout, "shipped_models": shipped, "parameters": params,
            "torch_threads": torch.get_num_threads(), "configs": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layout", default="counter_circuit")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--world-sampler-steps", type=int, default=PlannerConfig().world_sampler_steps,
                        help="the world model's sampler steps (default: the planner's)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    result = measure(args.layout, args.repeats, world_sampler_steps=args.world_sampler_steps)
    print(f"layout {result['layout']}, torch threads {result['torch_threads']}, "
          f"{'shipped' if result['shipped_models'] else 'untrained (shipped config)'} models, "
          f"parameters {result['parameters']}")
    print("| config | I | J | H | median ms | p95 ms |")
    print("|---|---|---|---|---|---|")
    for r in result["configs"]:
        print(f"| {r['name']} | {r['I']} | {r['J']} | {r['H']} | {r['median_ms']:.1f} | {r['p95_ms']:.1f} |")
    if args.json:
        command = module_command("benchmarks.latency", argv)
        atomic_write_json(args.json, {"configs": result["configs"], "command": command, "code": code_version(),
                                      **{k: v for k, v in result.items() if k != "configs"}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
