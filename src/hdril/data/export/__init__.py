"""Datasets in the formats other frameworks train from: robomimic's HDF5 and LeRobot's layout.

``demos.read_export`` turns an hdril dataset into format-free transitions (observation before
each action, the action, the next observation, sparse reward, done, the DataModule's split);
each format module only lays them out.
"""

from __future__ import annotations

from pathlib import Path

from hdril.errors import HdrilError

FORMATS = ("robomimic", "lerobot")


def export_dataset(
    dataset: Path,
    fmt: str,
    out: Path,
    *,
    val_fraction: float = 0.1,
    split_seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Write ``dataset`` in format ``fmt`` to ``out``; returns the path written."""
    from hdril.data.export.demos import read_export

    if fmt not in FORMATS:
        raise HdrilError(f"unknown export format {fmt!r}; one of {', '.join(FORMATS)}")
    if not 0.0 <= val_fraction < 1.0:
        raise HdrilError(f"--val-fraction must be in [0, 1), got {val_fraction}")
    if Path(out).resolve() == Path(dataset).resolve():
        raise HdrilError(f"--out {out} is the dataset itself; give another path")
    info, demos = read_export(dataset, val_fraction=val_fraction, split_seed=split_seed)
    if fmt == "robomimic":
        from hdril.data.export.robomimic import write_robomimic

        return write_robomimic(info, demos, out, overwrite=overwrite)
    from hdril.data.export.lerobot import write_lerobot

    return write_lerobot(info, demos, out, overwrite=overwrite)
