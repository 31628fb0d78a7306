"""Every knob of the DiZCo agent as a frozen dataclass; the paper's values are the references.

Shape glossary (used across ``dizco_agent``; W, H = grid width, height; C = 26 lossless channels):

- state planes ``s``           (W, H, C) float32, the reference lossless encoding, ego first
- dynamic planes ``x``         (C_dyn, W, H) with C_dyn = len(DYNAMIC_CHANNELS) = 20: the
                               channels a world model generates; the 6 static map channels are
                               copied from the layout, never generated
- a future                     (H, C_dyn, W, H), H = ``horizon`` (32) steps after the current state
- an ego plan ``a``            (H,) action ids in 0..5; one-hot (H, 6) inside the proposer
- candidates / imagined        plans (I, H); futures (I, J, H, C_dyn, W, H) - all I x J in one batch
- partner id                   int in [0, num_partners); ``num_partners`` is the "dropped" id (CFG)
- reward-to-go                 float, the team reward still to come in the episode (scaled by
                               ``rtg_scale`` inside the proposer)
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

from dizco_envs.overcooked.lossless import NUM_CHANNELS, STATIC

# Channels the world model generates: everything but the static map (10-15).
DYNAMIC_CHANNELS: tuple[int, ...] = tuple(c for c in range(NUM_CHANNELS) if not (STATIC.start <= c < STATIC.stop))


@dataclass(frozen=True)
class DataConfig:
    layout: str = "counter_circuit"
    # The cooperator whose seat is the ego: any shipped policy but the held-out ones. "expert" (the
    # PPO best response to the population) made the first data; the shipped world models and
    # proposers learn from the scripted player that plays best with the training population (docs/agent_results.md).
    expert: str = "expert"
    episodes_per_partner: int = 40     # 400-step episodes of the expert with each training partner
    episodes_per_shard: int = 20
    horizon: int = 400
    seed: int = 0
    # Share of the ego's steps played by a uniformly random action instead of the expert's (the
    # expert still labels them). Why: an expert's actions follow from the state, so a world model
    # trained on its play alone can predict the future without reading the action plan (the
    # shipped ones follow a replaced first action in 28% of windows); random steps break that link.
    ego_epsilon: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.ego_epsilon <= 1.0:
            raise ValueError(f"ego_epsilon must lie in [0, 1], got {self.ego_epsilon}")


@dataclass(frozen=True)
class WorldModelConfig:
    """G(s_{t+1..t+H} | s_t, a_ego_{t..t+H-1}, partner id): a denoiser over H future frames."""

    layout: str = "counter_circuit"
    horizon: int = 32                  # H_fixed in the paper
    num_partners: int = 27             # set from the training manifest; index num_partners = dropped
    hidden_channels: int = 64          # width of the grid net (see models/grid_net.py)
    blocks: int = 6                    # FiLM residual blocks of 2 3x3 convs: 12 convs cover the 8 x 5 grid
    cond_dim: int = 256                # width of the FiLM vector: noise + state + partner embeddings
    action_embed: int = 4              # per-step ego action embedding; H of them become input planes
    # Also give the plan as H planes of the ego's dead-reckoned path (models/plan_path.py). Off in
    # the shipped models, which predate it.
    path_planes: bool = False
    cond_dropout: float = 0.1          # classifier-free guidance dropout of each condition
    sigma_data: float = 0.25           # EDM preconditioning: the std of the change x - s_t (measured: 0.23)
    # Training noise levels, ln sigma ~ N(mean, std^2). EDM's image default (-1.2) puts most samples
    # where the noisy input alone gives the answer; the conditions (state, plan) only decide the
    # outcome at sigma >~ sigma_data, so the mass sits there.
    log_sigma_mean: float = -0.6
    log_sigma_std: float = 1.2
    lr: float = 1e-3                   # few CPU steps: as high as trains stably (grad clip 1.0)
    batch_size: int = 64
    train_steps: int = 20_000
    seed: int = 0


@dataclass(frozen=True)
class ValueConfig:
    """V(s): the shaped team return the data's players earned in the ``horizon`` steps after s."""

    layout: str = "counter_circuit"
    horizon: int = 32                  # steps of return after s (the data windows' H)
    # R's shaping weight in the target (potting, soup pick-up; planning/reward.py), as the
    # planner's default R, so V is in the units the search sums
    shaping_weight: float = 1.0
    hidden_channels: int = 64
    blocks: int = 4
    lr: float = 1e-3
    batch_size: int = 128
    train_steps: int = 4000
    seed: int = 0


