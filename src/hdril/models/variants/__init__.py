"""The dynamics-model variants of the paper's Table 2, plus the ODE decoder.

Adding a variant: a small module with a ``DynamicsModel`` subclass (class attributes, or an
``__init__(self, new_option: T = ..., **kwargs)`` that forwards to ``super().__init__``), its
``Entry`` line in ``hdril.models.catalog`` (name, label, family, class path) and a YAML
``conf/<task>/<name>.yaml`` whose ``model.class_path`` names it.
"""

from hdril.models.variants.multi import GruGruMulti, IntMulti, ResIntMulti, ResMulti
from hdril.models.variants.ode import ODE
from hdril.models.variants.single import GruGru, Int, Res, ResInt

__all__ = [
    "ODE",
    "GruGru",
    "GruGruMulti",
    "Int",
    "IntMulti",
    "Res",
    "ResInt",
    "ResIntMulti",
    "ResMulti",
]
