"""Stacks of fully connected layers with a configurable non-linearity between them.

The original models stacked Linear layers with nothing in between, so 18 of them collapsed to one
linear map; ``activation="none"`` reproduces that on purpose, any other value fixes it.

A non-linearity makes depth real, and then the initialisation matters: PyTorch's default Linear
initialisation shrinks the signal's variance by about 6x per ReLU layer, so through the single
models' 18/19-layer stacks both the signal and the gradient vanish and the model cannot leave the
mean trajectory. ``init="kaiming"`` (He et al. 2015: normal weights with the gain of the following
non-linearity, zero biases) keeps the variance through any depth.
"""

from __future__ import annotations

from typing import Literal, get_args

from torch import nn

Activation = Literal["relu", "tanh", "gelu", "elu", "leaky_relu", "none"]
FcInit = Literal["torch", "kaiming"]
FC_INITS: tuple[str, ...] = get_args(FcInit)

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


def _gain(activation: Activation) -> float:
    """Weight-variance gain for a layer followed by ``activation`` (GELU, ELU: ReLU's)."""
    if activation in ("relu", "gelu", "elu"):
        return nn.init.calculate_gain("relu")
    if activation == "leaky_relu":
        return nn.init.calculate_gain("leaky_relu", 0.01)
    if activation == "tanh":
        return nn.init.calculate_gain("tanh")
    return 1.0


def mlp(
    in_dim: int,
    hidden: int,
    out_dim: int,
    layers: int,
    activation: Activation,
    init: FcInit = "torch",
) -> nn.Sequential:
    """``layers`` Linear layers in -> hidden -> ... -> out, the activation between consecutive ones.

    No activation after the last layer: its output is a state, a latent mean or a log-variance,
    none of which should be squashed. ``init``: ``torch`` (PyTorch's default) or ``kaiming``.
    """
    if layers < 1:
        raise ValueError(f"an FC stack needs at least one layer, got {layers}")
    if init not in FC_INITS:
        raise ValueError(f"unknown FC initialisation {init!r}; choose from {list(FC_INITS)}")
    dims = [in_dim] + [hidden] * (layers - 1) + [out_dim]
    modules: list[nn.Module] = []
    for k in range(layers):
        linear = nn.Linear(dims[k], dims[k + 1])
        last = k == layers - 1
        if init == "kaiming":
            gain = 1.0 if last else _gain(activation)
            nn.init.normal_(linear.weight, std=gain / dims[k] ** 0.5)
            nn.init.zeros_(linear.bias)
        modules.append(linear)
        if not last and activation != "none":
            modules.append(activation_module(activation))
    return nn.Sequential(*modules)
