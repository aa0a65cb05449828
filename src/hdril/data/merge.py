"""Joins shard files (``generate --shard K/N`` on several machines) into one dataset."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hdril.data.reader import DemoDataset
from hdril.data.schema import DEMO_FIELDS, FORMAT_VERSION, DatasetMeta, config_fingerprint
from hdril.data.writer import DatasetWriter
from hdril.errors import DatasetError, HdrilError

MUST_AGREE = (
    "task",
    "split",
    "root_seed",
    "target_demos",
    "feature_names",
    "primitive_names",
    "primitive_sequences",
)


def merge_datasets(
    sources: list[Path], out: Path, *, allow_incomplete: bool = False
) -> DatasetMeta:
    """Write the union of ``sources`` to ``out`` (which must not exist), sorted by demo index."""
    if not sources:
        raise HdrilError("merge needs at least one input file")
    if out.exists():
        raise DatasetError(f"{out} already exists; refusing to overwrite it")
    datasets = [DemoDataset(p) for p in sources]
    first = datasets[0].meta
    for ds in datasets[1:]:
        for name in MUST_AGREE:
            if getattr(ds.meta, name) != getattr(first, name):
                raise HdrilError(
                    f"cannot merge {ds.path} with {datasets[0].path}: they differ in {name} "
                    f"({getattr(ds.meta, name)!r} vs {getattr(first, name)!r})"
                )
        if config_fingerprint(ds.meta.generator_config) != config_fingerprint(
            first.generator_config
        ):
            raise HdrilError(
                f"cannot merge {ds.path} with {datasets[0].path}: different generator config"
            )
    shards = [tuple(ds.meta.shard) for ds in datasets]
    if len(set(shards)) != len(shards):
        raise HdrilError(f"the same shard appears twice among the inputs: {shards}")
    arrays = [ds.load() for ds in datasets]
    index = np.concatenate([a.index for a in arrays])
    if np.unique(index).size != index.size:
        raise HdrilError("the inputs overlap: some demo indices appear in more than one file")
    missing = np.setdiff1d(np.arange(first.target_demos), index)
    if missing.size and not allow_incomplete:
        raise HdrilError(
            f"the inputs hold {index.size} of {first.target_demos} demos "
            f"(missing e.g. {missing[:5].tolist()}); finish the shards or pass --allow-incomplete"
        )
    order = np.argsort(index, kind="stable")
    merged = dataclasses.replace(
        first,
        format_version=FORMAT_VERSION,
        shard=(1, 1),
        num_demos=0,
        attempts=0,
        successes=0,
    )
    failures_by_index: dict[int, list[tuple[int, int, str]]] = {}
    for ds in datasets:
        for row in ds.failures():
            failures_by_index.setdefault(row[0], []).append(row)
    columns = {f.name: np.concatenate([getattr(a, f.name) for a in arrays]) for f in DEMO_FIELDS}
    tmp = out.with_name(out.name + ".tmp")
    tmp.unlink(missing_ok=True)
    try:
        with DatasetWriter.create(tmp, merged) as writer:
            for row in order:
                demo = {name: values[row] for name, values in columns.items()}
                writer.append(demo, failures_by_index.get(int(index[row]), []))
            merged = writer.meta
    except BaseException:
        tmp.unlink(missing_ok=True)  # only complete merges reach ``out``
        raise
    tmp.rename(out)
    return merged
