"""A(a_{t..t+H-1} | s_{t-N..t}, reward-to-go): the diffusion action proposer.

Plans are one-hot action sequences scaled to [-1, 1] (one-hot * 2 - 1), denoised by a FiLM
temporal U-Net and decoded by argmax - with 6 actions this is simpler than analog bits and
the argmax never produces an invalid id. The history of N + 1 states is embedded state by
state with one shared encoder and concatenated (order = time, oldest first), so the proposer
can read the partner's recent motion. The reward-to-go is divided by ``rtg_scale``,
Fourier-embedded and dropped during training with ``cond_dropout`` (replaced by a learned null
vector), which makes the classifier-free guidance of eq. 2 available at sampling time.

Training noise (``log_sigma_mean`` / ``log_sigma_std``): a one-hot plan is recognisable from its
noisy copy below sigma ~ 1, where the loss can be driven down without looking at the history at
all; with EDM's image default (ln sigma ~ N(-1.2, 1.2^2)) the first proposer trained 10k steps
and still sampled the marginal action distribution (first-action match 20%, chance level).
Centering the noise at sigma ~ 1.6 puts the training where the history decides the answer.

Shape glossary (B = batch, n = samples per state, H = horizon, N = ``history``):

- history   (B, N + 1, W, Hg, 26)   raw lossless planes s_{t-N}, ..., s_t
- rtg       (B,) float              team reward still wanted (raw, e.g. 150)
- x         (B, H, 6)               one-hot * 2 - 1, the diffusion sample space
- plans     (B * n, H) int          sampled action ids, the n samples of a state contiguous
"""
from __future__ import annotations

from dataclasses import replace
from typing import Iterable, Mapping

import torch
from torch import Tensor, nn

from dizco_agent.config import ProposerConfig, SamplerConfig
from dizco_envs.overcooked.constants import NUM_ACTIONS
from dizco_envs.overcooked.layouts import load_layout
from dizco_envs.overcooked.lossless import NUM_CHANNELS

from .diffusion import EDM, Condition, drop_mask, guided, sample, weighted_mean
from .nets import as_tensor, FourierFeatures, NoiseEmbedding, Normalizer, StateEncoder, TemporalUNet



