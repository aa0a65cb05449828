"""The dataset layout, version 2.

File attributes describe the data (task, feature, primitive, phase and parameter names, the
primitive orders the expert may run, the full generator config, code version, seed, attempt and
success counts). Demonstrations are rows of resizable datasets under ``/demos``, one row per demo,
in the order they finished; ``index`` says which demo of the split each row is. ``num_demos`` is
the commit marker: rows past it belong to an interrupted write and are ignored by readers and
trimmed when generation resumes.

Every row holds ``T`` ticks, the longest declared order's length. A demo whose order is shorter
(``sequence`` names it) is padded: past its own end the per-tick fields repeat its last tick, and
``primitive`` and ``phase`` are ``PAD`` (-1) there, so no reader mistakes padding for motion.

Version 1 (one order of every primitive, no ``sequence`` field) is still read: it is version 2
with a single order.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import hdril
from hdril.orders import PAD, order_name, padded_tick_ids, tick_phase_ids

FORMAT_NAME = "hdril-demos"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class Field:
    """A per-demo dataset: its trailing shape (symbolic) and dtype."""

    name: str
    shape: tuple[str | int, ...]  # "T" ticks, "F" features, "P" parameters, or a number
    dtype: str
    doc: str


DEMO_FIELDS: tuple[Field, ...] = (
    Field("states", ("T", "F"), "f8", "recorded state per tick, feature_names order"),
    Field("primitive", ("T",), "i1", "primitive id per tick, PAD past the demo's end"),
    Field("phase", ("T",), "i1", "phase id per tick, PAD past the demo's end"),
    Field("gripper_closed", ("T", 2), "i1", "close command per tick, right then left arm"),
    Field("joint_positions", ("T", 2, 9), "f8", "7 arm + 2 finger joints per arm"),
    Field("ik_targets", ("T", 2, 7), "f8", "commanded grasp-link pose (xyz, xyzw) per arm"),
    Field("parameters", ("P",), "f8", "sampled start offsets and noise, parameter_names order"),
    Field("index", (), "i8", "demo index within the split (the seed's spawn key)"),
    Field("attempt", (), "i4", "attempt number that succeeded for this index"),
    Field("seed", (), "u8", "64-bit seed of that attempt, for reference"),
    Field("sequence", (), "i1", "which of primitive_sequences the expert ran"),
)
# fields a version-1 file lacks, and the value every one of its demos has
V1_DEFAULTS: dict[str, int] = {"sequence": 0}
FAILURE_FIELDS: tuple[Field, ...] = (
    Field("index", (), "i8", "demo index of a failed attempt"),
    Field("attempt", (), "i4", "attempt number"),
    Field("reason", (), "str", "why the task check failed"),
)


@dataclass(frozen=True)
class DatasetMeta:
    """File-level description; everything a consumer needs besides the arrays."""

    format_version: int
    task: str
    split: str
    root_seed: int
    target_demos: int
    shard: tuple[int, int]  # (K, N), 1-based K; (1, 1) for an unsharded file
    feature_names: tuple[str, ...]
    entity_names: tuple[str, ...]
    primitive_names: tuple[str, ...]
    primitive_ticks: tuple[int, ...]
    phase_names: tuple[str, ...]
    primitive_phases: tuple[int, ...]
    parameter_names: tuple[str, ...]
    generator_config: dict[str, Any]
    code_version: str
    num_demos: int
    attempts: int
    successes: int
    # the expert's possible primitive orders, as primitive ids; () = all primitives in order
    primitive_sequences: tuple[tuple[int, ...], ...] = ()

    def __post_init__(self) -> None:
        sequences = tuple(tuple(int(p) for p in s) for s in self.primitive_sequences)
        if not sequences:
            sequences = (tuple(range(len(self.primitive_names))),)
        object.__setattr__(self, "primitive_sequences", sequences)

    @property
    def num_ticks(self) -> int:
        """Ticks per row: the longest order's."""
        return max(self.sequence_ticks(s) for s in range(len(self.primitive_sequences)))

    def sequence_ticks(self, sequence: int) -> int:
        """Ticks of order ``sequence``: the demos that ran it end there."""
        return sum(self.primitive_ticks[p] for p in self.primitive_sequences[sequence])

    def tick_primitives(self, sequence: int) -> np.ndarray:
        """(T,) primitive id per tick of a demo that ran order ``sequence``, padded with PAD."""
        order = self.primitive_sequences[sequence]
        return padded_tick_ids(order, self.primitive_ticks, self.num_ticks)

    def order_names(self) -> list[str]:
        """Each declared order, written out: "grasp > move > ..."."""
        return [order_name(s, self.primitive_names) for s in self.primitive_sequences]

    def tick_phases(self, sequence: int) -> np.ndarray:
        """(T,) phase id per tick of order ``sequence``, padded with PAD."""
        return tick_phase_ids(self.tick_primitives(sequence), self.primitive_phases)

    @property
    def num_features(self) -> int:
        return len(self.feature_names)

    def dims(self) -> dict[str, int]:
        return {"T": self.num_ticks, "F": self.num_features, "P": len(self.parameter_names)}

    def planned_indices(self) -> np.ndarray:
        """Demo indices this file is meant to hold (its shard of the split)."""
        return planned_indices(self.target_demos, self.shard)

    def success_rate(self) -> float:
        return self.successes / self.attempts if self.attempts else float("nan")


