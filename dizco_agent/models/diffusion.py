"""EDM diffusion (Karras et al. 2022): preconditioning, training loss, few-step samplers, guidance.

The denoiser is kept separate from the sampler (as in DIAMOND): a model exposes
``denoise(x, sigma, cond) -> D(x; sigma)``, the estimate of the clean sample, and everything
here works on that function. EDM is chosen because its preconditioning keeps the network's
input and target at unit variance at every noise level, which is what makes 3-4 sampler steps
usable - the budget of a planner that must answer in ~100 ms on a CPU.

Guidance is done in the denoised space: for a fixed (x, sigma) the noise estimate
eps = (x - D) / sigma is affine in D, so eps_u + sum_k w_k (eps_k - eps_u) (paper eq. 2-3)
is exactly D_u + sum_k w_k (D_k - D_u). All variants (unconditional + each condition) are
stacked along the batch axis and evaluated in ONE forward pass.

Shape glossary (B = batch, K = number of guided conditions):

- x, D            (B, ...) any trailing shape; the model's normalised sample space
- sigma           (B,) noise standard deviation per sample (scalars are broadcast)
- Condition       named tensors, each (B, ...), the denoiser's conditioning inputs
- guided batch    (B * (K + 1), ...) = [uncond; cond_1; ...; cond_K] concatenated
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import torch
from torch import Tensor

from dizco_agent.config import SamplerConfig

# D(x, sigma, cond) -> denoised x, all batched along dim 0.
DenoiseFn = Callable[[Tensor, Tensor, "Condition"], Tensor]


@dataclass(frozen=True)
class Condition:
    """One conditioning variant of a batch: keyword tensors for the denoiser, each (B, ...)."""

    tensors: Mapping[str, Tensor]

    def __getitem__(self, key: str) -> Tensor:
        return self.tensors[key]

    @staticmethod
    def cat(conds: Sequence["Condition"]) -> "Condition":
        """Stack variants along the batch axis (all must have the same keys)."""
        keys = conds[0].tensors.keys()
        if any(c.tensors.keys() != keys for c in conds):
            raise ValueError("conditions to stack must have the same keys")
        return Condition({k: torch.cat([c.tensors[k] for c in conds], dim=0) for k in keys})


# ---------------------------------------------------------------- preconditioning and loss


@dataclass(frozen=True)
class EDM:
    """EDM preconditioning and training distribution of the noise level.

    D(x; sigma) = c_skip x + c_out F(c_in x, c_noise): the raw net F sees unit-variance input
    and predicts a unit-variance target at every sigma. Training draws ln sigma ~ N(p_mean,
    p_std^2) and regresses F on (x0 - c_skip x) / c_out, which is EDM's weighted loss
    lambda(sigma) ||D - x0||^2 with lambda = 1 / c_out^2.
    """

    sigma_data: float = 0.5
    p_mean: float = -1.2
    p_std: float = 1.2

    def scalings(self, sigma: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(c_skip, c_out, c_in, c_noise), each shaped like ``sigma``."""
        sd2 = self.sigma_data ** 2
        s2 = sigma ** 2
        c_skip = sd2 / (s2 + sd2)
        c_out = sigma * self.sigma_data / (s2 + sd2).sqrt()
        c_in = 1 / (s2 + sd2).sqrt()
        c_noise = sigma.log() / 4
        return c_skip, c_out, c_in, c_noise

    def denoise(self, net: Callable[..., Tensor], x: Tensor, sigma: Tensor, cond: Condition) -> Tensor:
        """D(x; sigma) from the raw net ``net(c_in x, c_noise, cond)``; sigma is (B,)."""
        c_skip, c_out, c_in, c_noise = self.scalings(sigma)
        c_skip, c_out, c_in = (_expand(s, x) for s in (c_skip, c_out, c_in))
        return torch.addcmul(c_skip * x, c_out, net(c_in * x, c_noise, cond).float())

    def sample_sigma(self, batch: int, device: torch.device | str = "cpu") -> Tensor:
        return (torch.randn(batch, device=device) * self.p_std + self.p_mean).exp()

    def loss(self, net: Callable[..., Tensor], x0: Tensor, cond: Condition, weight: Tensor | None = None) -> Tensor:
        """Scalar training loss for clean samples x0 (B, ...) under conditioning ``cond``.

        ``weight`` (B, ...) broadcastable to x0 (e.g. (B, H, 1) 0/1 for the steps whose target
        is known): a weighted mean, so unlabelled steps add nothing; None is the plain mean.
        """
        sigma = self.sample_sigma(x0.shape[0], x0.device)
        c_skip, c_out, c_in, c_noise = self.scalings(sigma)
        c_skip, c_out, c_in = (_expand(s, x0) for s in (c_skip, c_out, c_in))
        x = x0 + torch.randn_like(x0) * _expand(sigma, x0)
        target = (x0 - c_skip * x) / c_out
        err = (net(c_in * x, c_noise, cond).float() - target).pow(2)
        return err.mean() if weight is None else weighted_mean(err, weight)


def weighted_mean(x: Tensor, weight: Tensor) -> Tensor:
    """Mean of ``x`` weighted by ``weight`` (broadcastable to x); all-zero weights give 0, not NaN."""
    weight = weight.to(x.dtype).expand_as(x)
    return (x * weight).sum() / weight.sum().clamp_min(1.0)


def _expand(s: Tensor, like: Tensor) -> Tensor:
    return s.view(-1, *([1] * (like.dim() - 1)))


# ---------------------------------------------------------------- guidance


