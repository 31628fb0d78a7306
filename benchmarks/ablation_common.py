"""Shared plumbing of the ablation commands (``benchmarks.ablations``): models, agents, episodes.

Why one place: every ablation must build its agents the same way as the ZSC table (one
synchronous ``DizcoPolicy`` per kitchen, both seats, fixed seeds) so that a row of one figure
means the same as a row of another; only the knob under study changes.

- ``load_models``: the shipped world model and proposer, or (``--untrained-tiny``, tests only)
  tiny freshly initialised ones, whose numbers are meaningless and flagged so in every output.
- ``Variant`` / ``build_agent``: a DiZCo agent with a given planner config and proposer
  (learned, the "go to onion" heuristic, random plans, or the proposer alone).
- ``play_cell``: ``episodes`` episodes with the agent as player_0 and as many as player_1
  against one partner; the same seeds in every cell (common random numbers across variants).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from baselines import registry
from baselines.config_cli import module_command
from baselines.evaluate import play_pair
from baselines.policy import Policy
from dizco_agent.config import PlannerConfig, ProposerConfig, ValueConfig, WorldConditioning, WorldModelConfig
from dizco_agent.policy import CHECKPOINTS, DizcoPolicy, pick_device
from dizco_agent.runtime_config import RuntimeConfig
from dizco_envs.code_version import code_version

RESULTS = Path(__file__).resolve().parent / "results"
HELD_OUT = tuple(registry.HELD_OUT)                 # human_proxy, scripted_human_like
PROPOSERS = ("learned", "go_to_onion", "random", "proposer_only")
# "engine": the true rules with a copy of the evaluation partner as the imagined partner - a
# perfect world model, the upper bound of the learned one (training partners only).
WORLD_MODELS = ("learned", "engine")
ENGINE_PARTNER_SEED = 555          # the imagined partner's seed offset from the agent's
TINY_NOTE = "UNTRAINED TINY MODELS (smoke test): these numbers say nothing about DiZCo"


@dataclass(frozen=True)
class Models:
    world: Any                 # WorldModel (eval mode) or None when not needed
    proposer: Any              # ActionProposer (eval mode) or None when not needed
    source: str                # "shipped" | "untrained-tiny"
    device: str
    value: Any = None          # ValueModel (PlannerConfig.value_steps) when shipped or tiny, else None
    # kind -> the command its checkpoint records: an experiment that puts another model in the
    # shipped one's place (a fine-tune under test) is then told apart in its JSON
    commands: dict = field(default_factory=dict)

    def info(self) -> dict:
        def count(m):
            return None if m is None else int(sum(p.numel() for p in m.parameters()))
        out = {"source": self.source, "device": self.device, "world_model_params": count(self.world),
               "proposer_params": count(self.proposer),
               "note": TINY_NOTE if self.source != "shipped" else "shipped models (dizco_agent/checkpoints)"}
        if self.commands:
            out["commands"] = dict(self.commands)
        return out


def tiny_num_partners(layout: str) -> int:
    """Ids the tiny world model must embed: the manifest's, or 4 when there is none yet."""
    try:
        return max(e.partner_id for e in registry.training_population(layout)) + 1
    except FileNotFoundError:
        return 4


def load_models(layout: str, tiny: bool, device: str = "auto",
                need: Sequence[str] = ("world_model", "proposer"), proposer: str | Path | None = None) -> Models:
    """The shipped models, or tiny untrained ones; exits naming the training command if missing.
    ``proposer``: an exported proposer's file stem to play instead of the shipped one (a candidate
    under test; the command it records goes into ``commands``, so its JSON tells it apart)."""
    from dizco_agent.models.proposer import ActionProposer
    from dizco_agent.models.value import ValueModel
    from dizco_agent.models.world_model import WorldModel
    dev = str(pick_device(device))
    if tiny and proposer is not None:
        raise SystemExit("error: --proposer names a trained proposer; it cannot go with --untrained-tiny")
    if tiny:
        torch.manual_seed(0)
        world = WorldModel(WorldModelConfig(layout=layout, num_partners=tiny_num_partners(layout), hidden_channels=16,
                                            blocks=2, cond_dim=32, action_embed=4)).to(dev).eval()
        proposer = ActionProposer(ProposerConfig(layout=layout, base_channels=16, cond_dim=32,
                                                 state_embed=16)).to(dev).eval()
        # a tiny value too, so the value_steps rules run in the smoke tests as in the real thing
        value = (ValueModel(ValueConfig(layout=layout, hidden_channels=8, blocks=1)).to(dev).eval()
                 if "world_model" in need else None)
        return Models(world if "world_model" in need else None, proposer if "proposer" in need else None,
                      "untrained-tiny", dev, value)
    from dizco_agent.train import load_model
    folder = CHECKPOINTS / layout
    loaded, commands = {}, {}
    for kind in ("world_model", "proposer"):
        if kind not in need:
            loaded[kind] = None
            continue
        if kind == "proposer" and proposer is not None:
            stem = Path(proposer)
            if not stem.with_suffix(".json").exists():
                raise SystemExit(f"error: --proposer {proposer}: no exported proposer there ({stem.name}.json missing)")
            loaded[kind], meta = load_model(stem, kind=kind, layout=layout, device=dev)
            commands[kind] = meta.get("command")
            continue
        if not (folder / f"{kind}.json").exists():
            raise SystemExit(f"error: the DiZCo {kind} for layout {layout!r} is not shipped "
                             f"(dizco_agent/checkpoints/{layout}/{kind}.json). Train it with:\n"
                             f"  dizco data dizco --layout {layout}\n"
                             f"  python -m dizco_agent.train_models --layout {layout} --model {kind}\n"
                             f"(or run with --untrained-tiny for a smoke test of this command)")
        loaded[kind], meta = load_model(folder / kind, kind=kind, layout=layout, device=dev)
        commands[kind] = meta.get("command")
    value = None
    if "world_model" in need and (folder / "value.json").exists():
        value, meta = load_model(folder / "value", kind="value", layout=layout, device=dev)
        commands["value"] = meta.get("command")
    return Models(loaded["world_model"], loaded["proposer"], "shipped", dev, value, commands)


