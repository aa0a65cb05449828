"""Multi models: one network per primitive, all trained in one fit, chained when predicting."""

from __future__ import annotations

from hdril.models.base import DynamicsModel


class GruGruMulti(DynamicsModel):
    per_primitive = True


class ResMulti(DynamicsModel):
    per_primitive = True
    uses_residual = True


class IntMulti(DynamicsModel):
    per_primitive = True
    uses_graph = True


class ResIntMulti(DynamicsModel):
    """HDR-IL's dynamics: one ResInt model per primitive."""

    per_primitive = True
    uses_graph = True
    uses_residual = True
