"""Graph attention over the state's scalar features (appendix Eqs. (1)-(4)).

One node per scalar feature, fully connected with self-loops. Each layer is torch-geometric's
``DenseGATConv`` (measured ~8x faster than sparse ``GATConv`` on graphs this small), which
computes ``e_uv = LeakyReLU(a^T [W h_u || W h_v])``, ``alpha = softmax_v(e_uv)`` and
``h_u' = sum_v alpha_uv W h_v`` exactly; the bias is off because Eq. (4) has none.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import DenseGATConv


class FeatureGraphAttention(nn.Module):
    """Maps states ``(..., N)`` to attention-mixed node features flattened to ``(..., out_dim)``.

    Args:
        num_nodes: features of the state (one node each).
        layers: stacked attention layers (paper: 1); ELU between layers, as in the GAT paper.
        heads: attention heads per layer (paper: 1), concatenated.
        channels: output channels per node and head. With scalar inputs and one layer, channels
            beyond 1 are linearly dependent; they matter from the second layer on.
        node_embedding: size of a learned per-node identity vector appended to the scalar value.
            0 (the paper) gives nodes no identity, so attention can only depend on the values.
        skip: append the raw state to the output, so the GRU sees the state and the interactions
            (False in the paper: the GRU reads the attention output only).
        negative_slope: of the LeakyReLU in Eq. (2).
    """

    def __init__(
        self,
        num_nodes: int,
        layers: int = 1,
        heads: int = 1,
        channels: int = 1,
        node_embedding: int = 0,
        skip: bool = False,
        negative_slope: float = 0.2,
    ) -> None:
        super().__init__()
        if layers < 1 or heads < 1 or channels < 1 or node_embedding < 0:
            raise ValueError("graph attention needs layers, heads, channels >= 1, embedding >= 0")
        self.num_nodes = num_nodes
        self.skip = skip
        self.embedding = (
            nn.Parameter(torch.randn(num_nodes, node_embedding) * 0.1) if node_embedding else None
        )
        in_channels = 1 + node_embedding
        self.convs = nn.ModuleList()
        for _ in range(layers):
            self.convs.append(
                DenseGATConv(
                    in_channels, channels, heads=heads, negative_slope=negative_slope, bias=False
                )
            )
            in_channels = channels * heads
        self.act = nn.ELU()
        self.register_buffer("adj", torch.ones(num_nodes, num_nodes), persistent=False)
        self.out_dim = num_nodes * channels * heads + (num_nodes if skip else 0)

    @torch.no_grad()
    def attention_weights(self, x: Tensor) -> list[Tensor]:
        """The attention coefficients ``alpha`` of every layer for states ``x`` (..., N).

        Returns one tensor (B, heads, N, N) per layer, B the flattened leading dims of ``x``;
        entry ``[b, k, u, v]`` is Eq. (3)'s alpha_uv of head k: how much node u takes from its
        neighbour v, so every row sums to 1. ``forward`` never exposes these (DenseGATConv
        keeps them local), and reports need them to show which features the model attends to;
        this recomputes them from the layers' own parameters, in the same order as ``forward``.
        """
        h = x.reshape(-1, self.num_nodes, 1)
        if self.embedding is not None:
            h = torch.cat([h, self.embedding.expand(h.shape[0], -1, -1)], dim=-1)
        weights: list[Tensor] = []
        for k, conv in enumerate(self.convs):
            if k:
                h = self.act(h)
            b, n, _ = h.shape
            wh = conv.lin(h).view(b, n, conv.heads, conv.out_channels)
            src = (wh * conv.att_src).sum(-1)  # (B, N, H): a's half for the neighbour v
            dst = (wh * conv.att_dst).sum(-1)  # (B, N, H): a's half for the updated node u
            e = F.leaky_relu(dst.unsqueeze(2) + src.unsqueeze(1), conv.negative_slope)
            e = e.masked_fill(self.adj.unsqueeze(-1) == 0, float("-inf"))
            weights.append(e.softmax(dim=2).permute(0, 3, 1, 2).contiguous())
            h = conv(h, self.adj)
        return weights

    def forward(self, x: Tensor) -> Tensor:
        lead = x.shape[:-1]
        h = x.reshape(-1, self.num_nodes, 1)
        if self.embedding is not None:
            h = torch.cat([h, self.embedding.expand(h.shape[0], -1, -1)], dim=-1)
        for k, conv in enumerate(self.convs):
            if k:
                h = self.act(h)
            h = conv(h, self.adj)
        out = h.reshape(*lead, -1)
        if self.skip:
            out = torch.cat([x, out], dim=-1)
        return out
