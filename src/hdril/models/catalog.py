"""Every row a comparison can hold, named once: the variants, the planner, HDR-IL, the expert.

A variant's name is its config's file name (``conf/<task>/<name>.yaml``), its run directory's
folder and the ``variant`` of its evaluations; its label is its row in tables. Training, the CLI,
evaluation, ``hdril reproduce`` and the reports all read both from here, so a new row is one
``Entry`` line. Torch-free: reports and the CLI read it without importing the models.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

Family = Literal["single", "multi", "baseline", "planner", "combined", "peer", "reference"]
FAMILIES: tuple[str, ...] = get_args(Family)


@dataclass(frozen=True)
class Entry:
    """One row: ``class_path`` is what configs and checkpoints name (None for rows that are
    not one trained model); ``paper`` marks the rows of the paper's Table 2, ``made_of`` the
    models a combined row evaluates together. ``pinned``: options its family's recipe or scale
    overlay may set that this row's class does not take (config key, the value it trains with),
    so one family recipe serves every row of the family."""

    name: str
    label: str
    family: Family
    class_path: str | None = None
    paper: bool = False
    made_of: tuple[str, ...] = ()
    pinned: tuple[tuple[str, str], ...] = ()

    @property
    def trainable(self) -> bool:
        """A dynamics model (or baseline) with a config of its own that ``hdril fit`` trains."""
        return self.class_path is not None and self.family in ("single", "multi", "baseline")


_V = "hdril.models.variants"
_B = "hdril.models.baselines"

# In the paper's order (appendix Table 2; Table 3 holds GRU-GRU, ResInt and HDR-IL of these).
CATALOG: tuple[Entry, ...] = (
    Entry("gru_gru", "GRU-GRU", "single", f"{_V}.GruGru", paper=True),
    Entry("res", "Res", "single", f"{_V}.Res", paper=True),
    Entry("int", "Int", "single", f"{_V}.Int", paper=True),
    Entry("resint", "ResInt", "single", f"{_V}.ResInt", paper=True),
    Entry("gru_gru_multi", "GRU-GRU Multi", "multi", f"{_V}.GruGruMulti", paper=True),
    Entry("res_multi", "Res Multi", "multi", f"{_V}.ResMulti", paper=True),
    Entry("int_multi", "Int Multi", "multi", f"{_V}.IntMulti", paper=True),
    Entry("resint_multi", "ResInt Multi", "multi", f"{_V}.ResIntMulti", paper=True),
    Entry("hdr_il", "HDR-IL", "combined", paper=True, made_of=("resint_multi", "planner")),
    # no recurrent decoder input to choose (the single family's recipe picks gru_output)
    Entry(
        "ode",
        "ODE",
        "single",
        f"{_V}.ODE",
        pinned=(("model.init_args.decoder_input", "fc_output"),),
    ),
    Entry("planner", "planner", "planner", "hdril.models.planner.Planner"),
    # The closed-form baselines every comparison carries (hdril.models.baselines).
    Entry("average", "Average", "baseline", f"{_B}.AverageTrajectory"),
    Entry("nearest", "Nearest", "baseline", f"{_B}.NearestDemo"),
    Entry("ridge", "Ridge", "baseline", f"{_B}.RidgeTrajectory"),
    Entry("average_multi", "Average Multi", "baseline", f"{_B}.AverageTrajectoryMulti"),
    Entry("nearest_multi", "Nearest Multi", "baseline", f"{_B}.NearestDemoMulti"),
    Entry("ridge_multi", "Ridge Multi", "baseline", f"{_B}.RidgeTrajectoryMulti"),
    # The planner's: the nearest training start's primitive order (hdril.models.nearest_order).
    Entry("nearest_order", "nearest order", "planner", "hdril.models.nearest_order.NearestOrder"),
    # Policies trained with another framework's own code and run in hdril's gymnasium env.
    Entry("bc_rnn", "BC-RNN (robomimic)", "peer"),
    Entry("expert", "expert", "reference"),
)

_BY_NAME = {entry.name: entry for entry in CATALOG}
PLANNER = "planner"
NEAREST_ORDER = "nearest_order"
EXPERT = "expert"
HDR_IL = "hdr_il"
# The whole-demo baselines, what ``hdril reproduce`` adds to every comparison by default.
BASELINE_ROWS: tuple[str, ...] = tuple(
    e.name for e in CATALOG if e.family == "baseline" and not e.name.endswith("_multi")
)
# The trained rows of Table 2, in its order: what ``hdril reproduce`` trains by default.
TABLE_2: tuple[str, ...] = tuple(e.name for e in CATALOG if e.paper and e.trainable)


def entry(name: str) -> Entry | None:
    return _BY_NAME.get(name)


def names(family: str | None = None) -> tuple[str, ...]:
    """Every name, or those of one family, in catalogue order."""
    return tuple(e.name for e in CATALOG if family is None or e.family == family)


def learned_names() -> tuple[str, ...]:
    """The trained dynamics variants (single and Multi): what ``--variants`` chooses from."""
    return tuple(e.name for e in CATALOG if e.trainable and e.family in ("single", "multi"))


def trainable_names() -> tuple[str, ...]:
    return tuple(e.name for e in CATALOG if e.trainable)


def label(name: str) -> str:
    """The row name of ``name``; an unknown name (a user's own variant) is its own label."""
    found = _BY_NAME.get(name)
    return found.label if found is not None else name


def pinned(name: str) -> tuple[tuple[str, str], ...]:
    """The options ``name``'s fits hold whatever its family's recipe says; none for a name
    outside the catalogue (a user's own variant)."""
    found = _BY_NAME.get(name)
    return found.pinned if found is not None else ()


def is_reference(name: str) -> bool:
    """The scripted expert and anything like it: shown for reference, never "best"."""
    found = _BY_NAME.get(name)
    return found is not None and found.family == "reference"


def combined_label(parts: tuple[str, ...]) -> str | None:
    """The label of the combined row evaluating exactly ``parts`` (HDR-IL), if there is one."""
    for e in CATALOG:
        if e.family == "combined" and e.made_of == parts:
            return e.label
    return None


def catalogue_name(cls: type) -> str | None:
    """The name of the entry whose class path names ``cls``, or None.

    A class matches an entry when their class names agree and the class's module lies inside the
    entry's module (``hdril.models.variants.multi.ResIntMulti`` is ``hdril.models.variants.
    ResIntMulti``).
    """
    module = cls.__module__
    for e in CATALOG:
        if e.class_path is None:
            continue
        entry_module, _, entry_class = e.class_path.rpartition(".")
        if cls.__qualname__ == entry_class and (
            module == entry_module or module.startswith(entry_module + ".")
        ):
            return e.name
    return None


def name_of_class(cls: type) -> str:
    """The catalogue name of a model class; a class of no entry is named after itself."""
    return catalogue_name(cls) or cls.__name__.lower()


def variant_of(model: object) -> str:
    """The variant name of a model or model class: its ``variant`` attribute, else by class."""
    cls = model if isinstance(model, type) else type(model)
    declared = getattr(cls, "variant", None)
    return declared if isinstance(declared, str) and declared else name_of_class(cls)
