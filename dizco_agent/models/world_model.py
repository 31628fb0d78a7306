"""G(s_{t+1..t+H} | s_t, a_ego, partner id): the partner-conditioned diffusion world model.

A future is H = 32 frames of the 20 dynamic lossless channels (the 6 static map channels are
fixed per layout and copied in by ``decode_planes``). The denoiser is a conv net over the grid
(``GridNet``): the H noisy frames are stacked along channels (H x 20 = 640 planes), next to the
current state's 26 planes and the H ego actions, each embedded to ``action_embed`` numbers and
broadcast over the grid, so a cell sees what is on it now, what the plan does and its
neighbourhood. The noise level, a global embedding of the state and the partner identity enter
through the FiLM vector. With ``cfg.path_planes`` the plan also comes as H planes of the ego's
dead-reckoned path (``plan_path.py``), which the broadcast embeddings leave the net to work out.

Two further choices make it accurate:

- Diffusion runs on the *change* from the current state, x - s_t (normalised, s_t's dynamic
  planes broadcast over H): most planes persist over 32 steps, so the target is sparse and
  near zero-mean, and the network only has to produce what moves. ``sample`` adds s_t back.
- A per-channel gain on the noisy input, predicted from the FiLM vector, lets the network learn
  its own c_skip per channel and noise level - down to zero where the conditions pin the
  future down.

Classifier-free guidance (paper eq. 2-3): the action plan (as a whole) and the partner id are
each dropped with ``cond_dropout`` during training - a dropped plan is the learned null action
id 6 at every step, a dropped partner the id ``num_partners`` - so ``sample`` can compose
guidance over [actions, partner] with all variants in one batched forward.

Shape glossary (B = batch, e.g. I x J imagined futures; H = horizon; C_dyn = 20; W x Hg grid):

- state     (B, W, Hg, 26)           current lossless planes, ego first, raw integers
- future    (B, H, C_dyn, W, Hg)     raw dynamic planes of s_{t+1..t+H} (the dataset's layout)
- x         (B, H, C_dyn, W, Hg)     normalised future (~[-1, 1]); the sampler works on x - s_t
- actions   (B, H) int in 0..5       ego plan; 6 (``NULL_ACTION``) = dropped
- partner   (B,) int                 in [0, num_partners); num_partners = dropped
- decoded   (B, H, W, Hg, 26)        integer-valued planes with the static channels inserted
"""
from __future__ import annotations

from typing import Iterable, Mapping

import torch
from torch import Tensor, nn

from dizco_agent.config import DYNAMIC_CHANNELS, SamplerConfig, WorldModelConfig
from dizco_envs.overcooked.constants import NUM_ACTIONS
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS, base_planes

from .diffusion import EDM, Condition, drop_ids, guided, sample
from .grid_net import GridNet
from .nets import as_tensor, NoiseEmbedding, Normalizer, StateEncoder
from .plan_path import ego_moves, plan_path_planes

NULL_ACTION = NUM_ACTIONS      # the learned "no plan given" action id
GUIDED_CONDITIONS = ("actions", "partner")



