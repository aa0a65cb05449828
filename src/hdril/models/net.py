"""One dynamics network: encoder -> latent -> decoder, in normalised state space.

The LightningModules own one (single models) or one per primitive (Multi); this module knows
nothing about data files, losses or optimisers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from hdril.models.encoder import RecurrentEncoder
from hdril.models.latent import GaussianLatent

EncoderReads = Literal["window", "observed"]
Output = Literal["absolute", "delta"]


@dataclass
class NetOutput:
    pred: Tensor  # (B, steps, F)
    next_states: Tensor  # (B, S - 1, F): encoder's one-step predictions of its own inputs
    kl: Tensor
    mean: Tensor
    std: Tensor


class DynamicsNet(nn.Module):
    """Encoder (GRU, optional GAT and Res), Gaussian latent, decoder (GRU or ODE).

    ``encoder_reads="window"`` (paper): the encoder runs over the observed states and then over the
    states to predict (teacher-forced in training, its own predictions otherwise).
    ``"observed"``: it reads the observed states only, so training and test see the same inputs.
    ``output="delta"``: the decoder's outputs are offsets from the last observed state instead of
    absolute states, so the first predicted ticks start where the robot is (the paper: absolute).
    """

    def __init__(
        self,
        encoder: RecurrentEncoder,
        latent: GaussianLatent,
        decoder: nn.Module,
        encoder_reads: EncoderReads = "window",
        output: Output = "absolute",
    ) -> None:
        super().__init__()
        self.output = output
        self.encoder = encoder
        self.latent = latent
        self.decoder = decoder
        self.encoder_reads = encoder_reads

    def forward(
        self,
        observed: Tensor,
        target: Tensor | None,
        steps: int,
        teacher_forcing: bool,
        sample: bool,
        generator: torch.Generator | None = None,
    ) -> NetOutput:
        """Predict ``steps`` states after ``observed``; ``target`` feeds teacher forcing only."""
        if self.encoder_reads == "observed":
            enc = self.encoder(observed, observed[:, :0], 0)
        elif teacher_forcing:
            if target is None:
                raise ValueError("teacher forcing needs the target states")
            enc = self.encoder(observed, target, steps)
        else:
            enc = self.encoder(observed, None, steps)
        lat = self.latent(enc.stats, sample=sample, generator=generator)
        pred = self.decoder(lat.z, steps)
        if self.output == "delta":
            pred = pred + observed[:, -1:]
        return NetOutput(pred, enc.next_states, lat.kl, lat.mean, lat.std)
