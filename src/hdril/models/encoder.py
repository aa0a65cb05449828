"""GRU encoder: reads the window's states, predicts its own next inputs when free-running.

Paper: the GRU runs over the states being projected, with teacher forcing in training (inputs
after the first are the simulator's states) and free-running at test (inputs after the observed
ones are the encoder's own predictions of the next state). Its final hidden state (concatenated
with the object's features for Res) goes through FC layers whose last one doubles the width into a
latent mean and spread.

The original's output-to-next-input layer was only ever used at test time, so under teacher
forcing it never received a gradient. Here it is the ``next_state`` head and its one-step
predictions are returned, so the model can train them (``encoder_step_weight``) or not (0.0,
the original's flaw kept on purpose).

The original also applied attention "on the recurrent state"; its exact form is not published.
``state_graph`` is this package's reading: after every step the top GRU layer's hidden state is
read out as one value per feature node, mixed by graph attention and added back. It needs a
per-step loop, so it is off unless asked for (``gat_on_state``).

``fused`` runs a group of same-shaped encoders over inputs known in advance (teacher forcing, or
reading the observed states only) through ``hdril.models.fused``: one batched GRU and FC stack for
all of them, windows of different lengths padded at the end (a GRU is causal, so each encoder's
outputs up to its own length are those of its unpadded window).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hdril.models.fc import Activation, FcInit, mlp
from hdril.models.fused import StackedLinear, encode_gru, gru_cell, stacked_gru, stacked_stack
from hdril.models.graph import FeatureGraphAttention


@dataclass
class EncoderOutput:
    stats: Tensor  # (B, 2 * latent): mean and spread of the latent
    next_states: Tensor  # (B, S - 1, F): prediction of input t + 1 made at step t


class RecurrentEncoder(nn.Module):
    """GAT (optional) -> GRU over the inputs -> [hidden || object features] -> FC -> 2 * latent."""

    def __init__(
        self,
        num_features: int,
        hidden: int,
        latent: int,
        gru_layers: int,
        fc_layers: int,
        activation: Activation,
        graph: FeatureGraphAttention | None = None,
        residual_indices: list[int] | None = None,
        state_graph: FeatureGraphAttention | None = None,
        fc_init: FcInit = "torch",
    ) -> None:
        super().__init__()
        self.graph = graph
        self.state_graph = state_graph
        if state_graph is not None:
            self.state_in = nn.Linear(hidden, state_graph.num_nodes)
            self.state_out = nn.Linear(state_graph.out_dim, hidden)
        in_dim = graph.out_dim if graph is not None else num_features
        self.gru = nn.GRU(in_dim, hidden, num_layers=gru_layers, batch_first=True)
        self.next_state = nn.Linear(hidden, num_features)
        self.residual_indices = list(residual_indices or [])
        fc_in = hidden + len(self.residual_indices)
        self.fc = mlp(fc_in, hidden, 2 * latent, fc_layers, activation, fc_init)

    def _embed(self, x: Tensor) -> Tensor:
        return self.graph(x) if self.graph is not None else x

    def _run(self, inputs: Tensor, h: Tensor | None) -> tuple[Tensor, Tensor]:
        """GRU over ``inputs`` (B, S, F); with ``state_graph``, one step at a time."""
        if self.state_graph is None:
            return self.gru(self._embed(inputs), h)
        outs = []
        for t in range(inputs.shape[1]):
            _, h = self.gru(self._embed(inputs[:, t : t + 1]), h)
            top = h[-1] + self.state_out(self.state_graph(self.state_in(h[-1])))
            h = torch.cat([h[:-1], top.unsqueeze(0)], dim=0)
            outs.append(top.unsqueeze(1))
        assert h is not None
        return torch.cat(outs, dim=1), h

    def forward(self, observed: Tensor, future: Tensor | None, steps: int) -> EncoderOutput:
        """Run over ``observed`` (B, k, F) and then ``steps`` more inputs.

        ``future`` (B, steps, F) given: teacher forcing, those are the inputs. ``future`` None:
        free-running, each later input is the ``next_state`` prediction of the step before.
        """
        if future is not None:
            inputs = torch.cat([observed, future], dim=1) if steps else observed
            out, h = self._run(inputs, None)
            next_states = self.next_state(out[:, :-1])
        else:
            out, h = self._run(observed, None)
            preds = [self.next_state(out)]
            last = out[:, -1:]
            for _ in range(steps):
                x_next = self.next_state(last)
                last, h = self._run(x_next, h)
                preds.append(self.next_state(last))
            next_states = torch.cat(preds, dim=1)[:, :-1]
        final = h[-1]
        if self.residual_indices:
            final = torch.cat([final, observed[:, -1, self.residual_indices]], dim=-1)
        return EncoderOutput(stats=self.fc(final), next_states=next_states)

    @property
    def fusable(self) -> bool:
        """Whether ``fused`` can run this encoder (not with attention on the recurrent state)."""
        return self.state_graph is None

    @staticmethod
    def fused(
        encoders: Sequence[RecurrentEncoder],
        inputs: Sequence[Tensor],
        observed: int,
        dtype: torch.dtype,
    ) -> list[EncoderOutput]:
        """``forward`` of each encoder over its whole input sequence ``inputs[g]`` (B, S_g, F),
        whose first ``observed`` states are the observed ones, as one batched computation;
        matmuls in ``dtype``."""
        lengths = [x.shape[1] for x in inputs]
        longest = max(lengths)
        embedded = []
        for encoder, x in zip(encoders, inputs):
            e = encoder._embed(x)
            embedded.append(F.pad(e, (0, 0, 0, longest - e.shape[1])))
        out = encode_gru([e.gru for e in encoders], torch.stack(embedded), dtype)  # (G, B, S, H)
        g, b = out.shape[:2]
        heads = StackedLinear.of([e.next_state for e in encoders], torch.float32)
        next_all = heads(out.reshape(g, b * longest, -1)).float().reshape(g, b, longest, -1)
        finals = []
        for k, (encoder, x, seq) in enumerate(zip(encoders, inputs, out.unbind(0))):
            final = seq[:, lengths[k] - 1]
            if encoder.residual_indices:
                final = torch.cat([final, x[:, observed - 1, encoder.residual_indices]], dim=-1)
            finals.append(final)
        stats = stacked_stack([e.fc for e in encoders], dtype)(torch.stack(finals)).float()
        return [
            EncoderOutput(stats=s, next_states=n[:, : length - 1])
            for s, n, length in zip(stats.unbind(0), next_all.unbind(0), lengths)
        ]

    def fused_free_running(self, observed: Tensor, steps: int, dtype: torch.dtype) -> EncoderOutput:
        """``forward(observed, None, steps)`` (free-running) through ``hdril.models.fused``.

        One GRU layer only (``fusable_free_running``): each tick feeds the top layer's output
        back through the ``next_state`` head.
        """
        ((ih, hh),) = stacked_gru([self.gru], dtype)
        head = StackedLinear.of([self.next_state], torch.float32)
        out = encode_gru([self.gru], self._embed(observed).unsqueeze(0), dtype)  # (1, B, k, H)
        b, k = observed.shape[:2]
        preds = [head(out.reshape(1, b * k, -1)).float().reshape(b, k, -1)]
        h = out[:, :, -1]
        for _ in range(steps):
            x_next = head(h).float()
            h = gru_cell(self._embed(x_next), h, ih, hh)
            preds.append(head(h).float().transpose(0, 1))
        next_states = torch.cat(preds, dim=1)[:, :-1]
        final = h.squeeze(0)
        if self.residual_indices:
            final = torch.cat([final, observed[:, -1, self.residual_indices]], dim=-1)
        stats = stacked_stack([self.fc], dtype)(final.unsqueeze(0)).float().squeeze(0)
        return EncoderOutput(stats=stats, next_states=next_states)

    @property
    def fusable_free_running(self) -> bool:
        return self.fusable and self.gru.num_layers == 1
