"""The asynchronous runtime's knobs (paper section 4.2, appendix B) and how a flat set of DiZCo
overrides splits between them and the planner's (``dizco_agent.config.PlannerConfig``)."""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from .config import PlannerConfig


@dataclass(frozen=True)
class RuntimeConfig:
    """The asynchronous action queue (paper section 4.2, appendix B)."""

    queue_size: int = 32               # H_fixed actions at most
    # Re-plan when fewer actions than this remain. A landed plan fills the queue to async_plan_steps
    # (8): at 8 the next plan starts one tick after a plan lands, above 8 at once. At 4 each plan
    # played ~5 steps open-loop: with lookahead, vs the training partner bc_train (real-time
    # ablation, counter circuit, n = 10 over seeds 0 and 7) 38.0 at 8, 15.0 at 4 (n = 4); without
    # lookahead 20.0 at 8. With the slower planner 16 gave no gain (173 plans per episode instead
    # of 128; joint world condition, n = 8, 65.0 vs 67.5 at 8). The fast planner below lands a plan
    # in under a tick, so at 16 the agent plans every tick (400 plans per episode instead of 200).
    # On the wall clock, seeds 1000.., n = 16: counter circuit -2.5 +- 10.8, multi-strategy +16.2
    # +- 6.6, pooled +6.9 +- 6.5 (under two standard errors). Then, by a rule fixed before the
    # run, on the virtual clock at one tick (as the fast planner lands in play) on new seeds
    # 2000.. and 3000.., n = 32 per layout: counter circuit 81.9 vs 69.4 (+12.5 +- 7.2),
    # multi-strategy 68.1 vs 59.4 (+8.8 +- 5.6), pooled +10.6 +- 4.5 (n = 64, 2.4 standard
    # errors), so 16.
    replan_threshold: int = 16
    synchronous: bool = False          # True: plan in the caller's thread (offline evaluation)
    fallback_action: int = 4           # STAY when the queue is empty
    # Actions grounded per plan when asynchronous (PlannerConfig.plan_steps when synchronous). A
    # plan arrives one or two ticks after it was started and those steps are dropped, so with
    # plan_steps = 2 nearly nothing was left to play (real-time ablation: 99.9% of ticks were
    # underruns, team reward 0). It must exceed the planner latency in ticks; the paper's H_plan = 8.
    async_plan_steps: int = 8
    # Asynchronous only: plan from where the queue will have taken the ego by the time the plan
    # lands (the real engine stepped with the queued actions the planner is expected to take,
    # the partner repeating its last action), and keep those actions instead of dropping the
    # plan's first steps. Without it, a plan made for tick t is played from t + latency: its
    # first steps are dropped and the rest assume an ego that did them, which it did not.
    lookahead: bool = True
    # Asynchronous only: the planner's sampler takes this many steps (the proposer's, and the world
    # model's where async_world_sampler_steps below is None; None: PlannerConfig.sampler.steps,
    # as offline). A plan lands about two ticks after the state
    # it was made from (~260 ms in play on one thread with 4 steps, ~210 ms with 2), and with 2
    # steps the proposer's first action is the data expert's more often (held-out windows,
    # benchmarks.proposer_agreement: counter circuit 88.2% -> 91.2%, multi-strategy 87.4% ->
    # 89.6%). But with bc_train in real time (real-time ablation, --sampler-steps 2, n = 8, the
    # shipped row's seeds) counter circuit scored 37.5 +- 40.5 against 67.5 +- 34.6 with 4 steps,
    # so None by the rule fixed before the run (2 if above the shipped real-time agent on both
    # layouts; multi-strategy was not run). Offline, 2 steps: -17.5 +- 7.0 (CC), -8.8 +- 6.3 (MS).
    async_sampler_steps: int | None = None
    # Asynchronous only: the world model's sampler steps and the proposer's CFG weight on the
    # reward-to-go (None: the planner's, as offline). The real-time plan then takes ~90 ms
    # instead of ~145 (latency benchmark) and ~110 ms in play instead of ~200, so it lands within
    # a tick. With bc_train (real-time ablation, --modes async_lookahead), by a rule fixed before
    # the runs: on the virtual clock at its own one tick 77.5 / 73.8 against 4 steps and 1.5 at
    # their two ticks 57.5 / 46.2 (n = 16, paired +20.0 +- 9.7 / +27.5 +- 7.3); on the wall clock,
    # both in the same hour on new seeds (--seed 1000, n = 16 per layout), 86.2 / 61.2 against
    # 68.8 / 55.0, paired +17.5 +- 6.3 / +6.2 +- 8.3, pooled +11.9 +- 5.2 (n = 32). Offline they
    # stay 4 and 1.5 (PlannerConfig: one step lost 15.0 +- 7.6 on multi-strategy, no CFG 3.8 +-
    # 5.5 on counter circuit). The proposer-alone agent's real-time plans sample without CFG too.
    # With a plan every tick (replan_threshold 16), 2 world steps on the virtual clock, seeds 2000..
    # and 3000..: -0.9 +- 0.9 pooled (n = 64; 60 of 64 games scored the same) and p95 over a tick
    # on counter circuit (161-167 ms), so 1.
    async_world_sampler_steps: int | None = 1
    async_proposer_guidance: float | None = 1.0
    # Asynchronous semantics on a virtual clock (evaluation only, never live play): each plan is
    # made in the caller's thread and lands exactly this many ticks after it started, as a plan of
    # that latency lands in real time. The game waits for it, so a game is reproducible from its
    # seeds and does not depend on the machine's speed or load: real-time variants can then be
    # compared on many paired episodes, run side by side, where a wall-clock run needs an idle
    # machine and its n = 8 has a standard error of ~14. None: plans run in a background thread.
    simulated_latency: int | None = None

    def __post_init__(self):
        for name in ("async_sampler_steps", "async_world_sampler_steps"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name} must be None or >= 1, got {getattr(self, name)}")
        if self.async_proposer_guidance is not None and self.async_proposer_guidance < 0:
            raise ValueError(f"async_proposer_guidance must be None or >= 0, got {self.async_proposer_guidance}")
        if self.simulated_latency is not None and (self.simulated_latency < 1 or self.synchronous):
            raise ValueError(f"simulated_latency must be None or >= 1 ticks, and the runtime asynchronous; got "
                             f"simulated_latency={self.simulated_latency}, synchronous={self.synchronous}")

    @property
    def threaded(self) -> bool:
        """Whether plans (and partner inference) run in threads of their own: asynchronous on the
        wall clock. Synchronous and virtual-clock runtimes compute in the caller's thread."""
        return not self.synchronous and self.simulated_latency is None

    def planner_for(self, planner: PlannerConfig) -> PlannerConfig:
        """``planner`` as this runtime runs it: synchronous, unchanged; asynchronous, each plan
        grounds at least ``async_plan_steps`` actions (at most H), and the sampler steps, the
        world model's sampler steps and the proposer's guidance are ``async_sampler_steps``,
        ``async_world_sampler_steps`` and ``async_proposer_guidance`` where set. Every planner
        (DiZCo's search, the proposer alone) reads them from the result, so the two runtimes
        differ in one place."""
        if self.synchronous:
            return planner
        changes: dict[str, Any] = {}
        steps = min(planner.horizon, max(planner.plan_steps, self.async_plan_steps))
        if steps != planner.plan_steps:
            changes["plan_steps"] = steps
        if self.async_sampler_steps is not None:
            changes["sampler"] = replace(planner.sampler, steps=self.async_sampler_steps)
        if self.async_world_sampler_steps not in (None, planner.world_sampler_steps):
            changes["world_sampler_steps"] = self.async_world_sampler_steps
        if self.async_proposer_guidance not in (None, planner.proposer_guidance):
            changes["proposer_guidance"] = self.async_proposer_guidance
        return replace(planner, **changes) if changes else planner


def planner_and_runtime(overrides: dict[str, Any], extra: tuple[str, ...] = (),
                        what: str = "DiZCo setting") -> tuple[PlannerConfig, RuntimeConfig]:
    """Split keyword overrides into a PlannerConfig and a RuntimeConfig (``extra`` names are
    allowed and left to the caller); an unknown name is an error that lists the valid ones."""
    planner_fields = {f.name for f in fields(PlannerConfig)}
    runtime_fields = {f.name for f in fields(RuntimeConfig)}
    unknown = set(overrides) - planner_fields - runtime_fields - set(extra)
    if unknown:
        raise ValueError(f"unknown {what}(s) {sorted(unknown)}; planner: {sorted(planner_fields)}, "
                         f"runtime: {sorted(runtime_fields)}")
    planner = replace(PlannerConfig(), **{k: v for k, v in overrides.items() if k in planner_fields})
    runtime = replace(RuntimeConfig(), **{k: v for k, v in overrides.items() if k in runtime_fields})
    return planner, runtime