@dataclass(frozen=True)
class ProposerConfig:
    """A(a_{t..t+H-1} | s_{t-N..t}, reward-to-go): a denoiser over H-step ego action sequences."""

    layout: str = "counter_circuit"
    horizon: int = 32
    history: int = 4                   # N past states besides the current one
    base_channels: int = 64
    channel_mults: tuple[int, ...] = (1, 2)   # 2 levels: at batch 10 the net is op-overhead bound
    blocks_per_level: int = 1          # FiLM residual blocks per U-Net level (CPU latency budget)
    cond_dim: int = 128                # width of the FiLM vector: noise + history + reward-to-go
    state_embed: int = 64              # per-state embedding of the history (N + 1 states, concatenated)
    token_cond: int = 32               # the conditioning vector, projected, joins every step's input
    aux_bc_weight: float = 1.0         # auxiliary next-actions cross-entropy on the history embedding
    aux_steps: int = 8
    cond_dropout: float = 0.1
    rtg_scale: float = 100.0           # reward-to-go is divided by this before embedding
    sigma_data: float = 0.5
    # ln sigma ~ N(mean, std^2) in training: a one-hot plan is recognisable from its noisy copy
    # below sigma ~ 1, so that is where the history and reward-to-go must carry the sample.
    log_sigma_mean: float = 0.5
    log_sigma_std: float = 1.0
    lr: float = 1e-3
    batch_size: int = 64
    train_steps: int = 20_000
    seed: int = 0


@dataclass(frozen=True)
class SamplerConfig:
    # Few-step EDM (Euler / Heun) sampler. The planner's proposer, with bc_train, n = 16, a plan
    # every step (search-rule ablation, the default's seeds): 2 steps -17.5 +- 7.0 (counter
    # circuit) / -8.8 +- 6.3 (multi-strategy) paired against 4; 8 steps (the world model kept at 4)
    # -6.2 +- 9.4 / -8.8 +- 10.6. So 4.
    steps: int = 4
    sigma_min: float = 0.002
    sigma_max: float = 80.0
    rho: float = 7.0
    solver: str = "euler"              # "euler" (1 denoiser call per step) or "heun" (2, last step 1)
    bf16: bool = False                 # bf16 autocast of the denoiser net (~1.3x faster on AMX CPUs)


class Aggregate(str, Enum):
    """How a candidate plan's J imagined returns rank it (``planning.search.choose``)."""

    MAX = "max"        # paper Algorithm 1: the best of all I x J trajectories
    MEAN = "mean"      # the best mean over a candidate's J futures


class PartnerMode(str, Enum):
    """Which partner condition the world model imagines with (``DizcoPolicy``)."""

    UNCONDITIONAL = "unconditional"   # the dropped id: CFG's null condition, any partner
    INFER = "infer"                   # a posterior over the training partners' ids from the recent play
    ORACLE = "oracle"                 # the true training partner's id (evaluation with training partners)


class WorldConditioning(str, Enum):
    """How the world model's plan and partner conditions enter its guidance (``DizcoPolicy``)."""

    # Paper eq. 3: D_u + w (D_plan - D_u) + w (D_partner - D_u), three denoiser variants per step.
    COMPOSED = "composed"
    # Both conditions as one: D_u + w (D_plan,partner - D_u); at w = 1 the plain conditional
    # model, one variant per step. The model is trained with each condition dropped
    # independently, so it knows the pair; the composition assumes they act independently.
    JOINT = "joint"


