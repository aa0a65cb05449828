"""One dynamics network: encoder -> latent -> decoder, in normalised state space.

The LightningModules own one (single models) or one per primitive (Multi); this module knows
nothing about data files, losses or optimisers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from hdril.models.decoder import RecurrentDecoder
from hdril.models.encoder import EncoderOutput, RecurrentEncoder
from hdril.models.fused import DecoderKernel
from hdril.models.latent import GaussianLatent, LatentSample

EncoderReads = Literal["window", "observed"]
Output = Literal["absolute", "delta"]


@dataclass
class NetOutput:
    pred: Tensor  # (B, steps, F)
    next_states: Tensor  # (B, S - 1, F): encoder's one-step predictions of its own inputs
    kl: Tensor
    mean: Tensor
    std: Tensor
    kl_each: Tensor  # (B,) KL per sample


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
        kernel: DecoderKernel = "modules",
        dtype: torch.dtype = torch.float32,
    ) -> NetOutput:
        """Predict ``steps`` states after ``observed``; ``target`` feeds teacher forcing only.

        ``kernel="fused"`` runs the decoder through ``hdril.models.fused`` with its matmuls in
        ``dtype``; ``"modules"`` (the reference) through its modules, in float32.
        """
        if kernel == "fused":
            group = DynamicsNet.encode_group(
                [self], [observed], [target], [steps], teacher_forcing, sample, generator, dtype
            )
            enc, lat = group[0]
        else:
            enc, lat = self.encode(observed, target, steps, teacher_forcing, sample, generator)
        if kernel == "fused":
            decoder = self.decoder
            if isinstance(decoder, RecurrentDecoder):
                pred = RecurrentDecoder.fused([decoder], lat.z.unsqueeze(0), steps, dtype).squeeze(
                    0
                )
            else:
                pred = decoder.fused(lat.z, steps, dtype)
        else:
            pred = self.decoder(lat.z, steps)
        return self.finish(pred, observed, enc, lat)

    def finish(
        self, pred: Tensor, observed: Tensor, enc: EncoderOutput, lat: LatentSample
    ) -> NetOutput:
        """The decoder's raw output ``pred`` as predicted states (``delta``: offsets added)."""
        if self.output == "delta":
            pred = pred + observed[:, -1:]
        return NetOutput(pred, enc.next_states, lat.kl, lat.mean, lat.std, lat.kl_each)

    def encoder_inputs(
        self, observed: Tensor, target: Tensor | None, teacher_forcing: bool
    ) -> Tensor | None:
        """The encoder's whole input sequence when known in advance; None when it free-runs."""
        if self.encoder_reads == "observed":
            return observed
        if not teacher_forcing:
            return None
        if target is None:
            raise ValueError("teacher forcing needs the target states")
        return torch.cat([observed, target], dim=1)

    @staticmethod
    def encode_group(
        nets: Sequence[DynamicsNet],
        observed: Sequence[Tensor],
        target: Sequence[Tensor | None],
        steps: Sequence[int],
        teacher_forcing: bool,
        sample: bool,
        generator: torch.Generator | None,
        dtype: torch.dtype,
    ) -> list[tuple[EncoderOutput, LatentSample]]:
        """``encode`` of every net, their encoders fused into one batched computation where
        their inputs are known in advance (``RecurrentEncoder.fused``); latents drawn in order."""
        inputs = [
            n.encoder_inputs(o, t, teacher_forcing) for n, o, t in zip(nets, observed, target)
        ]
        if all(x is not None for x in inputs) and all(n.encoder.fusable for n in nets):
            k = observed[0].shape[1]
            encoded = RecurrentEncoder.fused([n.encoder for n in nets], inputs, k, dtype)  # type: ignore[arg-type]
            return [
                (enc, net.latent(enc.stats, sample=sample, generator=generator))
                for net, enc in zip(nets, encoded)
            ]
        out = []
        for net, x, o, t, s in zip(nets, inputs, observed, target, steps):
            if x is None and net.encoder.fusable_free_running:
                enc = net.encoder.fused_free_running(o, s, dtype)
                out.append((enc, net.latent(enc.stats, sample=sample, generator=generator)))
            else:
                out.append(net.encode(o, t, s, teacher_forcing, sample, generator))
        return out

    def encode(
        self,
        observed: Tensor,
        target: Tensor | None,
        steps: int,
        teacher_forcing: bool,
        sample: bool,
        generator: torch.Generator | None = None,
    ) -> tuple[EncoderOutput, LatentSample]:
        """The encoder's output and the latent drawn from it."""
        if self.encoder_reads == "observed":
            enc = self.encoder(observed, observed[:, :0], 0)
        elif teacher_forcing:
            if target is None:
                raise ValueError("teacher forcing needs the target states")
            enc = self.encoder(observed, target, steps)
        else:
            enc = self.encoder(observed, None, steps)
        lat = self.latent(enc.stats, sample=sample, generator=generator)
        return enc, lat