def training_partners(layout: str) -> list[registry.PartnerEntry]:
    """The training population manifest, or exit with the command that writes it."""
    try:
        return registry.training_population(layout)
    except FileNotFoundError as e:
        raise SystemExit(f"error: {e}\n(partner inference and the true-id mode condition on these partners)") from None


@dataclass(frozen=True)
class Variant:
    """One agent configuration under study."""

    planner: PlannerConfig
    proposer: str = "learned"                       # one of PROPOSERS
    oracle_partner: int | None = None               # partner_mode "oracle": the true training id
    hypotheses: tuple = ()                          # PartnerEntry tuple for partner_mode "infer"
    world_model: str = "learned"                    # one of WORLD_MODELS
    engine_partner: str | None = None               # world_model "engine": the partner it imagines


def check_engine_partner(name: str | None) -> None:
    """The engine world model plans with a copy of its partner: that must be a training partner."""
    if name is None or name in HELD_OUT:
        raise ValueError(f"the engine world model imagines a copy of the partner, so it needs a training "
                         f"partner, not {name!r} (held out: {', '.join(HELD_OUT)})")


def build_agent(models: Models, layout: str, variant: Variant, steps: int, seed: int,
                agent: str = "player_0", runtime: RuntimeConfig = RuntimeConfig(synchronous=True)) -> Policy:
    """A fresh one-kitchen agent; the heuristic proposers replace the learned one inside the search."""
    from dizco_agent.planning.oracles import EngineImaginer, GoToOnionProposer, RandomProposer
    from dizco_agent.planning.proposer_only import ProposerOnlyPolicy
    if variant.proposer not in PROPOSERS:
        raise ValueError(f"unknown proposer {variant.proposer!r}; valid: {', '.join(PROPOSERS)}")
    if variant.world_model not in WORLD_MODELS:
        raise ValueError(f"unknown world model {variant.world_model!r}; valid: {', '.join(WORLD_MODELS)}")
    planner = replace(variant.planner, seed=seed)
    if variant.proposer == "proposer_only":
        return ProposerOnlyPolicy(layout, models.proposer, planner, runtime, agent=agent)
    inference = None
    if planner.partner_mode == "infer":
        from dizco_agent.planning.partner_inference import InferenceConfig, PartnerInference
        if not variant.hypotheses:
            raise ValueError("partner_mode 'infer' needs the training partners as hypotheses")
        inference = PartnerInference(layout, partners=list(variant.hypotheses),
                                     cfg=InferenceConfig(horizon=steps, seed=seed,
                                                         temperature=planner.partner_temperature))
    policy = DizcoPolicy(layout, models.world, models.proposer, planner, runtime, agent=agent, horizon=steps,
                         partner_inference=inference, oracle_partner=variant.oracle_partner,
                         value_model=models.value if planner.value_steps is not None else None)
    if variant.world_model == "engine":
        check_engine_partner(variant.engine_partner)
        copy = registry.load(variant.engine_partner, layout=layout, seed=seed + ENGINE_PARTNER_SEED)
        policy.imaginer = EngineImaginer(policy.layout, copy, horizon=steps)
    if variant.proposer == "go_to_onion":
        policy.proposer = GoToOnionProposer(policy.layout, planner.horizon)
    elif variant.proposer == "random":
        policy.proposer = RandomProposer(planner.horizon)
    return policy