class WorldModel(nn.Module):
    """Denoiser D(x; sigma | state, actions, partner) over futures, with its sampler and decoder."""

    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        self.cfg = cfg
        layout = load_layout(cfg.layout)
        self.width, self.height = layout.width, layout.height
        self.dynamic = list(DYNAMIC_CHANNELS)
        self.frame_shape = (len(self.dynamic), self.width, self.height)
        self.edm = EDM(cfg.sigma_data, p_mean=cfg.log_sigma_mean, p_std=cfg.log_sigma_std)
        self.normalizer = Normalizer(NUM_CHANNELS)
        # The layout's static planes (W, Hg, 26): derived from the layout, so not saved.
        static = torch.from_numpy(base_planes(layout).reshape(self.width, self.height, NUM_CHANNELS).copy())
        self.register_buffer("static_planes", static, persistent=False)

        self.action_embed = nn.Embedding(NUM_ACTIONS + 1, cfg.action_embed)
        self.partner_embed = nn.Embedding(cfg.num_partners + 1, cfg.cond_dim)
        self.state_encoder = StateEncoder(self.width, self.height, cfg.cond_dim)
        self.noise_embed = NoiseEmbedding(cfg.cond_dim)
        in_ch = cfg.horizon * len(self.dynamic) + NUM_CHANNELS + cfg.horizon * cfg.action_embed
        if cfg.path_planes:                                              # + the plan's ego path
            in_ch += cfg.horizon
            self.register_buffer("moves", ego_moves(layout), persistent=False)
        self.grid_net = GridNet(in_ch, cfg.horizon * len(self.dynamic), cfg.cond_dim, cfg.hidden_channels,
                                cfg.blocks)
        self.input_gain = nn.Linear(cfg.cond_dim, len(self.dynamic))     # starts at 0: plain EDM
        nn.init.zeros_(self.input_gain.weight)
        nn.init.zeros_(self.input_gain.bias)

    @property
    def device(self) -> torch.device:
        return self.normalizer.lo.device

    # ------------------------------------------------------------ data normalisation

    @torch.no_grad()
    def fit_normalizer(self, batches: Iterable[Mapping[str, Tensor]]) -> None:
        """Per-channel ranges of the states and futures in ``batches`` (chunks of training windows)."""
        lo = torch.full((NUM_CHANNELS,), float("inf"), device=self.device)
        hi = torch.full((NUM_CHANNELS,), float("-inf"), device=self.device)
        for batch in batches:
            state, future = batch["state"].to(self.device).float(), batch["future"].to(self.device).float()
            lo, hi = torch.minimum(lo, state.amin((0, 1, 2))), torch.maximum(hi, state.amax((0, 1, 2)))
            lo[self.dynamic] = torch.minimum(lo[self.dynamic], future.amin((0, 1, 3, 4)))
            hi[self.dynamic] = torch.maximum(hi[self.dynamic], future.amax((0, 1, 3, 4)))
        if not torch.isfinite(lo).all():
            raise ValueError("fit_normalizer needs at least one batch")
        self.normalizer.set_range(lo, hi)

    def normalize_future(self, future: Tensor) -> Tensor:
        return self.normalizer.normalize(future, self.dynamic, channel_dim=2)

    def current_frame(self, state: Tensor) -> Tensor:
        """(B, W, Hg, 26) raw -> (B, 1, C_dyn, W, Hg): s_t's normalised dynamic planes, the origin of x."""
        s = self.normalizer.normalize(as_tensor(state, torch.float32, self.device))[..., self.dynamic]
        return s.permute(0, 3, 1, 2).unsqueeze(1)

    def decode_planes(self, x: Tensor) -> Tensor:
        """x (B, H, C_dyn, W, Hg) normalised -> (B, H, W, Hg, 26) rounded, clamped, static inserted."""
        planes = self.normalizer.denormalize(x.float(), self.dynamic, channel_dim=2).round()
        lo = self.normalizer.lo[self.dynamic].view(-1, 1, 1)
        hi = self.normalizer.hi[self.dynamic].view(-1, 1, 1)
        planes = torch.maximum(torch.minimum(planes, hi), lo).permute(0, 1, 3, 4, 2)
        out = self.static_planes.expand(*planes.shape[:-1], NUM_CHANNELS).clone()
        out[..., self.dynamic] = planes
        return out

    # ------------------------------------------------------------ the denoiser

    def state_features(self, state) -> tuple[Tensor, Tensor]:
        """Raw (B, W, Hg, 26) -> (normalised planes channels-first (B, 26, W, Hg), global embedding (B, D))."""
        planes = self.normalizer.normalize(as_tensor(state, torch.float32, self.device))
        return planes.permute(0, 3, 1, 2), self.state_encoder(planes)

    def condition(self, state: Tensor, actions: Tensor | None, partner: Tensor | None,
                  features: tuple[Tensor, Tensor] | None = None) -> Condition:
        """Embed the conditions; None means dropped (the CFG null). ``features``: ``state_features``
        of ``state``, computed once when several variants share the state."""
        b = state.shape[0]
        dev = self.device
        planes, state_embedding = self.state_features(state) if features is None else features
        if actions is None:
            actions = torch.full((b, self.cfg.horizon), NULL_ACTION, dtype=torch.long, device=dev)
        if partner is None:
            partner = torch.full((b,), self.cfg.num_partners, dtype=torch.long, device=dev)
        actions, partner = as_tensor(actions, torch.long, dev), as_tensor(partner, torch.long, dev)
        if actions.shape != (b, self.cfg.horizon):
            raise ValueError(f"actions must be (B, H) = {(b, self.cfg.horizon)}, got {tuple(actions.shape)}")
        if partner.min() < 0 or partner.max() > self.cfg.num_partners:
            raise ValueError(f"partner ids must lie in [0, {self.cfg.num_partners}] "
                             f"({self.cfg.num_partners} = dropped)")
        cond = {"ctx": state_embedding + self.partner_embed(partner), "act": self.action_embed(actions),
                "planes": planes}
        if self.cfg.path_planes:
            cond["path"] = plan_path_planes(as_tensor(state, torch.float32, dev), actions, self.moves)
        return Condition(cond)

    def net(self, x_in: Tensor, c_noise: Tensor, cond: Condition) -> Tensor:
        """The raw EDM network F on the change x - s_t: (B, H, C_dyn, W, Hg) -> same shape."""
        b, h = x_in.shape[:2]
        acts = cond["act"].reshape(b, -1, 1, 1).expand(-1, -1, self.width, self.height)
        parts = [x_in.reshape(b, -1, self.width, self.height), cond["planes"], acts]
        if self.cfg.path_planes:
            parts.append(cond["path"])
        grid = torch.cat(parts, dim=1)
        emb = self.noise_embed(c_noise) + cond["ctx"]
        gain = self.input_gain(emb).view(b, 1, -1, 1, 1)
        return torch.addcmul(self.grid_net(grid, emb).view(b, h, *self.frame_shape), gain, x_in)

    def denoise(self, x: Tensor, sigma: Tensor, cond: Condition) -> Tensor:
        """D(x; sigma) on the change x - s_t (what the sampler integrates)."""
        return self.edm.denoise(self.net, x, sigma, cond)

    def loss(self, batch: Mapping[str, Tensor]) -> Tensor:
        """EDM loss on a batch of windows; each condition dropped independently (whole plan / id)."""
        dev = self.device
        actions = drop_ids(batch["ego_actions"].to(dev).long(), self.cfg.cond_dropout, NULL_ACTION)
        partner = drop_ids(batch["partner_id"].to(dev).long(), self.cfg.cond_dropout, self.cfg.num_partners)
        state = batch["state"].to(dev)
        cond = self.condition(state, actions, partner)
        return self.edm.loss(self.net, self.normalize_future(batch["future"].to(dev)) - self.current_frame(state), cond)

    # ------------------------------------------------------------ sampling

    @torch.no_grad()
    def sample(self, state, actions=None, partner=None, sampler_cfg: SamplerConfig = SamplerConfig(),
               guidance: Mapping[str, float] | None = None, generator: torch.Generator | None = None,
               joint: bool = False, noise: Tensor | None = None) -> Tensor:
        """Normalised futures x (B, H, C_dyn, W, Hg) for a batch (all I x J futures in one call).

        ``guidance`` None: plain conditional sampling on what is given (one forward per step).
        ``guidance`` {"actions": w_a, "partner": w_p} (any subset): composed CFG, eq. 3, over the
        named conditions - the unconditional variant drops all named ones, variant k keeps only
        condition k; conditions not named stay as given in every variant. ``joint``: the named
        conditions enter together as one condition instead (D_u + w (D_all - D_u), eq. 2; their
        weights must be equal), one forward per step at w = 1 instead of len(guidance) + 1.
        ``noise`` (B, H, C_dyn, W, Hg): the sampler's starting noise (default: drawn from
        ``generator``). Use ``decode_planes`` on the result to get integer planes.
        """
        dev = self.device
        state = as_tensor(state, torch.float32, dev)
        given = {"actions": actions, "partner": partner}
        names = list(guidance or {})
        unknown = set(names) - set(GUIDED_CONDITIONS)
        if unknown:
            raise ValueError(f"unknown guidance conditions {sorted(unknown)}; use {GUIDED_CONDITIONS}")
        if any(given[n] is None for n in names):
            raise ValueError(f"guidance over {names} needs those conditions given")
        features = self.state_features(state)

        def variant(on: str | None) -> Condition:
            kept = {n: (given[n] if (n not in names or n == on) else None) for n in GUIDED_CONDITIONS}
            return self.condition(state, kept["actions"], kept["partner"], features=features)

        weights = [float(guidance[n]) for n in names] if guidance else []
        if joint and len(names) > 1:
            if len(set(weights)) > 1:
                raise ValueError(f"joint guidance needs one weight for all of {names}, got {dict(guidance)}")
            conds = [variant(None), self.condition(state, given["actions"], given["partner"], features=features)]
            weights = weights[:1]
        else:
            conds = [variant(None)] + [variant(n) for n in names]
        shape = (state.shape[0], self.cfg.horizon, *self.frame_shape)
        change = sample(lambda x, s: guided(self.denoise, x, s, conds, weights), shape, sampler_cfg, generator, dev,
                        noise=noise)
        return self.current_frame(state) + change

    @torch.no_grad()
    def probe_sample(self) -> Tensor:
        """A fixed small sample (seeded) used to check that a weight round trip keeps outputs close."""
        g = torch.Generator(device=self.device).manual_seed(0)
        state = self.static_planes.expand(2, *self.static_planes.shape)
        actions = torch.arange(2 * self.cfg.horizon, device=self.device).view(2, -1) % NUM_ACTIONS
        return self.sample(state, actions, torch.tensor([0, self.cfg.num_partners], device=self.device),
                           SamplerConfig(steps=3), {"actions": 1.0, "partner": 1.0}, g)
