"""Stacks of fully connected layers with a configurable non-linearity between them.

The original models stacked Linear layers with nothing in between, so 18 of them collapsed to one
linear map; ``activation="none"`` reproduces that on purpose, any other value fixes it.
"""

from __future__ import annotations

from typing import Literal

from torch import nn

Activation = Literal["relu", "tanh", "gelu", "elu", "leaky_relu", "none"]

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "gelu": nn.GELU,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
}


def activation_module(name: Activation) -> nn.Module:
    if name == "none":
        return nn.Identity()
    if name not in _ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; choose from {[*_ACTIVATIONS, 'none']}")
    return _ACTIVATIONS[name]()


def mlp(
    in_dim: int, hidden: int, out_dim: int, layers: int, activation: Activation
) -> nn.Sequential:
    """``layers`` Linear layers in -> hidden -> ... -> out, the activation between consecutive ones.

    No activation after the last layer: its output is a state, a latent mean or a log-variance,
    none of which should be squashed.
    """
    if layers < 1:
        raise ValueError(f"an FC stack needs at least one layer, got {layers}")
    dims = [in_dim] + [hidden] * (layers - 1) + [out_dim]
    modules: list[nn.Module] = []
    for k in range(layers):
        modules.append(nn.Linear(dims[k], dims[k + 1]))
        if k < layers - 1 and activation != "none":
            modules.append(activation_module(activation))
    return nn.Sequential(*modules)