@dataclass(frozen=True)
class PlannerConfig:
    """Algorithm 1's knobs. Paper (offline): I=10, J=5; real time: I=5, J=2; H=32, H_plan=8, rtg=150.
    Ours differ from the paper's where a comment says why (H_plan, reward_to_go, grounding_margin)."""

    num_candidates: int = 5            # I
    # J. With bc_train, J = 1 (search-rule ablation --sims 1, n = 16): counter circuit 95.0 vs 93.8
    # (paired +1.2 +- 2.9), multi-strategy 86.2 vs 91.2 (-5.0 +- 9.6); in real time (n = 8) 52.5 vs
    # 67.5 and 25.0 vs 35.0, so 2 in both runtimes by the rules fixed before the runs.
    sims_per_candidate: int = 2
    horizon: int = 32                  # H_fixed
    # H_plan <= H_fixed: actions executed from the best plan before re-planning. The paper's 8 plays
    # a quarter of a second open-loop; our proposer's sequences drift from the partner within a few
    # steps. Picked with the training partner bc_train only (4 episodes per seat, counter circuit):
    # proposer alone 15 at H_plan 8, 30 at 4, 60 at 2, 67.5 at 1; full DiZCo 20 at 8, 40 at 2
    # (2 per seat); 2 was the default until grounded scoring. Synchronous play only (the
    # asynchronous runtime grounds RuntimeConfig.async_plan_steps). With grounded scoring, bc_train,
    # n = 16 (search-rule ablation): 1 beats 2, counter circuit 91.2 vs 85.0, multi-strategy 90.0 vs
    # 83.8, so it is 1 by the switch rule fixed before any proxy run, for twice the planning (a plan
    # is ~130 ms on 2 cores, inside a live tick). The previous default is the zsc row dizco_replan2.
    plan_steps: int = 1
    # The reward-to-go asked of the proposer. The paper's 150 asked the proposer trained on the
    # scripted expert's data (returns 13-214 per episode over the partners) for the play of episodes
    # with its strongest partners, in which the partner does much of the work. Picked with the
    # training partner bc_train only (proposer alone, 8 episodes per seat): counter circuit 75.0 /
    # 78.8 / 65.0 / 71.2 / 55.0 at 60 / 80 / 100 / 120 / 150, multi-strategy 58.8 / 58.8 / 60.0 /
    # 61.2 / 51.2. Under the shipped search (bc_train, n = 16, search-rule ablation --reward-to-go
    # 100, the default's seeds): counter circuit 95.0 vs 93.8 (paired +1.2 +- 7.6), multi-strategy
    # 90.0 vs 91.2 (-1.2 +- 9.4); not above on both layouts, so 80.
    reward_to_go: float = 80.0
    # Ask for the reward-to-go in proportion to the time left: reward_to_go * (T - t) / T at step
    # t of a T-step episode (``reward_to_go`` at the start), as the data's reward-to-go (the team
    # reward still to come) shrinks towards the end; a constant asks for 80 in the last 50 steps
    # (the counter circuit data: 12.1 on average still to come at t = 350, 20 at its 90th
    # percentile). With bc_train, n = 16, the default's seeds (search-rule ablation
    # --reward-to-go-scaled): counter circuit 88.8 vs 93.8 (paired -5.0 +- 8.5), multi-strategy
    # 92.5 vs 91.2 (+1.2 +- 8.1); not above on both layouts (the rule fixed before the run), so off.
    reward_to_go_scaled: bool = False
    # RewardConfig.shaping_weight of R (0: R is the team reward). With 0 no imagined future of the
    # shipped world model delivered within H = 32 (100 of 100 plans vs bc_train returned 0), so the
    # argmax always fell on candidate 0 and I, J changed nothing (search-budget ablation). Potting
    # and soup pick-ups give the search a signal. Picked with the training partner bc_train only
    # (4 episodes per seat): counter circuit 52.5 at 0, 67.5 at 1; multi-strategy 32.5 and 30.0.
    reward_shaping: float = 1.0
    # Inverse dynamics keeps the plan's own action while its successor is within this many cells
    # of the best match (0 = the paper's pure argmin; None = always the plan's action: D then only
    # infers the partner's actions along the imagined frames). With the world models trained on the
    # PPO expert's data D overrode good proposer actions with the moves of a blurred imagined frame.
    # Picked with the training partner bc_train (8 episodes per seat, the 8000 / 6000-step
    # scripted-expert proposers): counter circuit 35.0 at 3, 77.5 at None; multi-strategy 23.8 and
    # 66.2 (earlier proposer, 4 per seat: 2.5 at 0, 7.5 at 3, 10 at None). The multi-strategy world
    # model trained on the scripted expert's data narrowed the gap (61.2 at 3, 66.2 at None).
    grounding_margin: int | None = None
    # CFG weight on the proposer's reward-to-go condition. With bc_train, n = 16, a plan every step
    # (search-rule ablation, --proposer-guidance W, the default's seeds): counter circuit 90.0 at 1
    # (no guidance, one forward per step; paired -3.8 +- 5.5) and 82.5 at 2.5 (-11.2 +- 5.8) vs 93.8,
    # multi-strategy 92.5 (+1.2 +- 10.1) and 91.2 (0.0 +- 11.4) vs 91.2: neither above on both
    # layouts, the rule fixed before the runs, so 1.5.
    proposer_guidance: float = 1.5
    # CFG weight on the action / partner conditions. With bc_train, n = 16, a plan every step
    # (search-rule ablation, --world-guidance 2.0): counter circuit 98.8 vs 91.2 at 1,
    # multi-strategy 82.5 vs 90.0; not better on both layouts, so 1.
    world_guidance: float = 1.0
    # With a partner condition (partner_mode infer / oracle); unconditional sampling is one
    # variant either way. COMPOSED costs three world-model variants per sampler step: on one CPU
    # thread ~420 ms per real-time plan against ~240 ms JOINT (counter circuit, I = 5, J = 2), so
    # in real time the planner fell 3-5 ticks behind the game. With bc_train, n = 16, a plan every
    # step (search-rule ablation, --world-conditioning joint): counter circuit 93.8 vs 91.2 composed
    # (paired +2.5 +- 1.7), multi-strategy 91.2 vs 90.0 (+1.2 +- 6.4): above eq. 3 on both layouts,
    # so JOINT by the switch rule fixed before any proxy run, offline as in real time. The previous
    # offline default (eq. 3) is the zsc row dizco_composed.
    world_conditioning: WorldConditioning = WorldConditioning.JOINT
    # With bc_train left out of inference's hypotheses (it is a training partner, which no held-out
    # partner is; search-rule ablation --leave-partner-out, n = 16): counter circuit 88.8 inferred
    # vs 90.0 unconditional, multi-strategy 81.2 vs 78.8. Unconditional was to become the default
    # if above on both layouts (the rule fixed before the runs), so INFER stays.
    partner_mode: PartnerMode = PartnerMode.INFER
    # Online inference's posterior temperature (``InferenceConfig.temperature``): the summed
    # log-likelihoods of the last K partner steps are divided by it, so above 1 the posterior hedges
    # over the training partners that explain a stranger about as well instead of betting on one.
    # T = 16 forecast bc_train's next action best with bc_train left out of the hypotheses
    # (benchmarks.inference_calibration, both layouts summed; +0.038 / +0.007 nats per step over
    # T = 1), but played no better with it left out (search-rule ablation --leave-partner-out,
    # n = 16, the default's seeds): counter circuit 91.2 vs 88.8 (paired +2.5 +- 2.5),
    # multi-strategy 81.2 vs 81.2 (the same games). Not above on both layouts, so 1.
    partner_temperature: float = 1.0
    aggregate: Aggregate = Aggregate.MAX   # rank candidates by their best or mean imagined return
    # The rest of the previously chosen plan re-enters the search as a candidate that wins ties.
    warm_start: bool = False
    # Score each imagined trajectory on its real successors (the engine playing the candidate's
    # actions, the partner's read from the imagined frames) instead of on the frames (search.py;
    # False is Algorithm 1's scoring). The world model then only has to say what the partner does.
    # Switched on by a rule fixed before any proxy run (default if it beats frame scoring with the
    # training partner bc_train on both layouts): search-rule ablation, n = 16, counter circuit
    # 75.0 -> 85.0, multi-strategy 68.8 -> 83.8. About +6 ms per real-time plan.
    score_grounded: bool = True
    # With score_grounded: ground only the first k steps and score the rest on the imagined frames
    # (None: all H steps). A plan played open loop drifts from what the re-planning agent will do,
    # but the imagined tail is worse: with bc_train, n = 16, counter circuit 86.2 at k = 8, 81.2 at
    # 16, 85.0 at None; multi-strategy 76.2, 68.8, 83.8 (search-rule ablation).
    grounded_steps: int | None = None
    # With score_grounded: between trajectories tied on their real successors' return (every
    # candidate scores 0 in most plans: the tie went to candidate 0, an arbitrary proposer
    # sample), prefer the one whose imagined frames score higher. With bc_train, n = 16, a plan
    # every step (search-rule ablation, rule grounded_tiebreak): counter circuit 86.2 vs 91.2
    # without, multi-strategy 90.0 vs 90.0; so off.
    frame_tiebreak: bool = False
    # Between trajectories tied on their return (grounded by default) and on their mean over J,
    # prefer the candidate whose first action most candidates share, the proposer's mode instead
    # of its first sample: the proposer's 5 samples give the data expert's first action 88.2% (CC)
    # / 87.4% (MS) of the time, their majority vote 90.0 / 89.8 (benchmarks.proposer_agreement).
    # Re-planning every step, the first action is what is played.
    # With bc_train, n = 16, a plan every step (search-rule ablation, rule grounded_vote): counter
    # circuit 85.0 vs 91.2 without, multi-strategy 80.0 vs 90.0; so off.
    vote_tiebreak: bool = False
    # Step k of an imagined (or grounded) trajectory counts discount ** k in its return (1: the
    # paper's plain sum). Re-planning every step, only the first steps of a plan are ever played
    # and the grounded trajectories earn nearly all their reward in their first 8 steps (search
    # trace), so a discount prefers the plan that makes the same progress sooner. With bc_train,
    # n = 16, a plan every step (search-rule ablation, rule grounded_discount, 0.9): counter
    # circuit 87.5 vs 91.2 without, multi-strategy 85.0 vs 90.0; so 1.
    discount: float = 1.0
    # Add the dish and ingredient pick-up terms to R's shaping (planning/reward.py; dish 3, the
    # reference's dish reward, ingredient 1): most searches tie at 0, with no potting or soup
    # pick-up within reach of any candidate; a pick-up is the step before those. With bc_train,
    # n = 16, a plan every step (search-rule ablation, rule grounded_pickups): counter circuit
    # 87.5 vs 91.2 without, multi-strategy 80.0 vs 90.0; so off.
    pickup_shaping: bool = False
    # With score_grounded: ground only the first k steps and add the learned state value V of the
    # k-th real successor (dizco_agent/models/value.py, shipped as value.*) instead of scoring the
    # rest; None: off. A plan's later steps are never played re-planning every step, and its
    # grounded trajectory earns nearly all its reward in the first 8 steps (search trace). With
    # bc_train, n = 16, a plan every step (search-rule ablation): k = 8 (rule grounded_value)
    # counter circuit 91.2, multi-strategy 90.0, level with the default's 91.2 / 90.0; k = 4
    # (grounded_value4) 90.0 / 82.5; so off (the opt-in zsc row dizco_value has k = 8).
    value_steps: int | None = None
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    # The world model's sampler steps (None: sampler.steps, the proposer's), in both runtimes. One
    # step is as accurate as four on held-out windows for a quarter of the denoiser calls, but with
    # bc_train (--world-sampler-steps 1, n = 16): counter circuit +2.5 +- 2.5, multi-strategy
    # -15.0 +- 7.6; not within its rule on both layouts (figures: docs/agent_results.md).
    world_sampler_steps: int | None = None
    # Common random numbers in the world model: simulation j of every candidate starts from the
    # same noise (and partner id), so the I x J returns compare candidates under the same imagined
    # partner instead of under independent draws, whose luck the max over I x J rewards. With
    # bc_train, n = 16, the default's seeds (search-rule ablation --common-noise): counter circuit
    # 95.0 vs 93.8 (paired +1.2 +- 2.9), multi-strategy 91.2 vs 91.2 (0.0 +- 8.8); not above on both
    # layouts (the rule fixed before the runs), so off.
    common_noise: bool = False
    # Candidate k asks the proposer for reward_to_go * candidate_rtg_scales[k] (empty: all ask for
    # reward_to_go): candidates of different ambition from the same noise, of which the search picks
    # one. Its length must be num_candidates; a scale of 1 first keeps the default's plan 0. With
    # bc_train, n = 16 (--candidate-rtg-scales 1 1.25 0.75 1.5 0.5, i.e. 80 / 100 / 60 / 120 / 40):
    # counter circuit 90.0 vs 93.8 (paired -3.8 +- 7.6), so empty (multi-strategy was not run).
    candidate_rtg_scales: tuple[float, ...] = ()
    # Candidate 0 starts from the starting noise of the plan played last, shifted by the steps
    # played since (fresh noise for the steps past its end); the other candidates as without it.
    # Re-planning every step from fresh noise, the proposer can switch between the expert's
    # random choices from one step to the next (wait, go round); from the shifted noise the
    # sampler tends to keep the plan it was playing unless the new state argues against it. With
    # bc_train (search-rule ablation --shifted-noise), the default's seeds, n = 16: counter circuit
    # 102.5 vs 93.8 (paired +8.8 +- 6.0), multi-strategy 88.8 vs 91.2 (-2.5 +- 7.5); on seeds 1000..
    # -16.2 +- 9.5 and +5.0 +- 6.2; over both -1.2 +- 3.8 (n = 64). Off by the rules fixed before.
    shifted_noise: bool = False
    # The proposer's starting noise is scaled by this: below 1 the sampler starts nearer the middle
    # of its noise and ends nearer the modes of the expert's behaviour (low-temperature sampling),
    # so fewer candidates take the expert's rarer random steps. 1 samples as the proposer was trained.
    # With bc_train at 0.5 (--proposer-temperature 0.5), counter circuit, seeds 0.. and 1000..:
    # 80.0 vs 94.4 (paired -14.4 +- 4.3, n = 32); stopped there by a futility stop added to the
    # rule after the first block (docs/agent_results.md), so multi-strategy was not run. At 1.5, the
    # same seeds: -3.1 +- 6.1 (CC), +2.5 +- 6.1 (MS), pooled -0.3 +- 4.3 (n = 64); fails its rule.
    proposer_temperature: float = 1.0
    # Corridor locks (dizco_agent.lock_breaker): with both players still and side by side for
    # this many ticks, the ego steps to the free cell farthest from the partner instead of the
    # planned action. None: never (the paper's agent acts on its plans alone). At 6, with bc_train,
    # seeds 0.. and 1000..: -0.6 +- 4.8 (CC), +1.9 +- 3.2 (MS), pooled +0.6 +- 2.9 (n = 64); fails its rule.
    # With unlock_hold 4: +0.0 +- 5.2 (CC), +3.8 +- 3.4 (MS), pooled +1.9 +- 3.1; fails too.
    unlock_steps: int | None = None
    unlock_hold: int = 0               # ticks to stay aside after a break while the partner keeps its cell
    device: str = "auto"               # "auto" picks CUDA when present
    seed: int = 0

    def __post_init__(self):
        if self.num_candidates < 1 or self.sims_per_candidate < 1:
            raise ValueError(f"num_candidates (I) and sims_per_candidate (J) must be >= 1, got "
                             f"I={self.num_candidates}, J={self.sims_per_candidate}")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        if self.value_steps is not None and (self.value_steps < 1 or not self.score_grounded
                                             or self.grounded_steps is not None):
            raise ValueError(f"value_steps must be None or >= 1, with score_grounded and no grounded_steps; "
                             f"got value_steps={self.value_steps}, score_grounded={self.score_grounded}, "
                             f"grounded_steps={self.grounded_steps}")
        if self.grounded_steps is not None and self.grounded_steps < 1:
            raise ValueError(f"grounded_steps must be None or >= 1, got {self.grounded_steps}")
        if self.world_sampler_steps is not None and self.world_sampler_steps < 1:
            raise ValueError(f"world_sampler_steps must be None or >= 1, got {self.world_sampler_steps}")
        if self.candidate_rtg_scales and (len(self.candidate_rtg_scales) != self.num_candidates
                                          or min(self.candidate_rtg_scales) < 0):
            raise ValueError(f"candidate_rtg_scales needs num_candidates ({self.num_candidates}) scales >= 0, "
                             f"got {self.candidate_rtg_scales}")
        object.__setattr__(self, "candidate_rtg_scales", tuple(float(x) for x in self.candidate_rtg_scales))
        if self.unlock_steps is not None and self.unlock_steps < 1:
            raise ValueError(f"unlock_steps must be None or >= 1 ticks, got {self.unlock_steps}")
        if self.unlock_hold < 0:
            raise ValueError(f"unlock_hold must be >= 0 ticks, got {self.unlock_hold}")
        for name in ("partner_temperature", "proposer_temperature"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        _coerce_enum(self, "partner_mode", PartnerMode)
        _coerce_enum(self, "world_conditioning", WorldConditioning)
        if self.frame_tiebreak and self.vote_tiebreak:
            raise ValueError("frame_tiebreak and vote_tiebreak are two rules for the same ties; pick one")
        if self.shifted_noise and self.warm_start:
            raise ValueError("shifted_noise and warm_start both carry the last plan into the next search; pick one")
        _coerce_enum(self, "aggregate", Aggregate)

    def reward_to_go_at(self, t: int, episode_steps: int) -> float:
        """The reward-to-go asked of the proposer at step ``t`` of an ``episode_steps``-step episode."""
        if not self.reward_to_go_scaled:
            return self.reward_to_go
        return self.reward_to_go * max(0, episode_steps - t) / episode_steps

    @property
    def world_sampler(self) -> SamplerConfig:
        """The world model's sampler: ``sampler`` with ``world_sampler_steps`` when set."""
        if self.world_sampler_steps is None:
            return self.sampler
        return replace(self.sampler, steps=self.world_sampler_steps)


def _coerce_enum(cfg: Any, name: str, enum: type[Enum]) -> None:
    """Set the frozen field ``name`` of ``cfg`` to its ``enum`` member (a string value is accepted);
    an unknown value is an error that lists the valid ones."""
    value = getattr(cfg, name)
    try:
        object.__setattr__(cfg, name, enum(value))
    except ValueError:
        raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(m.value for m in enum)}") from None
