"""Appends demonstrations to a dataset file one at a time, each append a small commit.

Rows are written first and ``num_demos`` is raised last, then the file is flushed; a process that
dies mid-append leaves rows past ``num_demos`` that the next ``resume`` trims. So a crash loses at
most the demos that were not yet appended.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import h5py
import numpy as np

from hdril.data.reader import check_header
from hdril.data.schema import (
    DEMO_FIELDS,
    FAILURE_FIELDS,
    DatasetMeta,
    Field,
    meta_from_attrs,
    meta_to_attrs,
)
from hdril.errors import DatasetError

STR_DTYPE = h5py.string_dtype()


def _dtype(field: Field) -> np.dtype | h5py.Datatype:
    return STR_DTYPE if field.dtype == "str" else np.dtype(field.dtype)


def _shape(field: Field, dims: Mapping[str, int]) -> tuple[int, ...]:
    return tuple(dims[s] if isinstance(s, str) else s for s in field.shape)


class DatasetWriter:
    """The only writer of one file. Use ``create`` for a new file, ``resume`` to continue one."""

    def __init__(self, path: Path, handle: h5py.File, meta: DatasetMeta) -> None:
        self.path = path
        self._file = handle
        self.meta = meta

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, meta: DatasetMeta) -> DatasetWriter:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            handle = h5py.File(path, "x")  # fails if the file exists: nothing is overwritten
        except FileExistsError:
            raise DatasetError(f"{path} already exists; refusing to overwrite it") from None
        handle.attrs.update(meta_to_attrs(meta))
        dims = meta.dims()
        demos = handle.create_group("demos")
        for field in DEMO_FIELDS:
            shape = _shape(field, dims)
            demos.create_dataset(
                field.name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=_dtype(field),
                chunks=(16, *shape),
            )
        failures = handle.create_group("failures")
        for field in FAILURE_FIELDS:
            failures.create_dataset(
                field.name, shape=(0,), maxshape=(None,), dtype=_dtype(field), chunks=(256,)
            )
        handle.flush()
        return cls(path, handle, meta)

    @classmethod
    def resume(cls, path: str | Path) -> DatasetWriter:
        """Open an existing file for appending, dropping rows of an interrupted append."""
        path = Path(path)
        check_header(path)
        handle = h5py.File(path, "r+")
        meta = meta_from_attrs(handle.attrs)
        committed = {"demos": meta.num_demos, "failures": meta.attempts - meta.successes}
        for group, rows in committed.items():
            for dataset in handle[group].values():
                if dataset.shape[0] > rows:
                    dataset.resize(rows, axis=0)
                elif dataset.shape[0] < rows:
                    handle.close()
                    raise DatasetError(
                        f"{path}: {group}/{dataset.name.rsplit('/', 1)[-1]} has "
                        f"{dataset.shape[0]} rows but the file records {rows}; it is corrupt"
                    )
        handle.flush()
        return cls(path, handle, meta)

    # -- writing ---------------------------------------------------------------------------
    def present_indices(self) -> np.ndarray:
        return np.asarray(self._file["demos/index"][: self.meta.num_demos], dtype=np.int64)

    def set_target_demos(self, target: int) -> None:
        self._set_meta(target_demos=int(target))
        self._file.attrs["target_demos"] = int(target)
        self._file.flush()

    def append(
        self,
        demo: Mapping[str, np.ndarray | int],
        failures: Sequence[tuple[int, int, str]] = (),
    ) -> None:
        """Write one successful demo and the failed attempts that preceded it, then commit."""
        n = self.meta.num_demos
        demos = self._file["demos"]
        for field in DEMO_FIELDS:
            dataset = demos[field.name]
            dataset.resize(n + 1, axis=0)
            dataset[n] = demo[field.name]
        f = self.meta.attempts - self.meta.successes
        if failures:
            group = self._file["failures"]
            for column, field in enumerate(FAILURE_FIELDS):
                dataset = group[field.name]
                dataset.resize(f + len(failures), axis=0)
                dataset[f:] = [row[column] for row in failures]
        self._set_meta(
            num_demos=n + 1,
            attempts=self.meta.attempts + len(failures) + 1,
            successes=self.meta.successes + 1,
        )
        attrs = self._file.attrs
        attrs["attempts"] = self.meta.attempts
        attrs["successes"] = self.meta.successes
        attrs["num_demos"] = self.meta.num_demos  # the commit marker, written last
        self._file.flush()

    def _set_meta(self, **changes: int) -> None:
        self.meta = dataclasses.replace(self.meta, **changes)

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