class PerKitchen:
    """One agent instance per kitchen of a batched evaluation (each keeps its own plan and history)."""

    stateless = False

    def __init__(self, make: Callable[[int], Policy], name: str, obs_type):
        self.make, self.name, self.obs_type = make, name, obs_type
        self.agents: list[Policy] = []

    def reset(self) -> None:
        self.close()
        self.agents = []

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        while len(self.agents) < len(observations):
            self.agents.append(self.make(len(self.agents)))
        return np.array([a.act(o) for a, o in zip(self.agents, observations)])

    def close(self) -> None:
        for a in self.agents:
            a.close()


def summarize(returns: Sequence[float]) -> dict:
    r = np.asarray(returns, float)
    return {"mean": float(r.mean()) if r.size else None, "std": float(r.std()) if r.size else None,
            "episodes": int(r.size)}


def play_cell(models: Models, layout: str, variant: Variant, partner: str, episodes: int, steps: int,
              seed: int) -> dict:
    """Team reward of ``variant`` with ``partner``: ``episodes`` per seat, both seats pooled."""
    from dizco_envs.overcooked.observations import ObsType

    def player(agent_seed: int, seat: str) -> PerKitchen:
        return PerKitchen(lambda k: build_agent(models, layout, variant, steps, agent_seed * 1000 + k, agent=seat),
                          f"dizco[{variant.proposer}]", ObsType.LOSSLESS)

    first = player(seed, "player_0")
    a = play_pair(layout, first, registry.load(partner, layout=layout, agent="player_1", seed=seed + 1), episodes,
                  seed=seed, horizon=steps)
    first.close()
    second = player(seed + 2, "player_1")
    b = play_pair(layout, registry.load(partner, layout=layout, agent="player_0", seed=seed + 3), second, episodes,
                  seed=seed + 1, horizon=steps)
    second.close()
    return {**summarize(a.returns + b.returns), "returns": [float(x) for x in a.returns + b.returns],
            "as_player_0": summarize(a.returns), "as_player_1": summarize(b.returns),
            "seeds": {"agent": [seed, seed + 2], "partner": [seed + 1, seed + 3], "env": [seed, seed + 1]}}


def fmt(cell: dict | None) -> str:
    if cell is None or cell.get("mean") is None:
        return "—"
    return f"{cell['mean']:.1f} ± {cell['std']:.1f} (n={cell['episodes']})"


def add_common(parser: argparse.ArgumentParser, episodes: int | None, partners: Sequence[str] | None) -> None:
    """Arguments of every command; ``episodes`` None: the command plays no episodes."""
    parser.add_argument("--layout", default="counter_circuit")
    if episodes is not None:
        parser.add_argument("--episodes", type=int, default=episodes, help="episodes per seat and cell")
        parser.add_argument("--steps", type=int, default=400, help="steps per episode (400 as in the paper)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="default: benchmarks/results/ablation_<name>_<layout>.json")
    parser.add_argument("--png", type=Path, help="default: benchmarks/results/ablation_<name>_<layout>.png")
    parser.add_argument("--device", default="auto", help="cpu, cuda or auto")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--untrained-tiny", action="store_true",
                        help="tiny freshly initialised models instead of the shipped ones (smoke tests only)")
    parser.add_argument("--proposer", metavar="STEM",
                        help="an exported proposer's file stem to play instead of the shipped one (a candidate "
                             "under test; the command it was trained with is recorded in the JSON)")
    if partners is not None:
        parser.add_argument("--partners", nargs="+", default=list(partners), help="evaluation partners")


