"""GRU decoder: the latent is the initial hidden state, inputs are zeros then its own outputs.

As in the paper the decoder never sees the simulator's states, in training or at test, so it
behaves the same in both; FC layers map each GRU output to a full state.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from hdril.models.fc import Activation, FcInit, mlp


class RecurrentDecoder(nn.Module):
    def __init__(
        self,
        num_features: int,
        hidden: int,
        gru_layers: int,
        fc_layers: int,
        activation: Activation,
        fc_init: FcInit = "torch",
    ) -> None:
        super().__init__()
        self.num_features = num_features
        self.gru_layers = gru_layers
        self.gru = nn.GRU(num_features, hidden, num_layers=gru_layers, batch_first=True)
        self.fc = mlp(hidden, hidden, num_features, fc_layers, activation, fc_init)

    def forward(self, z: Tensor, steps: int) -> Tensor:
        """``steps`` states (B, steps, F) decoded from the latent ``z`` (B, hidden)."""
        h = z.unsqueeze(0).repeat(self.gru_layers, 1, 1).contiguous()
        inp = z.new_zeros(z.shape[0], 1, self.num_features)
        outputs = []
        for _ in range(steps):
            out, h = self.gru(inp, h)
            inp = self.fc(out)
            outputs.append(inp)
        return torch.cat(outputs, dim=1)