def guided(denoise_fn: DenoiseFn, x: Tensor, sigma: Tensor, conds: Sequence[Condition],
           weights: Sequence[float]) -> Tensor:
    """Composed classifier-free guidance, paper eq. 3, in one batched forward.

    ``conds[0]`` is the unconditional variant (every guided condition dropped), ``conds[k]`` for
    k >= 1 the variant with condition k present, ``weights[k-1]`` its guidance weight:
    D = D_u + sum_k w_k (D_k - D_u). With one condition this is eq. 2. Trivial cases skip the
    variants they do not need (no condition, or one condition at weight 1).
    """
    if len(weights) != len(conds) - 1:
        raise ValueError(f"guided: {len(conds)} variants (uncond first) need {len(conds) - 1} weights, "
                         f"got {len(weights)}")
    sigma = torch.as_tensor(sigma, dtype=x.dtype, device=x.device).expand(x.shape[0])
    if len(conds) == 1 or all(w == 0 for w in weights):
        return denoise_fn(x, sigma, conds[0])
    if len(conds) == 2 and weights[0] == 1:
        return denoise_fn(x, sigma, conds[1])
    n = len(conds)
    out = denoise_fn(x.repeat(n, *([1] * (x.dim() - 1))), sigma.repeat(n), Condition.cat(conds))
    # D_u + sum_k w_k (D_k - D_u) = (1 - sum w) D_u + sum_k w_k D_k: fused multiply-adds, fp32.
    parts = out.float().chunk(n, dim=0)
    result = parts[0] * (1 - sum(weights))
    for w, part in zip(weights, parts[1:]):
        result.add_(part, alpha=w)
    return result


# ---------------------------------------------------------------- condition dropout (training)


def drop_mask(batch: int, p: float, device: torch.device | str = "cpu") -> Tensor:
    """(B,) bool: True where a condition is dropped, independently with probability p."""
    if p <= 0:
        return torch.zeros(batch, dtype=torch.bool, device=device)
    return torch.rand(batch, device=device) < p


def drop_ids(ids: Tensor, p: float, null_id: int) -> Tensor:
    """Replace each sample's ids by ``null_id`` with probability p (whole rows of a (B, ...) tensor).

    Dropping the whole row (e.g. the entire action plan, not single steps) teaches the exact
    unconditional model that guidance subtracts.
    """
    mask = drop_mask(ids.shape[0], p, ids.device)
    return torch.where(mask.view(-1, *([1] * (ids.dim() - 1))), torch.full_like(ids, null_id), ids)


# ---------------------------------------------------------------- samplers


def karras_sigmas(cfg: SamplerConfig, device: torch.device | str = "cpu") -> Tensor:
    """(steps + 1,) decreasing noise levels sigma_max ... sigma_min, then 0 (EDM eq. 5)."""
    if cfg.steps < 1:
        raise ValueError("the sampler needs at least one step")
    if cfg.steps == 1:
        ramp = torch.zeros(1, dtype=torch.float64)
    else:
        ramp = torch.linspace(0, 1, cfg.steps, dtype=torch.float64)
    hi, lo = cfg.sigma_max ** (1 / cfg.rho), cfg.sigma_min ** (1 / cfg.rho)
    sigmas = (hi + ramp * (lo - hi)) ** cfg.rho
    return torch.cat([sigmas, sigmas.new_zeros(1)]).float().to(device)


def sample(denoise: Callable[[Tensor, Tensor], Tensor], shape: tuple[int, ...], cfg: SamplerConfig,
           generator: torch.Generator | None = None, device: torch.device | str = "cpu",
           noise: Tensor | None = None) -> Tensor:
    """Deterministic EDM sampling (no churn) from N(0, sigma_max^2) with ``cfg.steps`` steps.

    ``denoise(x, sigma (B,)) -> D``; the caller closes over conditions and guidance. ``cfg.solver``
    is "euler" (one evaluation per step) or "heun" (two, except the last step to sigma = 0);
    ``cfg.bf16`` runs the denoiser under bf16 autocast while the sampler state stays fp32.
    ``noise`` (``shape``, unit variance): the starting noise instead of a draw from ``generator``;
    the sampler is deterministic, so samples given the same noise (and condition) are the same.
    """
    solver = cfg.solver
    if solver not in ("euler", "heun"):
        raise ValueError(f"unknown solver {solver!r}; use 'euler' or 'heun'")
    sigmas = karras_sigmas(cfg, device)
    if noise is None:
        noise = torch.randn(shape, generator=generator, device=device)
    elif tuple(noise.shape) != tuple(shape):
        raise ValueError(f"starting noise of shape {tuple(noise.shape)}, expected {tuple(shape)}")
    x = noise.to(device) * sigmas[0]
    batch = shape[0]
    if cfg.bf16:
        plain = denoise

        def denoise(x: Tensor, sigma: Tensor) -> Tensor:   # the net in bf16, the ODE state in fp32
            with torch.autocast(torch.device(device).type, dtype=torch.bfloat16):
                return plain(x, sigma).float()
    for s, s_next in zip(sigmas[:-1], sigmas[1:]):
        denoised = denoise(x, s.expand(batch))
        # Euler on the probability-flow ODE dx/dsigma = (x - D) / sigma, written as one lerp:
        # x + (s_next - s) (x - D) / s = D + (s_next / s) (x - D).
        x_next = torch.lerp(denoised, x, s_next / s)
        if solver == "heun" and s_next > 0:
            d = (x - denoised) / s
            d2 = (x_next - denoise(x_next, s_next.expand(batch))) / s_next
            x_next = x + (s_next - s) * (d + d2) / 2
        x = x_next
    return x