def primitive_runs(primitive: np.ndarray) -> list[tuple[int, int, int]]:
    """(primitive id, start, end) of each run of one demo's per-tick ids, padding left out."""
    ids = np.asarray(primitive)
    if not ids.size:
        return []
    edges = np.flatnonzero(np.diff(ids)) + 1
    starts = np.concatenate([[0], edges]).astype(int)
    ends = np.concatenate([edges, [ids.size]]).astype(int)
    return [(int(ids[a]), int(a), int(b)) for a, b in zip(starts, ends) if ids[a] != PAD]


def planned_indices(target_demos: int, shard: tuple[int, int]) -> np.ndarray:
    """Indices of shard (K, N) among ``target_demos``: K-1, K-1+N, K-1+2N, ..."""
    k, n = shard
    return np.arange(k - 1, target_demos, n, dtype=np.int64)


JSON_ATTRS = (
    "primitive_sequences",
    "feature_names",
    "entity_names",
    "primitive_names",
    "primitive_ticks",
    "phase_names",
    "primitive_phases",
    "parameter_names",
    "generator_config",
    "shard",
)
INT_ATTRS = ("format_version", "root_seed", "target_demos", "num_demos", "attempts", "successes")
STR_ATTRS = ("task", "split", "code_version")


def meta_to_attrs(meta: DatasetMeta) -> dict[str, Any]:
    attrs: dict[str, Any] = {"format": FORMAT_NAME}
    for name in INT_ATTRS:
        attrs[name] = int(getattr(meta, name))
    for name in STR_ATTRS:
        attrs[name] = str(getattr(meta, name))
    for name in JSON_ATTRS:
        attrs[name] = json.dumps(getattr(meta, name), sort_keys=True)
    return attrs


def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def meta_from_attrs(attrs: Any) -> DatasetMeta:
    """Parse file attributes; raises KeyError for a missing one, ValueError for a bad one.

    A version-1 file has no ``primitive_sequences``: its one order is every primitive in order.
    """
    optional = {"primitive_sequences"} if int(attrs.get("format_version", 0)) == 1 else set()
    missing = [
        n for n in (*INT_ATTRS, *STR_ATTRS, *JSON_ATTRS) if n not in attrs and n not in optional
    ]
    if missing:
        raise KeyError(missing[0])
    values: dict[str, Any] = {}
    for name in INT_ATTRS:
        values[name] = int(attrs[name])
    for name in STR_ATTRS:
        value = attrs[name]
        values[name] = value.decode() if isinstance(value, bytes) else str(value)
    for name in JSON_ATTRS:
        if name not in attrs:
            continue
        parsed = json.loads(attrs[name])
        values[name] = parsed if name == "generator_config" else _tuple(parsed)
    if "primitive_sequences" in values:
        values["primitive_sequences"] = tuple(tuple(s) for s in values["primitive_sequences"])
    return DatasetMeta(**values)


def config_fingerprint(generator_config: dict[str, Any]) -> str:
    """Canonical text of a generator config, for comparing files."""
    return json.dumps(generator_config, sort_keys=True, default=str)


def code_version() -> str:
    """Package version, plus the git commit when running from a checkout."""
    version = hdril.__version__
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return version
    return f"{version}+g{sha}" if sha else version
