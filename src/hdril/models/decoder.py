"""GRU decoder: the latent is the initial hidden state, inputs are zeros then its own outputs.

As in the paper the decoder never sees the simulator's states, in training or at test, so it
behaves the same in both. What "its own outputs" are is ``decoder_input``:

* ``fc_output`` (this package's original reading, the default): the FC stack's output, a full
  state, is the next tick's input, so every FC layer sits inside every recurrent step;
* ``gru_output`` (the paper's): the GRU's own output is the next input, and the FC stack is a
  read-out applied to every tick's GRU output, outside the recurrence (and so much cheaper).

``fused`` is the same computation through ``hdril.models.fused`` (weights cast once, weight
gradients once per sequence), for a group of same-shaped decoders at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from hdril.models.fc import Activation, FcInit, mlp
from hdril.models.fused import DECODER_INPUTS, DecoderInput, decode_gru


class RecurrentDecoder(nn.Module):
    def __init__(
        self,
        num_features: int,
        hidden: int,
        gru_layers: int,
        fc_layers: int,
        activation: Activation,
        fc_init: FcInit = "torch",
        decoder_input: DecoderInput = "fc_output",
    ) -> None:
        super().__init__()
        if decoder_input not in DECODER_INPUTS:
            raise ValueError(
                f"decoder_input must be one of {list(DECODER_INPUTS)}, got {decoder_input!r}"
            )
        self.num_features = num_features
        self.gru_layers = gru_layers
        self.decoder_input = decoder_input
        gru_in = num_features if decoder_input == "fc_output" else hidden
        self.gru = nn.GRU(gru_in, hidden, num_layers=gru_layers, batch_first=True)
        self.fc = mlp(hidden, hidden, num_features, fc_layers, activation, fc_init)

    def forward(self, z: Tensor, steps: int) -> Tensor:
        """``steps`` states (B, steps, F) decoded from the latent ``z`` (B, hidden)."""
        h = z.unsqueeze(0).repeat(self.gru_layers, 1, 1).contiguous()
        inp = z.new_zeros(z.shape[0], 1, self.gru.input_size)
        outputs = []
        for _ in range(steps):
            out, h = self.gru(inp, h)
            inp = self.fc(out) if self.decoder_input == "fc_output" else out
            outputs.append(inp)
        if self.decoder_input == "gru_output":
            return self.fc(torch.cat(outputs, dim=1))
        return torch.cat(outputs, dim=1)

    @staticmethod
    def fused(
        decoders: Sequence[RecurrentDecoder], z: Tensor, steps: int, dtype: torch.dtype
    ) -> Tensor:
        """G same-shaped decoders at once: ``z`` (G, B, hidden) -> (G, B, steps, F), float32."""
        return decode_gru(
            [d.gru for d in decoders],
            [d.fc for d in decoders],
            z,
            steps,
            decoders[0].decoder_input,
            dtype,
        )