class ActionProposer(nn.Module):
    """Denoiser D(x; sigma | history, rtg) over action plans, with its sampler."""

    def __init__(self, cfg: ProposerConfig):
        super().__init__()
        self.cfg = cfg
        layout = load_layout(cfg.layout)
        self.width, self.height = layout.width, layout.height
        self.edm = EDM(cfg.sigma_data, p_mean=cfg.log_sigma_mean, p_std=cfg.log_sigma_std)
        self.normalizer = Normalizer(NUM_CHANNELS)
        self.state_encoder = StateEncoder(self.width, self.height, cfg.state_embed)
        self.history_proj = nn.Sequential(nn.Linear((cfg.history + 1) * cfg.state_embed, cfg.cond_dim), nn.SiLU(),
                                          nn.Linear(cfg.cond_dim, cfg.cond_dim))
        self.rtg_embed = nn.Sequential(FourierFeatures(cfg.cond_dim, seed=1), nn.Linear(cfg.cond_dim, cfg.cond_dim))
        self.rtg_null = nn.Parameter(torch.zeros(cfg.cond_dim))
        self.noise_embed = NoiseEmbedding(cfg.cond_dim)
        # The conditioning also enters every time step's input, not only through FiLM: with FiLM
        # alone the net learned the marginal action distribution and ignored the history.
        self.token_cond = nn.Linear(cfg.cond_dim, cfg.token_cond)
        # Auxiliary behaviour-cloning head on the history embedding (training only): its
        # cross-entropy on the next ``aux_steps`` actions makes the embedding informative within
        # a few hundred steps, long before the diffusion loss alone would shape it.
        self.aux_head = nn.Linear(cfg.cond_dim, cfg.aux_steps * NUM_ACTIONS) if cfg.aux_bc_weight else None
        self.unet = TemporalUNet(NUM_ACTIONS + cfg.token_cond, NUM_ACTIONS, cfg.cond_dim, cfg.base_channels,
                                 tuple(cfg.channel_mults), cfg.blocks_per_level)

    @property
    def device(self) -> torch.device:
        return self.normalizer.lo.device

    @torch.no_grad()
    def fit_normalizer(self, batches: Iterable[Mapping[str, Tensor]]) -> None:
        """Per-channel ranges of the history states in ``batches`` (chunks of training windows)."""
        self.normalizer.fit(b["history"] for b in batches)

    # ------------------------------------------------------------ the denoiser

    def embed_history(self, history: Tensor) -> Tensor:
        """(B, N + 1, W, Hg, 26) raw planes -> (B, cond_dim)."""
        history = as_tensor(history, torch.float32, self.device)
        b, n = history.shape[:2]
        if n != self.cfg.history + 1:
            raise ValueError(f"history must hold {self.cfg.history + 1} states, got {n}")
        per_state = self.state_encoder(self.normalizer.normalize(history.flatten(0, 1)))
        return self.history_proj(per_state.reshape(b, -1))

    def embed_rtg(self, rtg: Tensor | None, batch: int, dropped: Tensor | None = None) -> Tensor:
        """(B,) raw reward-to-go -> (B, cond_dim); None (or ``dropped`` rows) -> the learned null."""
        null = self.rtg_null.expand(batch, -1)
        if rtg is None:
            return null
        emb = self.rtg_embed(as_tensor(rtg, torch.float32, self.device).expand(batch) / self.cfg.rtg_scale)
        return emb if dropped is None else torch.where(dropped[:, None], null, emb)

    def net(self, x_in: Tensor, c_noise: Tensor, cond: Condition) -> Tensor:
        """The raw EDM network F: (B, H, 6) -> (B, H, 6)."""
        emb = self.noise_embed(c_noise) + cond["hist"] + cond["rtg"]
        per_step = self.token_cond(torch.nn.functional.silu(emb))[:, None].expand(-1, x_in.shape[1], -1)
        return self.unet(torch.cat([x_in, per_step], dim=-1), emb)

    def denoise(self, x: Tensor, sigma: Tensor, cond: Condition) -> Tensor:
        return self.edm.denoise(self.net, x, sigma, cond)

    def loss(self, batch: Mapping[str, Tensor]) -> Tensor:
        dev = self.device
        actions = batch["ego_actions"].to(dev).long()
        x0 = nn.functional.one_hot(actions, NUM_ACTIONS).float() * 2 - 1
        hist = self.embed_history(batch["history"].to(dev))
        dropped = drop_mask(actions.shape[0], self.cfg.cond_dropout, dev)
        rtg = self.embed_rtg(batch["rtg"].to(dev), actions.shape[0], dropped)
        # DAgger windows (dizco_agent.dagger) hold learner steps: only the expert's are targets.
        labelled = batch.get("label_mask")
        labelled = None if labelled is None or bool(labelled.all()) else labelled.to(dev).bool()
        loss = self.edm.loss(self.net, x0, Condition({"hist": hist, "rtg": rtg}),
                             weight=None if labelled is None else labelled[..., None])
        if self.aux_head is not None:
            k = self.cfg.aux_steps
            logits = self.aux_head(nn.functional.silu(hist)).view(-1, k, NUM_ACTIONS)
            ce = nn.functional.cross_entropy(logits.reshape(-1, NUM_ACTIONS), actions[:, :k].reshape(-1),
                                             reduction="none")
            ce = ce.mean() if labelled is None else weighted_mean(ce, labelled[:, :k].reshape(-1))
            loss = loss + self.cfg.aux_bc_weight * ce
        return loss

    # ------------------------------------------------------------ sampling

    @torch.no_grad()
    def sample_continuous(self, history, rtg=None, n_samples: int = 1, sampler_cfg: SamplerConfig = SamplerConfig(),
                          guidance: float | None = None, generator: torch.Generator | None = None,
                          noise: Tensor | None = None) -> Tensor:
        """(B * n, H, 6) continuous plans. ``guidance`` None: conditional on what is given (one
        forward per step); a weight w: eq. 2 on the reward-to-go, D_u + w (D_rtg - D_u).
        ``noise`` (B * n, H, 6): the sampler's starting noise instead of a draw from ``generator``."""
        hist = self.embed_history(history)
        b = hist.shape[0]
        hist = hist.repeat_interleave(n_samples, dim=0)
        if rtg is not None:
            rtg = as_tensor(rtg, torch.float32, self.device).expand(b).repeat_interleave(n_samples)
        total = b * n_samples
        cond = Condition({"hist": hist, "rtg": self.embed_rtg(rtg, total)})
        if guidance is None or rtg is None:
            conds, weights = [cond], []
        else:
            conds, weights = [Condition({"hist": hist, "rtg": self.embed_rtg(None, total)}), cond], [float(guidance)]
        shape = (total, self.cfg.horizon, NUM_ACTIONS)
        return sample(lambda x, s: guided(self.denoise, x, s, conds, weights), shape, sampler_cfg, generator,
                      self.device, noise=noise)

    @torch.no_grad()
    def sample(self, history, rtg=None, n_samples: int = 1, sampler_cfg: SamplerConfig = SamplerConfig(),
               guidance: float | None = None, generator: torch.Generator | None = None,
               noise: Tensor | None = None) -> Tensor:
        """(B * n, H) int64 action ids (argmax of the denoised one-hot plans)."""
        return self.sample_continuous(history, rtg, n_samples, sampler_cfg, guidance, generator, noise).argmax(-1)

    @torch.no_grad()
    def load_shorter_history(self, source: "ActionProposer") -> None:
        """Start from ``source``, a proposer with a shorter history and otherwise this config.

        The new, older states enter through zero columns of the history projection, so the
        widened model computes exactly what ``source`` does until training gives them weight
        (a longer-history proposer fine-tuned instead of retrained from scratch).
        """
        extra = self.cfg.history - source.cfg.history
        if extra < 0:
            raise ValueError(f"source history {source.cfg.history} is longer than this proposer's {self.cfg.history}")
        if replace(source.cfg, history=self.cfg.history, train_steps=self.cfg.train_steps) != self.cfg:
            raise ValueError(f"source config {source.cfg} differs from {self.cfg} in more than history")
        state = source.state_dict()
        key = "history_proj.0.weight"
        old = state[key]
        state[key] = torch.cat([old.new_zeros(old.shape[0], extra * self.cfg.state_embed), old], dim=1)
        self.load_state_dict(state)

    @torch.no_grad()
    def probe_sample(self) -> Tensor:
        """A fixed small sample (seeded) used to check that a weight round trip keeps outputs close."""
        g = torch.Generator(device=self.device).manual_seed(0)
        history = torch.zeros(1, self.cfg.history + 1, self.width, self.height, NUM_CHANNELS, device=self.device)
        return self.sample_continuous(history, 100.0, 2, SamplerConfig(steps=3), 1.5, g)
