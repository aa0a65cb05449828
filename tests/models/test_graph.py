"""Graph attention equals the appendix's Eqs. (1)-(4), computed by hand on a 3-node graph."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from hdril.models.graph import FeatureGraphAttention


def test_attention_matches_equations_by_hand() -> None:
    torch.manual_seed(0)
    layer = FeatureGraphAttention(num_nodes=3, channels=2, negative_slope=0.2)
    conv = layer.convs[0]
    w = conv.lin.weight.detach()  # (2, 1): W
    a_dst = conv.att_dst.detach().reshape(2)  # first half of a (the node being updated)
    a_src = conv.att_src.detach().reshape(2)  # second half of a (the neighbour)
    h = torch.tensor([0.5, -1.0, 2.0])
    out = layer(h.unsqueeze(0)).reshape(3, 2)

    wh = [w[:, 0] * h[u] for u in range(3)]  # W h_u, (2,)
    expected = torch.zeros(3, 2)
    for u in range(3):
        # Eq. (2): e_uv = LeakyReLU(a^T [W h_u || W h_v]) over all v (fully connected + self-loop)
        e = torch.stack(
            [
                F.leaky_relu(torch.dot(torch.cat([a_dst, a_src]), torch.cat([wh[u], wh[v]])), 0.2)
                for v in range(3)
            ]
        )
        alpha = torch.exp(e) / torch.exp(e).sum()  # Eq. (3)
        expected[u] = sum(alpha[v] * wh[v] for v in range(3))  # Eq. (4), no bias
    assert torch.allclose(out, expected, atol=1e-6)


def test_shapes_layers_heads_skip_embedding() -> None:
    layer = FeatureGraphAttention(
        num_nodes=5, layers=2, heads=2, channels=3, node_embedding=4, skip=True
    )
    x = torch.randn(2, 7, 5)
    out = layer(x)
    assert out.shape == (2, 7, layer.out_dim) and layer.out_dim == 5 * 6 + 5
    assert torch.equal(out[..., :5], x)
