"""Single models: one network predicts the whole demonstration from its first state(s)."""

from __future__ import annotations

from hdril.models.base import DynamicsModel


class GruGru(DynamicsModel):
    """GRU encoder, Gaussian latent, GRU decoder (the paper's baseline)."""


class Res(DynamicsModel):
    """GRU-GRU with the object's features concatenated to the encoder's final hidden state."""

    uses_residual = True


class Int(DynamicsModel):
    """GRU-GRU with graph attention over the state's features inside the encoder."""

    uses_graph = True


class ResInt(DynamicsModel):
    """Graph attention and the Res skip: the HDR-IL dynamics model."""

    uses_graph = True
    uses_residual = True
