"""GRU encoder with an ODE decoder (paper App. Fig. 5)."""

from __future__ import annotations

from typing import Any

from torch import nn

from hdril.errors import HdrilError
from hdril.models.base import DynamicsModel
from hdril.models.ode import ADAPTIVE_SOLVERS, FIXED_SOLVERS, ODEDecoder, Solver


class ODE(DynamicsModel):
    """The decoder GRU replaced by a solver over a learned time-invariant vector field.

    Args:
        ode_solver: torchdiffeq method; fixed-step (euler, midpoint, rk4, ...) or adaptive
            (dopri5, bosh3, ...).
        ode_step_size: step of fixed-step solvers, in output ticks.
        ode_rtol: relative tolerance of adaptive solvers.
        ode_atol: absolute tolerance of adaptive solvers.
        ode_field_layers: Linear layers of the vector field.
        ode_field_time: the field also reads the tick (``hdril.models.ode.TIME_SCALE`` ticks
            per unit), so it can speed up or slow down along the demo; the paper's field is
            time-invariant (False).
    """

    def __init__(
        self,
        ode_solver: Solver = "rk4",
        ode_step_size: float = 0.5,
        ode_rtol: float = 1e-3,
        ode_atol: float = 1e-4,
        ode_field_layers: int = 2,
        ode_field_time: bool = False,
        **kwargs: Any,
    ) -> None:
        if ode_solver not in FIXED_SOLVERS + ADAPTIVE_SOLVERS:
            raise HdrilError(
                f"ODE: ode_solver must be one of {[*FIXED_SOLVERS, *ADAPTIVE_SOLVERS]}, "
                f"got {ode_solver!r}"
            )
        if ode_step_size <= 0 or ode_rtol <= 0 or ode_atol <= 0 or ode_field_layers < 1:
            raise HdrilError("ODE: step size and tolerances must be positive, field layers >= 1")
        if kwargs.get("decoder_input", "fc_output") != "fc_output":
            raise HdrilError(
                "ODE: decoder_input applies to GRU decoders only; the ODE decoder has no "
                "recurrent input (leave it at fc_output)"
            )
        super().__init__(**kwargs)

    def build_decoder(self) -> nn.Module:
        hp = self.hparams
        return ODEDecoder(
            self.spec.num_features,
            hp.hidden_size,
            hp.decoder_fc_layers,
            hp.fc_activation,
            field_layers=hp.ode_field_layers,
            solver=hp.ode_solver,
            step_size=hp.ode_step_size,
            rtol=hp.ode_rtol,
            atol=hp.ode_atol,
            fc_init=hp.get("fc_init", "torch"),
            field_time=hp.get("ode_field_time", False),
        )
