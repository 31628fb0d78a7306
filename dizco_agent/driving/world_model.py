"""eps(tau | s_ego, c_k): a diffusion model of the ego's future trajectory given ONE other vehicle.

Paper section 4.1, eq. 4-5. The sample is the controlled vehicle's next H decisions as the
7 Kinematics features (presence, x, y, vx, vy, cos_h, sin_h); the condition is the composite
state of the ego and one other vehicle. Trained on two-vehicle scenes, where that is the whole
scene; with N vehicles the N - 1 per-vehicle conditional estimates are composed around the
unconditional one (``sample``: D_u + sum_k w_k (D_k - D_u), eq. 5 with w_k = 1), all of them
in one batched forward through ``models.diffusion.guided``.

The denoiser is the project's EDM stack unchanged: ``models.diffusion.EDM`` preconditioning
and loss, ``models.diffusion.sample`` (few-step Euler / Heun), ``models.nets.TemporalUNet`` over
the H steps with FiLM conditioning. What is specific to driving is only the encoding:

- the future is stored relative to the ego's current position (x - x_0, y - y_0; velocities and
  heading as they are), then standardised per (step, feature) - so the network predicts
  displacements of order one rather than road positions in the hundreds of metres;
- the ego's current state is always a condition (it is s_0 in eq. 4-5, present in the
  unconditional term too); the other vehicle enters relative to the ego (dx, dy, dvx, dvy,
  its heading, presence), standardised, and is replaced by a learned null vector when
  dropped (probability ``cond_dropout`` in training: classifier-free guidance) or absent.

Shape glossary (B = batch, K = other vehicles, n = samples per state, H = horizon, F = 7):

- ego       (B, F)        raw absolute features of the controlled vehicle at t
- other(s)  (B, F) / (B, K, F)  raw absolute features of the other vehicle(s) at t
- future    (B, H, F)     raw absolute ego features at t+1 .. t+H (training target)
- x         (B, H, F)     the standardised relative future, the diffusion sample space
- sampled   (B, n, H, F)  raw absolute futures from ``sample``
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from dizco_agent.config import SamplerConfig
from dizco_agent.models.diffusion import EDM, Condition, drop_mask, guided, sample
from dizco_agent.models.nets import NoiseEmbedding, TemporalUNet

NUM_FEATURES = 7
POS, VEL = slice(1, 3), slice(3, 5)
STD_FLOOR = 1e-2                     # metres, m/s or unitless: keeps near-constant features finite


@dataclass(frozen=True)
class DrivingWorldModelConfig:
    """Defaults sized for a CPU planner; the paper's driving model (table E.1, 11.7M parameters) is
    base_channels=128, channel_mults=(1, 2, 4, 8), blocks_per_level=2 (horizon divisible by 8)."""

    horizon: int = 8                   # future decisions (1 s each) generated
    base_channels: int = 64
    channel_mults: tuple[int, ...] = (1, 2)
    blocks_per_level: int = 1
    cond_dim: int = 128                # FiLM vector: noise + ego + other-vehicle embeddings
    cond_dropout: float = 0.1          # paper table E.2
    sigma_data: float = 1.0            # the sample space is standardised
    lr: float = 1e-3                   # paper: 1e-4 for 800k steps; 1e-3 learns the rare swerves in ~3k
    batch_size: int = 64               # paper table E.2
    train_steps: int = 20_000          # paper: 800k on an L40
    seed: int = 0

    def __post_init__(self):
        if self.horizon % (2 ** (len(self.channel_mults) - 1)):
            raise ValueError(f"horizon {self.horizon} must be divisible by 2**(levels - 1) = "
                             f"{2 ** (len(self.channel_mults) - 1)} for channel_mults {self.channel_mults}")
        if not 0.0 <= self.cond_dropout < 1.0:
            raise ValueError(f"cond_dropout must be in [0, 1), got {self.cond_dropout}")


class FeatureEncoder(nn.Module):
    """Standardised features (B, F) -> (B, d): per-feature Fourier features, then a 2-layer MLP.

    Whether to swerve depends on a gap of a few metres out of a range of hundreds (the
    standardised dx of a car 10 m ahead and one 25 m ahead differ by ~0.2): fixed random
    frequencies per feature (std ``freq_std``, a seeded buffer saved with the weights) give the
    MLP that resolution from the first step, where a plain MLP needs many steps to grow it.
    """

    def __init__(self, num_features: int, d: int, per_feature: int = 16, freq_std: float = 3.0, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.register_buffer("freqs", torch.randn(num_features, per_feature // 2, generator=g) * freq_std)
        self.mlp = nn.Sequential(nn.Linear(num_features * (1 + 2 * (per_feature // 2)), d), nn.SiLU(), nn.Linear(d, d))

    def forward(self, x: Tensor) -> Tensor:
        angles = 2 * torch.pi * x[..., None] * self.freqs
        feats = torch.cat([x, angles.cos().flatten(-2), angles.sin().flatten(-2)], dim=-1)
        return self.mlp(feats)


def relative(other: Tensor, ego: Tensor) -> Tensor:
    """Other vehicle(s) (..., F) in the ego's frame: position and velocity minus the ego's."""
    rel = other.clone()
    rel[..., 1:5] = other[..., 1:5] - ego[..., 1:5]
    return rel


class DrivingWorldModel(nn.Module):
    """Denoiser D(x; sigma | ego, other) over ego futures, with its composed sampler."""

    def __init__(self, cfg: DrivingWorldModelConfig):
        super().__init__()
        self.cfg = cfg
        H, F = cfg.horizon, NUM_FEATURES
        # EDM's training noise levels, ln sigma ~ N(p_mean, p_std^2), shifted with sigma_data (the
        # EDM defaults are tuned for sigma_data = 0.5) so the high noise levels where a lane change
        # is decided are trained as often as in EDM.
        self.edm = EDM(cfg.sigma_data, p_mean=-1.2 + float(np.log(cfg.sigma_data / 0.5)))
        # Standardisation statistics (fitted on training windows, saved with the weights).
        for name, shape in (("future", (H, F)), ("ego", (F,)), ("other", (F,))):
            self.register_buffer(f"{name}_mean", torch.zeros(shape))
            self.register_buffer(f"{name}_std", torch.ones(shape))
        self.noise_embed = NoiseEmbedding(cfg.cond_dim)
        self.ego_embed = FeatureEncoder(F, cfg.cond_dim, seed=1)
        self.other_embed = FeatureEncoder(F, cfg.cond_dim, seed=2)
        self.other_null = nn.Parameter(torch.zeros(cfg.cond_dim))
        self.unet = TemporalUNet(F, F, cfg.cond_dim, cfg.base_channels, tuple(cfg.channel_mults), cfg.blocks_per_level)

    @property
    def device(self) -> torch.device:
        return self.other_null.device

    # -- encodings ----------------------------------------------------------------------------
    def _t(self, a) -> Tensor:
        return torch.as_tensor(np.asarray(a, np.float32) if not isinstance(a, Tensor) else a,
                               dtype=torch.float32, device=self.device)

    def encode_future(self, future: Tensor, ego: Tensor) -> Tensor:
        rel = future.clone()
        rel[..., POS] = future[..., POS] - ego[:, None, POS]
        return (rel - self.future_mean) / self.future_std

    def decode_future(self, x: Tensor, ego: Tensor) -> Tensor:
        out = x * self.future_std + self.future_mean
        out[..., POS] = out[..., POS] + ego[:, None, POS]
        return out

    def encode_ego(self, ego: Tensor) -> Tensor:
        return (ego - self.ego_mean) / self.ego_std

    def encode_other(self, other: Tensor, ego: Tensor) -> Tensor:
        return (relative(other, ego) - self.other_mean) / self.other_std

    @torch.no_grad()
    def fit_normalizer(self, batches: Iterable[Mapping[str, Tensor]]) -> None:
        """Per-feature mean / std of the encoded future, ego and other vehicle over ``batches``."""
        acc: dict[str, list[Tensor]] = {"future": [], "ego": [], "other": []}
        for b in batches:
            ego = self._t(b["ego"])
            fut = self._t(b["future"]).clone()
            fut[..., POS] -= ego[:, None, POS]
            acc["future"].append(fut)
            acc["ego"].append(ego)
            acc["other"].append(relative(self._t(b["other"]), ego))
        for name, parts in acc.items():
            data = torch.cat(parts)
            getattr(self, f"{name}_mean").copy_(data.mean(0))
            getattr(self, f"{name}_std").copy_(data.std(0, unbiased=False).clamp_min(STD_FLOOR))

    # -- the denoiser -------------------------------------------------------------------------
    def condition(self, ego: Tensor, other: Tensor | None) -> Condition:
        """Condition tensors for raw ``ego`` (B, F) and ``other`` (B, F); None = the unconditional variant."""
        e = self.encode_ego(ego)
        if other is None:
            return Condition({"ego": e, "other": torch.zeros_like(e), "present": torch.zeros(len(e), device=e.device)})
        return Condition({"ego": e, "other": self.encode_other(other, ego), "present": (other[:, 0] > 0.5).float()})

    def _net(self, x: Tensor, c_noise: Tensor, cond: Condition) -> Tensor:
        present = cond["present"][:, None]
        other = present * self.other_embed(cond["other"]) + (1 - present) * self.other_null
        film = self.noise_embed(c_noise) + self.ego_embed(cond["ego"]) + other
        return self.unet(x, film)

    def denoise(self, x: Tensor, sigma: Tensor, cond: Condition) -> Tensor:
        """D(x; sigma | cond): the EDM-preconditioned estimate of the clean standardised future."""
        return self.edm.denoise(self._net, x, sigma, cond)

    def loss(self, batch: Mapping[str, Tensor]) -> Tensor:
        ego, other = self._t(batch["ego"]), self._t(batch["other"])
        x0 = self.encode_future(self._t(batch["future"]), ego)
        cond = self.condition(ego, other)
        keep = ~drop_mask(len(ego), self.cfg.cond_dropout, ego.device)
        cond = Condition({**cond.tensors, "present": cond["present"] * keep.float()})
        return self.edm.loss(self._net, x0, cond)

    # -- sampling -----------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, ego, others, n: int = 1, weights: Sequence[float] | float = 1.0,
               sampler: SamplerConfig = SamplerConfig(), generator: torch.Generator | None = None) -> Tensor:
        """(B, n, H, F) raw futures for raw ``ego`` (B, F) given ``others`` (B, K, F), composed (eq. 5).

        K = 0 samples the unconditional model, K = 1 with weight 1 the plain conditional one;
        otherwise D = D_u + sum_k w_k (D_k - D_u) over the K vehicles, (K + 1) x B x n rows per
        denoiser call. ``weights``: one per vehicle, or one for all.
        """
        ego, others = self._t(ego), self._t(others)
        if ego.dim() != 2 or others.dim() != 3 or others.shape[0] != ego.shape[0]:
            raise ValueError(f"sample wants ego (B, {NUM_FEATURES}) and others (B, K, {NUM_FEATURES}), got "
                             f"{tuple(ego.shape)} and {tuple(others.shape)}")
        B, K = others.shape[:2]
        w = [float(weights)] * K if isinstance(weights, (int, float)) else [float(v) for v in weights]
        if len(w) != K:
            raise ValueError(f"{len(w)} guidance weights for {K} vehicles")
        ego_n = ego.repeat_interleave(n, dim=0)
        conds = [self.condition(ego_n, None)]
        conds += [self.condition(ego_n, others[:, k].repeat_interleave(n, dim=0)) for k in range(K)]
        x = sample(lambda x, s: guided(self.denoise, x, s, conds, w), (B * n, self.cfg.horizon, NUM_FEATURES),
                   sampler, generator=generator, device=self.device)
        return self.decode_future(x, ego_n).view(B, n, self.cfg.horizon, NUM_FEATURES)

    def probe_sample(self) -> Tensor:
        """A fixed seeded sample (export checks the fp16 round trip with it)."""
        ego = torch.tensor([[1.0, 30.0, 4.0, 30.0, 0.0, 1.0, 0.0]])
        other = torch.tensor([[[1.0, 110.0, 14.5, 20.0, 0.0, 1.0, 0.0]]])
        g = torch.Generator().manual_seed(0)
        x = self.sample(ego, other, n=2, sampler=SamplerConfig(steps=3), generator=g)
        return self.encode_future(x.view(-1, *x.shape[2:]), ego.repeat(2, 1))
