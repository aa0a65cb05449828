"""Reading and checking dataset files; returns numpy arrays sorted by demo index.

Every way a file can be wrong (missing, not HDF5, not ours, another format version, truncated,
rows inconsistent with the header) is reported as a ``DatasetError`` naming the file and the
problem, so the CLI can print one line instead of a traceback.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from hdril.data.schema import (
    DEMO_FIELDS,
    FAILURE_FIELDS,
    FORMAT_NAME,
    FORMAT_VERSION,
    READABLE_VERSIONS,
    V1_DEFAULTS,
    DatasetMeta,
    meta_from_attrs,
)
from hdril.errors import DatasetError


def is_lock_error(exc: BaseException) -> bool:
    """An HDF5 open refused because another process holds the file's lock."""
    return "unable to lock file" in str(exc).lower()


@contextmanager
def _open(path: Path) -> Iterator[h5py.File]:
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory, not a dataset file")
    try:
        if not h5py.is_hdf5(path):
            raise DatasetError(f"{path}: not an HDF5 file")
        handle = h5py.File(path, "r")
    except DatasetError:
        raise
    except OSError as exc:
        text = str(exc)
        if is_lock_error(exc):
            raise DatasetError(
                f"{path}: in use by another process (HDF5 file lock); wait for it to finish"
            ) from None
        reason = text.split("(", 1)[-1].rstrip(")") if "(" in text else text
        raise DatasetError(f"{path}: truncated or corrupt HDF5 file ({reason})") from None
    try:
        yield handle
    finally:
        handle.close()


def _read_meta(path: Path, handle: h5py.File) -> DatasetMeta:
    try:
        return _parse_meta(path, handle)
    except (OSError, RuntimeError) as exc:  # HDF5 failing to decode its own header
        raise DatasetError(f"{path}: damaged file header ({_hdf5_reason(exc)})") from None


def _hdf5_reason(exc: BaseException) -> str:
    text = str(exc)
    return text.split("(", 1)[-1].rstrip(")") if "(" in text else text


def _parse_meta(path: Path, handle: h5py.File) -> DatasetMeta:
    attrs = handle.attrs
    if attrs.get("format") != FORMAT_NAME:
        raise DatasetError(f"{path}: an HDF5 file, but not an hdril dataset (no format tag)")
    version = attrs.get("format_version")
    if version is None or int(version) not in READABLE_VERSIONS:
        readable = ", ".join(str(v) for v in READABLE_VERSIONS)
        raise DatasetError(
            f"{path}: dataset format version {version}, this hdril reads versions "
            f"{readable} (writes {FORMAT_VERSION}); regenerate it or use a matching hdril"
        )
    try:
        meta = meta_from_attrs(attrs)
    except KeyError as exc:
        raise DatasetError(f"{path}: missing file attribute {exc.args[0]!r}") from None
    except (ValueError, TypeError, OSError) as exc:
        raise DatasetError(f"{path}: unreadable file attribute ({exc})") from None
    problem = _count_problem(meta) or _sequence_problem(meta)
    if problem:
        raise DatasetError(f"{path}: inconsistent header, {problem}")
    return meta


def _sequence_problem(meta: DatasetMeta) -> str | None:
    """What is impossible about the declared primitive orders, or None."""
    if len(meta.primitive_ticks) != len(meta.primitive_names):
        return (
            f"{len(meta.primitive_ticks)} primitive lengths for {len(meta.primitive_names)} "
            "primitives"
        )
    for order in meta.primitive_sequences:
        if not order or not all(0 <= p < len(meta.primitive_names) for p in order):
            return (
                f"primitive sequence {list(order)} is empty or names an id outside "
                f"0..{len(meta.primitive_names) - 1}"
            )
    return None


def _count_problem(meta: DatasetMeta) -> str | None:
    """What is impossible about the recorded counts, or None."""
    k, n = tuple(meta.shard) if len(meta.shard) == 2 else (0, 0)
    if not 1 <= k <= n:
        return f"shard {list(meta.shard)} is not K/N with 1 <= K <= N"
    if meta.target_demos < 1:
        return f"target_demos is {meta.target_demos}"
    if meta.num_demos < 0 or meta.successes < 0 or meta.attempts < 0:
        return (
            f"negative counts ({meta.num_demos} demos, {meta.successes} successes, "
            f"{meta.attempts} attempts)"
        )
    if meta.num_demos > len(meta.planned_indices()):
        return (
            f"{meta.num_demos} demos but its share of the {meta.target_demos} planned holds "
            f"{len(meta.planned_indices())}"
        )
    return None


