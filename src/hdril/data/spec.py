"""What a model must know about its data, as plain values that travel inside a checkpoint.

The DataModule reads it from the dataset's metadata (never from constants: table lift and
peg-in-hole differ in features, ticks and primitives) and LightningCLI hands it to the model as
one init argument. The model saves it as a hyperparameter, so ``load_from_checkpoint`` rebuilds
the same network, the same windows and the same normalisation without the dataset file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from hdril.data.schema import DatasetMeta
from hdril.errors import HdrilError
from hdril.orders import order_name, padded_tick_ids, tick_phase_ids

Windows = Literal["demo", "primitive"]
POSITION_COMPONENTS = ("x", "y", "z")


@dataclass(frozen=True)
class DataSpec:
    """Layout of the state, the primitives, the observed prefix and the normalisation."""

    task: str
    feature_names: tuple[str, ...]
    entity_names: tuple[str, ...]
    primitive_names: tuple[str, ...]
    primitive_ticks: tuple[int, ...]
    phase_names: tuple[str, ...]
    primitive_phases: tuple[int, ...]
    observed: int = 1
    windows: Windows = "demo"
    norm_mean: tuple[float, ...] | None = None
    norm_std: tuple[float, ...] | None = None
    gripper_entities: tuple[str, ...] = field(default=())
    # the primitive orders the data holds, as primitive ids; () = all primitives in order
    primitive_sequences: tuple[tuple[int, ...], ...] = ()

    def __post_init__(self) -> None:
        sequences = tuple(tuple(int(p) for p in s) for s in self.primitive_sequences)
        object.__setattr__(
            self, "primitive_sequences", sequences or (tuple(range(len(self.primitive_names))),)
        )
        if not self.gripper_entities:
            grippers = tuple(e for e in self.entity_names if e.endswith("gripper"))
            object.__setattr__(self, "gripper_entities", grippers)
        if self.observed < 1:
            raise HdrilError(f"observed must be at least 1 state, got {self.observed}")
        if self.windows not in ("demo", "primitive"):
            raise HdrilError(f"windows must be 'demo' or 'primitive', got {self.windows!r}")
        for order in self.primitive_sequences:
            if not order or any(not 0 <= p < self.num_primitives for p in order):
                raise HdrilError(
                    f"primitive sequence {list(order)} is empty or names an id outside the "
                    f"{self.num_primitives} primitives"
                )
        firsts = {order[0] for order in self.primitive_sequences}
        if self.windows == "primitive":
            for p in sorted(firsts):
                if self.observed >= self.primitive_ticks[p]:
                    raise HdrilError(
                        f"observed={self.observed} leaves nothing to predict in the first "
                        f"primitive ({self.primitive_names[p]}, {self.primitive_ticks[p]} ticks)"
                    )
            later = {p for order in self.primitive_sequences for p in order[1:]}
            both = sorted(firsts & later)
            if both:
                raise HdrilError(
                    f"primitive(s) {[self.primitive_names[p] for p in both]} start some orders "
                    "and follow another primitive in others: their per-primitive windows would "
                    "differ in length (the first primitive's seed is its own first states)"
                )
        shortest = min(self.sequence_ticks(s) for s in range(self.num_sequences))
        if self.observed >= shortest:
            raise HdrilError(f"observed={self.observed} leaves nothing of {shortest} ticks")

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_meta(
        cls,
        meta: DatasetMeta,
        observed: int = 1,
        windows: Windows = "demo",
        norm_mean: Sequence[float] | None = None,
        norm_std: Sequence[float] | None = None,
    ) -> DataSpec:
        return cls(
            task=meta.task,
            feature_names=tuple(meta.feature_names),
            entity_names=tuple(meta.entity_names),
            primitive_names=tuple(meta.primitive_names),
            primitive_ticks=tuple(int(t) for t in meta.primitive_ticks),
            phase_names=tuple(meta.phase_names),
            primitive_phases=tuple(int(p) for p in meta.primitive_phases),
            observed=int(observed),
            windows=windows,
            norm_mean=None if norm_mean is None else tuple(float(v) for v in norm_mean),
            norm_std=None if norm_std is None else tuple(float(v) for v in norm_std),
            primitive_sequences=meta.primitive_sequences,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain lists and numbers: safe for hparams.yaml and for ``weights_only`` loading."""
        out = asdict(self)
        out["primitive_sequences"] = [list(s) for s in self.primitive_sequences]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | DataSpec) -> DataSpec:
        if isinstance(values, DataSpec):
            return values
        tuples = {
            "feature_names",
            "entity_names",
            "primitive_names",
            "primitive_ticks",
            "phase_names",
            "primitive_phases",
            "norm_mean",
            "norm_std",
            "gripper_entities",
        }
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(values) - known)
        if unknown:
            raise HdrilError(f"unknown data spec field(s): {', '.join(unknown)}")
        kwargs = {k: (tuple(v) if k in tuples and v is not None else v) for k, v in values.items()}
        if kwargs.get("primitive_sequences") is not None:
            kwargs["primitive_sequences"] = tuple(tuple(s) for s in kwargs["primitive_sequences"])
        return cls(**kwargs)

    # -- derived layout --------------------------------------------------------------------
    @property
    def num_features(self) -> int:
        return len(self.feature_names)

    @property
    def num_ticks(self) -> int:
        """Ticks of the longest primitive order (every demo's padded length)."""
        return max(sum(self.primitive_ticks[p] for p in s) for s in self.primitive_sequences)

    @property
    def fixed_sequence(self) -> bool:
        """Every demo runs every primitive once, in order: what the models assume so far."""
        return self.primitive_sequences == (tuple(range(self.num_primitives)),)

    @property
    def num_primitives(self) -> int:
        return len(self.primitive_names)

    def require_fixed_sequence(self, what: str) -> None:
        """Refuse data whose demos run different primitive orders where ``what`` assumes one."""
        if not self.fixed_sequence:
            orders = [[self.primitive_names[p] for p in s] for s in self.primitive_sequences]
            raise HdrilError(
                f"task {self.task!r} runs {len(orders)} primitive orders {orders}; {what} "
                "assumes every demo runs every primitive once, in order, and does not handle "
                "several orders yet"
            )

    @property
    def num_sequences(self) -> int:
        return len(self.primitive_sequences)

    def sequence_ticks(self, sequence: int) -> int:
        """Ticks of a demo that runs order ``sequence`` (its padding starts there)."""
        return sum(self.primitive_ticks[p] for p in self.primitive_sequences[sequence])

    def sequence_bounds(self, sequence: int) -> list[tuple[int, int, int]]:
        """(primitive, start, end) of each primitive of order ``sequence``, in its order."""
        out, start = [], 0
        for p in self.primitive_sequences[sequence]:
            end = start + self.primitive_ticks[p]
            out.append((p, start, end))
            start = end
        return out

    def sequence_windows(self, sequence: int) -> list[tuple[int, int, int]]:
        """(primitive, start, end) of each window of order ``sequence``: ``observed`` seed
        states, then the primitive's ticks.

        The first primitive's seed is the demo's first ``observed`` states (so it predicts its own
        remaining ticks); later ones are seeded by the last ``observed`` states of the ticks before
        them, which at chained prediction time are the previous sub-model's predictions.
        """
        k = self.observed
        return [(p, 0 if s == 0 else s - k, e) for p, s, e in self.sequence_bounds(sequence)]

    def window_length(self, primitive: int) -> int:
        """Length of ``primitive``'s window, the same in every order that runs it."""
        first = any(s[0] == primitive for s in self.primitive_sequences)
        return self.primitive_ticks[primitive] + (0 if first else self.observed)

    def tick_primitives(self, sequence: int) -> np.ndarray:
        """(T,) primitive id per tick of a demo that runs order ``sequence``, PAD past its end."""
        order = self.primitive_sequences[sequence]
        return padded_tick_ids(order, self.primitive_ticks, self.num_ticks)

    def tick_phases(self, sequence: int) -> np.ndarray:
        """(T,) phase id per tick of order ``sequence``, PAD past its end."""
        return tick_phase_ids(self.tick_primitives(sequence), self.primitive_phases)

    def order_name(self, sequence: int) -> str:
        return order_name(self.primitive_sequences[sequence], self.primitive_names)

    # -- the one-order layout (every primitive once, in order) -----------------------------
    def primitive_bounds(self) -> list[tuple[int, int]]:
        """[start, end) tick range of each primitive (data with one order only)."""
        self.require_fixed_sequence("per-primitive tick ranges")
        return [(s, e) for _, s, e in self.sequence_bounds(0)]

    def window_bounds(self) -> list[tuple[int, int]]:
        """[start, end) of each primitive's window (data with one order only)."""
        self.require_fixed_sequence("per-primitive windows")
        return [(s, e) for _, s, e in self.sequence_windows(0)]

    def tick_primitive(self) -> np.ndarray:
        self.require_fixed_sequence("a per-tick primitive layout")
        return self.tick_primitives(0)

    def entity_feature_indices(self, entities: Sequence[str]) -> list[int]:
        prefixes = tuple(f"{e}." for e in entities)
        return [i for i, name in enumerate(self.feature_names) if name.startswith(prefixes)]

    def position_indices(self) -> list[int]:
        """x, y, z of every gripper: the features of the paper's Euclidean error."""
        wanted = {f"{e}.{c}" for e in self.gripper_entities for c in POSITION_COMPONENTS}
        found = [i for i, name in enumerate(self.feature_names) if name in wanted]
        if not found:
            raise HdrilError(
                f"no gripper position features among {list(self.feature_names)[:7]}...: the error "
                "metric needs '<gripper>.x/y/z' features"
            )
        return found

    def object_indices(self) -> list[int]:
        """Features of the non-gripper entities: what the Res skip connection carries."""
        objects = [e for e in self.entity_names if e not in self.gripper_entities]
        return self.entity_feature_indices(objects)

    def compatible_with(self, meta: DatasetMeta) -> str | None:
        """Why ``meta`` cannot be used with this spec, or None."""
        for name in (
            "feature_names",
            "primitive_names",
            "primitive_ticks",
            "primitive_phases",
            "primitive_sequences",
        ):
            ours, theirs = tuple(getattr(self, name)), tuple(getattr(meta, name))
            if ours != theirs:
                return f"{name} differ ({list(theirs)[:6]} vs {list(ours)[:6]})"
        return None
