"""Appends demonstrations to a dataset file one at a time, each append a small commit.

Rows are written and flushed first and ``num_demos`` is raised last, then the file is flushed
again; a process that dies mid-append leaves rows past ``num_demos`` that the next ``resume``
trims. So a crash loses at most the demos that were not yet appended. Each dataset is flushed
explicitly because HDF5 otherwise writes a dataset's chunks when its handle is released, where a
failed write (a full disk) is only printed, not raised: the rows would be committed as zeros.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import os
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType

import h5py
import numpy as np

from hdril.data.reader import check_header, is_lock_error
from hdril.data.schema import (
    DEMO_FIELDS,
    FAILURE_FIELDS,
    FORMAT_VERSION,
    V1_DEFAULTS,
    DatasetMeta,
    Field,
    meta_from_attrs,
    meta_to_attrs,
)
from hdril.errors import DatasetError, WriteFailed

# What an append needs beyond new chunks: metadata, B-tree nodes, failure reasons.
SPACE_SLACK_BYTES = 256 * 1024

# h5py reports a failed write as OSError or, from a flush or a released handle, RuntimeError.
WRITE_ERRORS = (OSError, RuntimeError)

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
        self._failed = False

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, meta: DatasetMeta) -> DatasetWriter:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            handle = h5py.File(path, "x")  # fails if the file exists: nothing is overwritten
        except FileExistsError:
            raise DatasetError(f"{path} already exists; refusing to overwrite it") from None
        except OSError as exc:
            raise DatasetError(
                f"{path}: cannot create the file ({write_error_reason(exc)})"
            ) from None
        try:
            cls._lay_out(handle, meta)
        except BaseException as exc:
            # A half-made file would block the next run as "exists with a different ...".
            close_quietly(handle)
            path.unlink(missing_ok=True)
            if isinstance(exc, WRITE_ERRORS):
                raise DatasetError(
                    f"{path}: cannot write the file ({write_error_reason(exc)})"
                ) from None
            raise
        return cls(path, handle, meta)

    @staticmethod
    def _lay_out(handle: h5py.File, meta: DatasetMeta) -> None:
        handle.attrs.update(meta_to_attrs(meta))
        demos = handle.create_group("demos")
        for field in DEMO_FIELDS:
            _create_demo_field(demos, field, meta)
        failures = handle.create_group("failures")
        for field in FAILURE_FIELDS:
            failures.create_dataset(
                field.name, shape=(0,), maxshape=(None,), dtype=_dtype(field), chunks=(256,)
            )
        handle.flush()

    @classmethod
    def resume(cls, path: str | Path) -> DatasetWriter:
        """Open an existing file for appending, dropping rows of an interrupted append."""
        path = Path(path)
        check_header(path)
        try:
            handle = h5py.File(path, "r+")
        except OSError as exc:
            if is_lock_error(exc):
                raise DatasetError(
                    f"{path}: in use by another process (HDF5 file lock); it cannot be appended "
                    "to until that process closes it"
                ) from None
            raise DatasetError(
                f"{path}: cannot open it for appending ({write_error_reason(exc)})"
            ) from None
        meta = meta_from_attrs(handle.attrs)
        if meta.format_version == 1:
            meta = _upgrade_v1(handle, meta)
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
        """Write one successful demo and the failed attempts that preceded it, then commit.

        Raises ``DatasetError`` if the rows cannot be written (e.g. the disk is full); the file
        then still holds exactly the demos committed before, and the writer refuses more.
        """
        if self._failed:
            raise DatasetError(f"{self.path}: an earlier write failed; reopen the file to resume")
        n = self.meta.num_demos
        self._check_space(n)
        handles: list[h5py.Group | h5py.Dataset] = []
        try:
            self._write_rows(n, demo, failures, handles)
            for handle in handles:
                if isinstance(handle, h5py.Dataset):
                    handle.flush()
            self._file.flush()
            attrs = self._file.attrs
            attrs["attempts"] = self.meta.attempts + len(failures) + 1
            attrs["successes"] = self.meta.successes + 1
            attrs["num_demos"] = n + 1  # the commit marker, written last
            self._file.flush()
        except WRITE_ERRORS as exc:
            self._failed = True
            reason = write_error_reason(exc)
            raise WriteFailed(
                f"{self.path}: writing demo {int(demo['index'])} failed ({reason}); the "
                f"file keeps its {n} complete demos; free space and run the same command to "
                "finish it"
            ) from None
        finally:
            handles.clear()
        self._set_meta(
            num_demos=n + 1,
            attempts=self.meta.attempts + len(failures) + 1,
            successes=self.meta.successes + 1,
        )

    def _write_rows(
        self,
        n: int,
        demo: Mapping[str, np.ndarray | int],
        failures: Sequence[tuple[int, int, str]],
        handles: list[h5py.Group | h5py.Dataset],
    ) -> None:
        demos = self._file["demos"]
        handles.append(demos)
        for field in DEMO_FIELDS:
            dataset = demos[field.name]
            handles.append(dataset)
            dataset.resize(n + 1, axis=0)
            dataset[n] = demo[field.name]
        f = self.meta.attempts - self.meta.successes
        if failures:
            group = self._file["failures"]
            handles.append(group)
            for column, field in enumerate(FAILURE_FIELDS):
                dataset = group[field.name]
                handles.append(dataset)
                dataset.resize(f + len(failures), axis=0)
                dataset[f:] = [row[column] for row in failures]

    def _check_space(self, n: int) -> None:
        """Refuse an append the disk cannot hold, before HDF5 is left with a failed write.

        A demo that starts a new chunk needs a whole chunk of every field; the others rewrite
        chunks already allocated. The slack covers the metadata and failure reasons.
        """
        demos = self._file["demos"]
        needed = SPACE_SLACK_BYTES
        for field in DEMO_FIELDS:
            dataset = demos[field.name]
            rows = dataset.chunks[0]
            if n % rows == 0:
                row_items = int(np.prod(dataset.shape[1:], dtype=np.int64))
                needed += rows * row_items * dataset.dtype.itemsize
        free = shutil.disk_usage(self.path.parent).free
        if free < needed:
            raise WriteFailed(
                f"{self.path}: only {free / 1e6:.2f} MB free on its disk, demo {n + 1} needs "
                f"about {needed / 1e6:.2f} MB; the file keeps its {n} complete demos; free "
                "space and run the same command to finish it"
            )

    def _abandon(self) -> None:
        """Close after a failed write without HDF5 retrying it later, at interpreter exit."""
        close_quietly(self._file)

    def _set_meta(self, **changes: int) -> None:
        self.meta = dataclasses.replace(self.meta, **changes)

    def close(self) -> None:
        if not self._file.id.valid:
            return
        if self._failed:
            self._abandon()
            return
        try:
            self._file.close()
        except WRITE_ERRORS as exc:
            raise DatasetError(
                f"{self.path}: closing the file failed ({write_error_reason(exc)})"
            ) from None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _create_demo_field(demos: h5py.Group, field: Field, meta: DatasetMeta, rows: int = 0) -> None:
    shape = _shape(field, meta.dims())
    demos.create_dataset(
        field.name,
        shape=(rows, *shape),
        maxshape=(None, *shape),
        dtype=_dtype(field),
        chunks=(16, *shape),
        fletcher32=True,  # a checksum per chunk: damaged bytes fail loudly on reading
    )


def _upgrade_v1(handle: h5py.File, meta: DatasetMeta) -> DatasetMeta:
    """Make a version-1 file appendable as version 2: add the fields it lacks, holding the
    value every version-1 demo has, and the attributes. Nothing already written changes."""
    demos = handle["demos"]
    rows = demos["index"].shape[0]
    for field in DEMO_FIELDS:
        if field.name in V1_DEFAULTS and field.name not in demos:
            _create_demo_field(demos, field, meta, rows)
            if rows:
                demos[field.name][:] = V1_DEFAULTS[field.name]
    meta = dataclasses.replace(meta, format_version=FORMAT_VERSION)
    handle.attrs.update(meta_to_attrs(meta))
    handle.flush()
    return meta


def write_error_reason(exc: BaseException) -> str:
    """The useful part of an HDF5 error: 'No space left on device' rather than its whole dump."""
    text = str(exc)
    if "error message = '" in text:
        return text.split("error message = '", 1)[1].split("'", 1)[0]
    errno = getattr(exc, "errno", None)
    if errno:
        return os.strerror(errno)
    return text.splitlines()[0] if text else type(exc).__name__


def close_quietly(handle: h5py.File) -> None:
    """Close a file whose buffered writes failed: HDF5 retries each one as its objects are
    released and h5py prints every failure; the caller has reported the error once already."""
    previous = sys.unraisablehook
    sys.unraisablehook = lambda _: None
    try:
        with contextlib.suppress(*WRITE_ERRORS):
            handle.close()
        gc.collect()
    finally:
        sys.unraisablehook = previous