def check_header(path: str | Path) -> DatasetMeta:
    """Open, check format and version, and return the metadata; raises ``DatasetError``."""
    path = Path(path)
    with _open(path) as handle:
        return _read_meta(path, handle)


@dataclass
class DemoArrays:
    """All committed demos of a file, sorted by demo index (axis 0 is the demo)."""

    states: np.ndarray  # (N, T, F)
    primitive: np.ndarray  # (N, T)
    phase: np.ndarray  # (N, T)
    gripper_closed: np.ndarray  # (N, T, 2)
    joint_positions: np.ndarray  # (N, T, 2, 9)
    ik_targets: np.ndarray  # (N, T, 2, 7)
    parameters: np.ndarray  # (N, P)
    index: np.ndarray  # (N,)
    attempt: np.ndarray  # (N,)
    seed: np.ndarray  # (N,)
    sequence: np.ndarray  # (N,) the declared primitive order each demo ran

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def demo(self, k: int) -> dict[str, np.ndarray]:
        """The k-th demo (in index order) as a dict of arrays."""
        return {name: getattr(self, name)[k] for name in self.__dataclass_fields__}


class DemoDataset:
    """A dataset file: metadata on open, arrays on ``load``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.meta = check_header(self.path)

    def __len__(self) -> int:
        return self.meta.num_demos

    def load(self, fields: tuple[str, ...] | None = None) -> DemoArrays:
        """Read committed rows of every field (or only ``fields``; others come back empty)."""
        wanted = set(fields or [f.name for f in DEMO_FIELDS]) | {"index"}
        n = self.meta.num_demos
        data: dict[str, np.ndarray] = {}
        with _open(self.path) as handle:
            demos = _group(self.path, handle, "demos")
            for field in DEMO_FIELDS:
                if field.name not in wanted:
                    data[field.name] = np.empty((0,))
                    continue
                if self._v1_lacks(demos, field.name):
                    data[field.name] = np.full(n, V1_DEFAULTS[field.name], dtype=field.dtype)
                    continue
                dataset = _dataset(self.path, demos, field.name)
                if dataset.shape[0] < n:
                    raise DatasetError(
                        f"{self.path}: demos/{field.name} has {dataset.shape[0]} rows but "
                        f"num_demos is {n}: truncated or inconsistent file"
                    )
                data[field.name] = _read(self.path, dataset, slice(0, n))
        order = np.argsort(data["index"], kind="stable")
        for name, values in data.items():
            if values.shape[0] == n and n:
                data[name] = values[order]
        return DemoArrays(**data)

    def _v1_lacks(self, demos: h5py.Group, name: str) -> bool:
        """A field version 1 did not have, absent from this version-1 file."""
        return self.meta.format_version == 1 and name in V1_DEFAULTS and name not in demos

    def demo(self, k: int) -> dict[str, np.ndarray]:
        """The k-th demo in index order, reading only its own row of each field."""
        n = self.meta.num_demos
        if not 0 <= k < n:
            raise DatasetError(f"{self.path}: no demo {k}; it holds demos 0..{n - 1}")
        with _open(self.path) as handle:
            demos = _group(self.path, handle, "demos")
            indices = _read(self.path, _dataset(self.path, demos, "index"), slice(0, n))
            row = int(np.argsort(indices, kind="stable")[k])
            return {
                f.name: (
                    np.asarray(V1_DEFAULTS[f.name], dtype=f.dtype)
                    if self._v1_lacks(demos, f.name)
                    else _read(self.path, _dataset(self.path, demos, f.name), row)
                )
                for f in DEMO_FIELDS
            }

    def failures(self) -> list[tuple[int, int, str]]:
        with _open(self.path) as handle:
            group = _group(self.path, handle, "failures")
            rows = self.meta.attempts - self.meta.successes
            columns = [
                _read(self.path, _dataset(self.path, group, f.name), slice(0, rows))
                for f in FAILURE_FIELDS
            ]
        reasons = [r.decode() if isinstance(r, bytes) else str(r) for r in columns[2]]
        return list(zip(columns[0].tolist(), columns[1].tolist(), reasons))


def _group(path: Path, handle: h5py.File, name: str) -> h5py.Group:
    try:
        group = handle.get(name)
    except (OSError, RuntimeError) as exc:
        raise DatasetError(f"{path}: damaged group '/{name}' ({_hdf5_reason(exc)})") from None
    if not isinstance(group, h5py.Group):
        raise DatasetError(f"{path}: missing group '/{name}'")
    return group


def _read(path: Path, dataset: h5py.Dataset, where: slice | int) -> np.ndarray:
    """Rows of a dataset; a damaged chunk (checksum, decoding) is a ``DatasetError``."""
    try:
        return dataset[where]
    except (OSError, RuntimeError, ValueError) as exc:
        reason = str(exc).split("(", 1)[-1].rstrip(")") if "(" in str(exc) else str(exc)
        raise DatasetError(f"{path}: damaged data in {dataset.name} ({reason})") from None


def _dataset(path: Path, group: h5py.Group, name: str) -> h5py.Dataset:
    try:
        dataset = group.get(name)
    except (OSError, RuntimeError) as exc:
        raise DatasetError(
            f"{path}: damaged dataset '{group.name}/{name}' ({_hdf5_reason(exc)})"
        ) from None
    if not isinstance(dataset, h5py.Dataset):
        raise DatasetError(f"{path}: missing dataset '{group.name}/{name}'")
    return dataset


def require_finite(path: Path, arrays: DemoArrays, fields: tuple[str, ...]) -> None:
    """Refuse NaN/inf in the fields a consumer uses: training on them gives NaN losses that
    still end in a checkpoint, evaluating on them NaN metrics."""
    for name in fields:
        values = getattr(arrays, name)
        if values.size == 0 or values.dtype.kind != "f":
            continue
        finite = np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
        if not finite.all():
            bad = arrays.index[~finite][:5].tolist()
            raise DatasetError(
                f"{path}: non-finite {name} in demos {bad} ({int((~finite).sum())} in all); "
                "regenerate them (hdril dataset validate lists every problem)"
            )


def open_dataset(path: str | Path) -> DemoDataset:
    return DemoDataset(path)


def validate_dataset(path: str | Path) -> tuple[DatasetMeta, list[str]]:
    """Check a whole file; returns its metadata and a list of problems (empty when valid).

    Header problems (missing, foreign, wrong version) raise ``DatasetError`` straight away.
    """
    dataset = DemoDataset(path)
    meta = dataset.meta
    problems: list[str] = []
    dims = meta.dims()
    with _open(dataset.path) as handle:
        for group_name, fields, rows in (
            ("demos", DEMO_FIELDS, meta.num_demos),
            ("failures", FAILURE_FIELDS, meta.attempts - meta.successes),
        ):
            group = handle.get(group_name)
            if not isinstance(group, h5py.Group):
                problems.append(f"missing group '/{group_name}'")
                continue
            for field in fields:
                ds = group.get(field.name)
                if group_name == "demos" and dataset._v1_lacks(group, field.name):
                    continue
                if not isinstance(ds, h5py.Dataset):
                    problems.append(f"missing dataset '/{group_name}/{field.name}'")
                    continue
                expected = tuple(dims[s] if isinstance(s, str) else s for s in field.shape)
                if ds.shape[1:] != expected:
                    problems.append(
                        f"/{group_name}/{field.name} has shape {ds.shape[1:]} per row, "
                        f"expected {expected}"
                    )
                if ds.shape[0] < rows:
                    problems.append(
                        f"/{group_name}/{field.name} has {ds.shape[0]} rows, the header "
                        f"records {rows}: truncated demo"
                    )
    if problems:
        return meta, problems
    if meta.num_demos < len(meta.planned_indices()):
        problems.append(
            f"incomplete: {meta.num_demos} of {len(meta.planned_indices())} planned demos "
            "(run the same generate command again to finish it)"
        )
    if meta.successes != meta.num_demos or meta.attempts < meta.successes:
        problems.append(
            f"counts disagree: {meta.num_demos} demos, {meta.successes} successes, "
            f"{meta.attempts} attempts"
        )
    if len(meta.primitive_phases) != len(meta.primitive_names):
        problems.append("primitive layout attributes disagree with each other")
    try:
        arrays = dataset.load()
    except DatasetError as exc:
        return meta, [*problems, str(exc).removeprefix(f"{dataset.path}: ")]
    problems += _check_arrays(meta, arrays)
    return meta, problems


def _check_arrays(meta: DatasetMeta, arrays: DemoArrays) -> list[str]:
    problems: list[str] = []
    if len(arrays) == 0:
        return problems
    index = arrays.index
    unique, counts = np.unique(index, return_counts=True)
    if np.any(counts > 1):
        problems.append(f"duplicate demo indices: {unique[counts > 1][:5].tolist()}")
    outside = np.setdiff1d(unique, meta.planned_indices())
    if outside.size:
        problems.append(f"demo indices outside this file's share: {outside[:5].tolist()}")
    for field in DEMO_FIELDS:
        values = getattr(arrays, field.name)
        if values.dtype.kind != "f":
            continue
        finite = np.isfinite(values.reshape(len(arrays), -1)).all(axis=1)
        if not finite.all():
            problems.append(f"non-finite {field.name} in demos {index[~finite][:5].tolist()}")
    for name, quats in (
        ("states", arrays.states.reshape(len(arrays), meta.num_ticks, -1, 7)[..., 3:]),
        ("ik_targets", arrays.ik_targets[..., 3:]),
    ):
        with np.errstate(invalid="ignore"):
            norm = np.linalg.norm(quats.reshape(len(arrays), -1, 4), axis=-1)
        bad = ~(np.abs(norm - 1.0) <= 1e-3).all(axis=1)
        if bad.any():
            problems.append(f"non-unit quaternions in {name} of demos {index[bad][:5].tolist()}")
    idle = ~arrays.joint_positions.reshape(len(arrays), -1).any(axis=1)
    if idle.any():
        problems.append(
            f"all-zero joint_positions (never written) in demos {index[idle][:5].tolist()}"
        )
    from hdril.sim.seeding import demo_seed_value  # validation only; readers stay sim-free

    expected_seeds = np.array(
        [
            demo_seed_value(meta.root_seed, meta.split, int(i), int(a)) if i >= 0 and a >= 0 else 0
            for i, a in zip(index, arrays.attempt)
        ],
        dtype=np.uint64,
    )
    wrong = expected_seeds != arrays.seed.astype(np.uint64)
    if wrong.any():
        problems.append(
            f"seed, index or attempt damaged (the seed does not follow from them) in demos "
            f"{index[wrong][:5].tolist()}"
        )
    sequence = arrays.sequence.astype(np.int64)
    unknown = (sequence < 0) | (sequence >= len(meta.primitive_sequences))
    if unknown.any():
        problems.append(
            f"sequence ids outside the {len(meta.primitive_sequences)} declared primitive "
            f"orders in demos {index[unknown][:5].tolist()}"
        )
        return problems
    layouts = np.stack([meta.tick_primitives(s) for s in range(len(meta.primitive_sequences))])
    phases = np.stack([meta.tick_phases(s) for s in range(len(meta.primitive_sequences))])
    wrong = (arrays.primitive != layouts[sequence]).any(axis=1)
    if wrong.any():
        problems.append(
            f"primitive ids off their declared order in demos {index[wrong][:5].tolist()}"
        )
    wrong = (arrays.phase != phases[sequence]).any(axis=1)
    if wrong.any():
        problems.append(f"phase ids off their declared order in demos {index[wrong][:5].tolist()}")
    ends = np.array([meta.sequence_ticks(int(s)) for s in sequence])
    held = [
        bool((arrays.states[k, end:] == arrays.states[k, end - 1]).all())
        for k, end in enumerate(ends)
    ]
    if not all(held):
        bad = index[~np.asarray(held)][:5].tolist()
        problems.append(f"states past the end of a shorter order do not hold still in {bad}")
    if not np.isin(arrays.gripper_closed, (0, 1)).all():
        problems.append("gripper_closed holds values other than 0 and 1")
    return problems
