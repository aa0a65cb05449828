"""The reparameterised Gaussian latent between encoder and decoder, with a bounded variance.

The encoder's last FC layer gives ``2 * dim`` numbers, split into a mean and a second half. The
original used that second half directly as a standard deviation and had no KL term, so it was an
autoencoder with noise, not a VAE. Here the second half is a log-variance (``log_variance_as_std``
keeps the original reading), softly bounded to ``(-bound, bound)`` with a scaled tanh so that
neither ``exp`` nor the KL's ``log`` can overflow, whatever the learning rate does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn


@dataclass
class LatentSample:
    z: Tensor
    mean: Tensor
    std: Tensor
    kl: Tensor  # scalar: KL(q || N(0, I)) summed over latent dims, averaged over the batch
    kl_each: Tensor  # (B,) the same per sample, for losses that weight samples


class GaussianLatent(nn.Module):
    """Splits encoder output into (mean, spread), samples, and computes the KL to N(0, I).

    Args:
        log_variance_as_std: True reproduces the original: the second half is the standard
            deviation itself (bounded to ``(-e^(bound/2), e^(bound/2))``; its sign is irrelevant
            to sampling). False (the fix): it is a log-variance.
        bound: soft bound on the log-variance (``std`` within ``e^(+-bound/2)``).
    """

    def __init__(self, log_variance_as_std: bool = False, bound: float = 6.0) -> None:
        super().__init__()
        if bound <= 0:
            raise ValueError(f"latent log-variance bound must be positive, got {bound}")
        self.log_variance_as_std = log_variance_as_std
        self.bound = bound

    def raw_for_std(self, std: float) -> float:
        """The encoder output that gives standard deviation ``std`` (inverse of the bound)."""
        if self.log_variance_as_std:
            limit = math.exp(self.bound / 2)
            return limit * math.atanh(std / limit)
        logvar = 2.0 * math.log(std)
        return self.bound * math.atanh(logvar / self.bound)

    def forward(
        self, stats: Tensor, sample: bool, generator: torch.Generator | None = None
    ) -> LatentSample:
        """``generator`` draws the sampling noise (evaluation passes a seeded one)."""
        mean, raw = stats.chunk(2, dim=-1)
        if self.log_variance_as_std:
            limit = float(torch.tensor(self.bound / 2).exp())
            std = limit * torch.tanh(raw / limit)
            var = std.square() + 1e-6
            logvar = var.log()
        else:
            logvar = self.bound * torch.tanh(raw / self.bound)
            var = logvar.exp()
            std = (0.5 * logvar).exp()
        if sample:
            noise = torch.randn(std.shape, generator=generator, dtype=std.dtype, device=std.device)
            z = mean + std * noise
        else:
            z = mean
        kl_each = 0.5 * (mean.square() + var - 1.0 - logvar).sum(dim=-1)
        return LatentSample(z=z, mean=mean, std=std, kl=kl_each.mean(), kl_each=kl_each)
