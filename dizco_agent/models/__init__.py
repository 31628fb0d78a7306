"""Diffusion models of the agent: denoiser nets, the EDM sampler with guidance, G and A."""