def add_planner(parser: argparse.ArgumentParser, partner_mode: bool = True) -> None:
    d = PlannerConfig()
    parser.add_argument("--num-candidates", type=int, default=d.num_candidates, help="I")
    parser.add_argument("--sims", type=int, default=d.sims_per_candidate, help="J")
    parser.add_argument("--plan-steps", type=int, default=d.plan_steps, help="H_plan")
    parser.add_argument("--reward-to-go", type=float, default=d.reward_to_go)
    parser.add_argument("--reward-to-go-scaled", action="store_true", default=d.reward_to_go_scaled,
                        help="ask for the reward-to-go in proportion to the episode's time left")
    parser.add_argument("--reward-shaping", type=float, default=d.reward_shaping,
                        help="weight of the potting / soup-pickup shaping term in R (0: team reward only)")
    parser.add_argument("--sampler-steps", type=int, default=d.sampler.steps)
    parser.add_argument("--proposer-guidance", type=float, default=d.proposer_guidance,
                        help="CFG weight of the proposer's reward-to-go condition (1: no guidance, one forward)")
    parser.add_argument("--world-sampler-steps", type=int, default=d.world_sampler_steps,
                        help="the world model's sampler steps (default: --sampler-steps)")
    parser.add_argument("--world-guidance", type=float, default=d.world_guidance,
                        help="CFG weight of the world model's action / partner conditions")
    parser.add_argument("--world-conditioning", default=d.world_conditioning.value,
                        choices=[m.value for m in WorldConditioning],
                        help="the plan and partner conditions composed (eq. 3) or as one joint condition")
    if partner_mode:
        parser.add_argument("--partner-mode", default=d.partner_mode, choices=("unconditional", "infer"))
    parser.add_argument("--common-noise", action="store_true", default=d.common_noise,
                        help="simulation j of every candidate starts from the same world-model noise")
    parser.add_argument("--shifted-noise", action="store_true", default=d.shifted_noise,
                        help="candidate 0 starts from the last played plan's proposer noise, shifted")
    parser.add_argument("--candidate-rtg-scales", type=float, nargs="+", default=list(d.candidate_rtg_scales),
                        metavar="S", help="candidate k asks for reward-to-go x S_k (one scale per candidate)")
    parser.add_argument("--proposer-temperature", type=float, default=d.proposer_temperature,
                        help="scale of the proposer's starting noise (< 1: plans nearer its modes)")
    parser.add_argument("--partner-temperature", type=float, default=d.partner_temperature,
                        help="partner inference's posterior temperature (> 1 hedges over several partners)")
    parser.add_argument("--unlock-steps", type=int, default=d.unlock_steps, metavar="K",
                        help="step out of a lock after K ticks of both players still side by side")
    parser.add_argument("--unlock-hold", type=int, default=d.unlock_hold, metavar="T",
                        help="after such a step, stay aside up to T ticks while the partner keeps its cell")


def planner_from(args: argparse.Namespace, models: Models, **overrides: Any) -> PlannerConfig:
    d = PlannerConfig()
    horizon = int((models.world or models.proposer).cfg.horizon)
    cfg = replace(d, num_candidates=args.num_candidates, sims_per_candidate=args.sims, plan_steps=args.plan_steps,
                  reward_to_go=args.reward_to_go, reward_to_go_scaled=args.reward_to_go_scaled,
                  reward_shaping=args.reward_shaping, horizon=horizon,
                  device=models.device, seed=args.seed,
                  sampler=replace(d.sampler, steps=args.sampler_steps),
                  world_sampler_steps=args.world_sampler_steps, proposer_guidance=args.proposer_guidance,
                  world_guidance=args.world_guidance, world_conditioning=args.world_conditioning,
                  partner_mode=getattr(args, "partner_mode", d.partner_mode),
                  partner_temperature=args.partner_temperature, common_noise=args.common_noise,
                  shifted_noise=args.shifted_noise, candidate_rtg_scales=tuple(args.candidate_rtg_scales),
                  proposer_temperature=args.proposer_temperature, unlock_steps=args.unlock_steps,
                  unlock_hold=args.unlock_hold)
    return replace(cfg, **overrides)


def hypotheses_for(layout: str, planner: PlannerConfig) -> tuple:
    return tuple(training_partners(layout)) if planner.partner_mode == "infer" else ()


def hypotheses_without(hypotheses: tuple, partner: str) -> tuple:
    """``hypotheses`` less the evaluation ``partner`` (leave-one-out): inference then meets a
    training partner as it meets a stranger, with no hypothesis that is the partner itself."""
    return tuple(h for h in hypotheses if h.name != partner)


def header(name: str, args: argparse.Namespace, models: Models, argv: Sequence[str] | None) -> dict:
    """What every ablation JSON starts with: the command and the commit it reproduces at, seeds,
    counts and which models ran."""
    return {"ablation": name, "layout": args.layout, "command": module_command("benchmarks.ablations", argv),
            "code": code_version(), "seed": args.seed, "episodes_per_seat": getattr(args, "episodes", None),
            "episode_steps": getattr(args, "steps", None), "models": models.info(),
            "torch_threads": torch.get_num_threads()}


def output_paths(name: str, args: argparse.Namespace) -> tuple[Path, Path]:
    stem = f"ablation_{name}_{args.layout}"
    return (args.json or RESULTS / f"{stem}.json", args.png or RESULTS / f"{stem}.png")


def new_figure(ncols: int = 1, width: float = 6.0, height: float = 4.0):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, ncols, figsize=(width * ncols, height), squeeze=False)
    return plt, fig, axes[0]


def save_figure(plt, fig, png: Path, result: dict) -> None:
    """Title footnote with counts and the model source, so a PNG is never read without them."""
    m = result["models"]
    fig.text(0.01, 0.01, f"{result['layout']}, seed {result['seed']}, {m['source']} models"
             + (" - smoke test, the numbers mean nothing" if m["source"] != "shipped" else ""), fontsize=7,
             color="red" if m["source"] != "shipped" else "gray")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
