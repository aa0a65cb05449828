"""Multi models: one network per primitive, all trained in one fit, chained when predicting."""

from __future__ import annotations

from hdril.models.base import DynamicsModel


class GruGruMulti(DynamicsModel):
    variant = "gru_gru_multi"
    per_primitive = True


class ResMulti(DynamicsModel):
    variant = "res_multi"
    per_primitive = True
    uses_residual = True


class IntMulti(DynamicsModel):
    variant = "int_multi"
    per_primitive = True
    uses_graph = True


class ResIntMulti(DynamicsModel):
    """HDR-IL's dynamics: one ResInt model per primitive."""

    variant = "resint_multi"
    per_primitive = True
    uses_graph = True
    uses_residual = True
