"""ODE decoder: the latent evolves under a learned time-invariant vector field (torchdiffeq).

Replaces the decoder GRU (paper App. Fig. 5; it did no better there, since primitive transitions
are discrete). Time is counted in ticks; the hidden state at t = 1, 2, ... goes through the
same kind of FC output stack as the GRU decoder. Fixed-step solvers use ``step_size``,
adaptive ones ``rtol``/``atol``.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn
from torchdiffeq import odeint

from hdril.models.fc import Activation, FcInit, mlp
from hdril.models.fused import fused_field, stacked_stack

FIXED_SOLVERS = ("euler", "midpoint", "rk4", "explicit_adams", "implicit_adams")
ADAPTIVE_SOLVERS = ("dopri5", "dopri8", "bosh3", "fehlberg2", "adaptive_heun")
Solver = Literal[
    "euler", "midpoint", "rk4", "explicit_adams", "implicit_adams",
    "dopri5", "dopri8", "bosh3", "fehlberg2", "adaptive_heun",
]  # fmt: skip


class VectorField(nn.Module):
    """dh/dt = f(h): time-invariant, as in the paper.

    tanh inside and on the output bound |dh/dt| by 1 per tick, so the state can drift at most
    linearly over a 130-tick demo; an unbounded ReLU field grew exponentially (loss ~1e6 at init).
    """

    def __init__(self, hidden: int, layers: int) -> None:
        super().__init__()
        self.net = nn.Sequential(mlp(hidden, hidden, hidden, layers, "tanh"), nn.Tanh())

    def forward(self, t: Tensor, h: Tensor) -> Tensor:
        return self.net(h)


class ODEDecoder(nn.Module):
    def __init__(
        self,
        num_features: int,
        hidden: int,
        fc_layers: int,
        activation: Activation,
        field_layers: int = 2,
        solver: Solver = "rk4",
        step_size: float = 0.5,
        rtol: float = 1e-3,
        atol: float = 1e-4,
        fc_init: FcInit = "torch",
    ) -> None:
        super().__init__()
        if solver not in FIXED_SOLVERS + ADAPTIVE_SOLVERS:
            raise ValueError(f"unknown ODE solver {solver!r}")
        self.field = VectorField(hidden, field_layers)
        self.fc = mlp(hidden, hidden, num_features, fc_layers, activation, fc_init)
        self.solver = solver
        self.options = {"step_size": step_size} if solver in FIXED_SOLVERS else None
        self.rtol, self.atol = rtol, atol

    def forward(self, z: Tensor, steps: int) -> Tensor:
        t = torch.arange(steps + 1, dtype=z.dtype, device=z.device)
        h = odeint(
            self.field,
            z,
            t,
            method=self.solver,
            options=self.options,
            rtol=self.rtol,
            atol=self.atol,
        )  # (steps + 1, B, H)
        return self.fc(h[1:].transpose(0, 1))

    def fused(self, z: Tensor, steps: int, dtype: torch.dtype) -> Tensor:
        """``forward`` with the field's and read-out's weights cast once to ``dtype`` and the
        field's weight gradients taken once over all solver evaluations; the ODE state and the
        returned states (B, steps, F) are float32."""
        z = z.float()
        t = torch.arange(steps + 1, dtype=z.dtype, device=z.device)
        h = odeint(
            fused_field(self.field.net, dtype),
            z,
            t,
            method=self.solver,
            options=self.options,
            rtol=self.rtol,
            atol=self.atol,
        )
        states = h[1:].transpose(0, 1)  # (B, steps, H)
        b = states.shape[0]
        out = stacked_stack([self.fc], dtype)(states.reshape(1, b * steps, -1))
        return out.float().reshape(b, steps, -1)
