"""FC stacks: the non-linearity and the initialisation that lets deep stacks train."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from hdril.models.fc import mlp


def _signal_and_first_gradient(init: str, layers: int) -> tuple[float, float]:
    torch.manual_seed(0)
    stack = mlp(256, 256, 21, layers, "relu", init)  # type: ignore[arg-type]
    x = torch.randn(128, 256)
    hidden = stack[:-1](x)  # the input of the last layer: what depth did to the signal
    stack(x).square().mean().backward()
    return hidden.std().item(), stack[0].weight.grad.norm().item()


def test_kaiming_keeps_signal_and_gradient_through_the_single_models_depth() -> None:
    signal, gradient = _signal_and_first_gradient("kaiming", 19)
    assert 0.3 < signal < 3.0
    assert gradient > 1e-2


def test_torch_default_init_starves_a_19_layer_relu_stack() -> None:
    # the reason the single models need ``fc_init: kaiming``: at PyTorch's default the first
    # layer of a 19-layer ReLU stack gets no usable gradient, so the model stays at the mean
    shallow = _signal_and_first_gradient("torch", 5)[1]
    deep = _signal_and_first_gradient("torch", 19)[1]
    assert deep < 1e-4 * shallow


def test_kaiming_layout_gains_and_zero_biases() -> None:
    torch.manual_seed(0)
    stack = mlp(400, 400, 7, 3, "relu", "kaiming")
    linears = [m for m in stack if isinstance(m, nn.Linear)]
    assert [type(m) for m in stack] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]
    for k, linear in enumerate(linears):
        gain = 1.0 if k == len(linears) - 1 else 2**0.5
        assert linear.weight.std().item() == pytest.approx(gain / 400**0.5, rel=0.05)
        assert torch.count_nonzero(linear.bias) == 0


def test_no_activation_means_a_plain_linear_stack() -> None:
    stack = mlp(8, 16, 4, 3, "none", "kaiming")
    assert all(isinstance(m, nn.Linear) for m in stack)


def test_unknown_init_is_named() -> None:
    with pytest.raises(ValueError, match="unknown FC initialisation 'orthogonal'"):
        mlp(8, 8, 8, 2, "relu", "orthogonal")  # type: ignore[arg-type]
