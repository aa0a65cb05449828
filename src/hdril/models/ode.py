"""ODE decoder: the latent evolves under a learned vector field (torchdiffeq).

Replaces the decoder GRU (paper App. Fig. 5; it did no better there, since primitive transitions
are discrete). Time is counted in ticks; the hidden state at t = 1, 2, ... goes through the
same kind of FC output stack as the GRU decoder. Fixed-step solvers use ``step_size``,
adaptive ones ``rtol``/``atol``. The paper's field is time-invariant; ``field_time`` lets it
also read the tick, so its speed can change along the demo without the state having to encode
where along it it is.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import pairwise
from typing import Any, Literal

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


def _euler(f: Field, t0: float, dt: float, y0: Tensor) -> Tensor:
    return dt * f(t0, y0)


def _midpoint(f: Field, t0: float, dt: float, y0: Tensor) -> Tensor:
    half = 0.5 * dt
    return dt * f(t0 + half, y0 + f(t0, y0) * half)


def _rk4(f: Field, t0: float, dt: float, y0: Tensor) -> Tensor:
    """torchdiffeq's ``rk4``: the 3/8-rule variant of the classical fourth-order step."""
    k1 = f(t0, y0)
    k2 = f(t0 + dt / 3, y0 + dt * k1 / 3)
    k3 = f(t0 + dt * 2 / 3, y0 + dt * (k2 - k1 / 3))
    k4 = f(t0 + dt, y0 + dt * (k1 - k2 + k3))
    return (k1 + 3 * (k2 + k3) + k4) * dt * 0.125


Field = Callable[[Any, Tensor], Tensor]
_FIXED_STEPS: dict[str, Callable[[Field, float, float, Tensor], Tensor]] = {
    "euler": _euler,
    "midpoint": _midpoint,
    "rk4": _rk4,
}


def _fixed_grid(f: Field, y0: Tensor, steps: int, step_size: float, solver: str) -> Tensor:
    """States (B, steps, H) at ticks 1..steps, as torchdiffeq's fixed-grid solvers give them
    (the same grid, steps and linear interpolation between grid points), collected into a list
    instead of written into a preallocated tensor, whose backward copies it at every tick."""
    step = _FIXED_STEPS[solver]
    n = int(torch.ceil(torch.tensor(steps / step_size + 1)).item())
    grid = [k * step_size for k in range(n)]
    grid[-1] = float(steps)
    out: list[Tensor] = []
    y = y0
    tick = 1
    for t0, t1 in pairwise(grid):
        y1 = y + step(f, t0, t1 - t0, y)
        while tick <= steps and t1 >= tick:
            if tick == t0:
                out.append(y)
            elif tick == t1:
                out.append(y1)
            else:
                out.append(y + (tick - t0) / (t1 - t0) * (y1 - y))
            tick += 1
        y = y1
    return torch.stack(out, dim=1)


FIELD_BOUND = 1.0  # |dh/dt| per coordinate of a VectorField: its closing tanh
TIME_SCALE = 100.0  # ticks per unit of a time-reading field's time input: a demo's order


def with_time(t: Tensor | float, h: Tensor) -> Tensor:
    """``h`` (B, H) with the field's time input, ``t / TIME_SCALE``, appended: (B, H + 1)."""
    tick = torch.as_tensor(t, dtype=h.dtype, device=h.device) / TIME_SCALE
    return torch.cat([h, tick.expand(*h.shape[:-1], 1)], dim=-1)


class VectorField(nn.Module):
    """dh/dt = f(h), time-invariant as in the paper, or f(h, t) with ``time=True``.

    tanh inside and on the output bound |dh/dt| by ``FIELD_BOUND`` per tick, so the state can
    drift at most linearly over a 130-tick demo; an unbounded ReLU field grew exponentially
    (loss ~1e6 at init).
    """

    def __init__(self, hidden: int, layers: int, time: bool = False) -> None:
        super().__init__()
        self.time = time
        width = hidden + 1 if time else hidden
        self.net = nn.Sequential(mlp(width, hidden, hidden, layers, "tanh"), nn.Tanh())

    def net_input(self, t: Tensor | float, h: Tensor) -> Tensor:
        """What ``net`` reads at time ``t`` and state ``h`` (B, H)."""
        return with_time(t, h) if self.time else h

    def forward(self, t: Tensor, h: Tensor) -> Tensor:
        return self.net(self.net_input(t, h))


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
        field_time: bool = False,
    ) -> None:
        super().__init__()
        if solver not in FIXED_SOLVERS + ADAPTIVE_SOLVERS:
            raise ValueError(f"unknown ODE solver {solver!r}")
        self.field = VectorField(hidden, field_layers, time=field_time)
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
        field = fused_field(self.field.net, dtype, self.field.net_input)
        t = torch.arange(steps + 1, dtype=z.dtype, device=z.device)
        if self.solver in _FIXED_STEPS and self.options is not None:
            states = _fixed_grid(field, z, steps, self.options["step_size"], self.solver)
        else:
            h = odeint(
                field,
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
