"""Writes exported demos as a robomimic HDF5 dataset, for robomimic's own loader and trainers.

robomimic (0.3.x) reads one layout, checked against its ``utils/dataset.py``, ``file_utils.py``
and ``scripts/train.py``:

- ``data`` holds one group per demo named ``demo_<k>``: robomimic sorts demos by the integer
  after ``demo_``, so no other name is accepted. ``data.attrs["total"]`` is the number of samples
  and ``data.attrs["env_args"]`` a JSON string ``{"env_name", "type", "env_kwargs"}``; type 2 is
  robomimic's ``EnvType.GYM_TYPE``, which builds the env with ``gym.make(env_name, **kwargs)``.
- each demo has ``obs/<key>`` and ``next_obs/<key>`` (T, ...) per observation key, ``actions``
  (T, A), ``rewards`` (T,), ``dones`` (T,), ``states`` (T, S) and ``attrs["num_samples"] = T``.
  ``get_shape_metadata_from_dataset`` takes the action width and observation shapes from the
  first group under ``data``, so ``data`` holds demo groups and nothing else.
- ``mask/<filter key>`` is an array of demo names as bytes, the subsets that
  ``train.hdf5_filter_key`` and ``train.hdf5_validation_filter_key`` select.

Everything hdril-specific (demo index, start parameters, the names of every feature and action
column, the split seed) rides along as attributes robomimic ignores, so an export can be traced
back to its source file and its starts replayed in hdril's gymnasium env.

The file is written under a temporary name beside ``out`` and moved into place only when
complete, so a failure (a bad demo, a full disk, an interrupt) never leaves half a file at
``out``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import secrets
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np

from hdril.data.writer import WRITE_ERRORS, close_quietly, write_error_reason
from hdril.errors import HdrilError, WriteFailed

if TYPE_CHECKING:
    from hdril.data.export.demos import ExportDemo, ExportInfo

# robomimic's EnvType.GYM_TYPE (robomimic/envs/env_base.py).
ROBOMIMIC_GYM_TYPE = 2

# Splits ExportDemo.split can take; each becomes a robomimic filter key under ``mask/``.
SPLITS = ("train", "valid", "test")

# robomimic sorts demos by ``int(name[5:])``: any other name breaks its loader.
_DEMO_NAME = re.compile(r"demo_(0|[1-9][0-9]*)")


def env_args(info: ExportInfo) -> dict[str, Any]:
    """The ``data.attrs["env_args"]`` robomimic reads to rebuild the env (rollouts, playback)."""
    return {"env_name": info.env_id, "type": ROBOMIMIC_GYM_TYPE, "env_kwargs": info.env_kwargs}


def write_robomimic(
    info: ExportInfo, demos: Iterable[ExportDemo], out: Path, *, overwrite: bool = False
) -> Path:
    """Write ``demos`` (consumed one at a time, so memory stays one demo) to ``out``.

    Raises ``HdrilError`` if ``out`` exists and ``overwrite`` is false, if a demo is inconsistent
    with ``info`` (wrong widths, lengths that disagree, a name robomimic cannot sort), and
    ``WriteFailed`` if the disk refuses the writes; ``out`` is then untouched either way.
    """
    out = Path(out)
    _check_target(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    # A fresh name per call (two exports to one target never share it), created by HDF5 itself
    # so the file gets the usual permissions rather than a private temporary file's.
    tmp = out.with_name(f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with _writing(out):
            handle = h5py.File(tmp, "x")
        try:
            _write(handle, info, demos, out)
            with _writing(out):
                handle.flush()  # raises on a failed write, where close() would only print it
        except BaseException:
            close_quietly(handle)
            raise
        with _writing(out):
            handle.close()
            _move_into_place(tmp, out, overwrite)
    finally:
        tmp.unlink(missing_ok=True)
    return out


@contextlib.contextmanager
def _writing(out: Path) -> Iterator[None]:
    """Report HDF5's write errors (a full disk, a read-only folder) as ``WriteFailed``.

    Only the HDF5 calls are wrapped: an error raised while producing a demo (the simulator,
    the source file) passes through as it is, not disguised as a write failure.
    """
    try:
        yield
    except WRITE_ERRORS as exc:
        raise WriteFailed(
            f"{out}: writing the robomimic export failed ({write_error_reason(exc)})"
        ) from None


def _check_target(out: Path, overwrite: bool) -> None:
    if out.is_dir():
        raise HdrilError(f"{out}: is a directory; give a file path for the robomimic export")
    if out.exists() and not overwrite:
        raise _exists(out)


def _exists(out: Path) -> HdrilError:
    return HdrilError(f"{out} already exists; refusing to overwrite it (--overwrite replaces it)")


def _move_into_place(tmp: Path, out: Path, overwrite: bool) -> None:
    """Rename the finished file onto ``out``; without ``overwrite``, never replace a file that
    appeared at ``out`` while the export ran (a hard link fails if the name is taken)."""
    if overwrite:
        os.replace(tmp, out)
        return
    try:
        os.link(tmp, out)
    except FileExistsError:
        raise _exists(out) from None
    except OSError:  # a filesystem without hard links: check, then rename
        _check_target(out, overwrite=False)
        os.replace(tmp, out)


def _write(handle: h5py.File, info: ExportInfo, demos: Iterable[ExportDemo], out: Path) -> None:
    with _writing(out):
        data = handle.create_group("data")
        data.attrs["env_args"] = json.dumps(env_args(info))
        data.attrs["hdril_info"] = json.dumps(_info_attrs(info))
    names: dict[str, list[str]] = {split: [] for split in SPLITS}
    seen: set[str] = set()
    total = 0
    for demo in demos:
        _check_demo(info, demo, seen)
        seen.add(demo.name)
        names[demo.split].append(demo.name)
        with _writing(out):
            total += _write_demo(data, info, demo)
    if not seen:
        raise HdrilError(f"{info.source}: no demos to export")
    with _writing(out):
        data.attrs["total"] = total
        mask = handle.create_group("mask")
        for split in _mask_splits(names):
            # robomimic decodes each entry with bytes.decode("utf-8"): fixed-width byte strings.
            mask.create_dataset(split, data=np.array(names[split], dtype="S"))


def _mask_splits(names: dict[str, list[str]]) -> list[str]:
    """Filter keys to write: every split that has demos, and both ``train`` and ``valid`` in a
    training file (an empty ``valid`` says "no validation demos" rather than a missing key)."""
    splits = [split for split in SPLITS if names[split]]
    if names["train"] or names["valid"]:
        splits = sorted({*splits, "train", "valid"}, key=SPLITS.index)
    return splits


def _info_attrs(info: ExportInfo) -> dict[str, Any]:
    attrs = dataclasses.asdict(info)
    attrs["observation_names"] = {k: list(v) for k, v in info.observation_names.items()}
    attrs["action_names"] = list(info.action_names)
    return attrs


def _check_demo(info: ExportInfo, demo: ExportDemo, seen: set[str]) -> None:
    """Reject what would make a file robomimic misreads rather than refuses."""
    where = f"{info.source}: demo {demo.name} (index {demo.index})"
    if not _DEMO_NAME.fullmatch(demo.name):
        raise HdrilError(f"{where}: robomimic needs demo names 'demo_<k>'")
    if demo.name in seen:
        raise HdrilError(f"{where}: the name appears twice")
    if demo.split not in SPLITS:
        raise HdrilError(f"{where}: unknown split {demo.split!r} (expected one of {SPLITS})")
    if "state" not in info.observation_names:
        raise HdrilError(f"{where}: no 'state' observation to store as robomimic's states")
    ticks = len(demo.actions)
    if ticks < 1:
        raise HdrilError(f"{where}: no ticks")
    expected = {
        "actions": (ticks, len(info.action_names)),
        "rewards": (ticks,),
        "dones": (ticks,),
        "primitive": (ticks,),
        "phase": (ticks,),
    }
    for prefix, obs in (("obs", demo.observations), ("next_obs", demo.next_observations)):
        if set(obs) != set(info.observation_names):
            raise HdrilError(
                f"{where}: {prefix} keys {sorted(obs)} differ from the export's "
                f"{sorted(info.observation_names)}"
            )
        for key, columns in info.observation_names.items():
            expected[f"{prefix}/{key}"] = (ticks, len(columns))
    for key, shape in expected.items():
        got = np.shape(_field(demo, key))
        if got != shape:
            raise HdrilError(f"{where}: {key} has shape {got}, expected {shape}")


def _field(demo: ExportDemo, key: str) -> np.ndarray:
    prefix, _, name = key.partition("/")
    if prefix == "obs":
        return demo.observations[name]
    if prefix == "next_obs":
        return demo.next_observations[name]
    return getattr(demo, key)


def _write_demo(data: h5py.Group, info: ExportInfo, demo: ExportDemo) -> int:
    group = data.create_group(demo.name)
    ticks = len(demo.actions)
    for prefix, obs in (("obs", demo.observations), ("next_obs", demo.next_observations)):
        sub = group.create_group(prefix)
        for key in info.observation_names:
            sub.create_dataset(key, data=np.asarray(obs[key], dtype=np.float64))
    group.create_dataset("actions", data=np.asarray(demo.actions, dtype=np.float64))
    group.create_dataset("rewards", data=np.asarray(demo.rewards, dtype=np.float64))
    group.create_dataset("dones", data=np.asarray(demo.dones, dtype=np.int64))
    # robomimic's "states" are the simulator state before each tick (for its playback tools);
    # hdril's nearest is the state features (gripper and object poses), stored again under
    # that name. The arms' joints are obs/joint_positions; a demo's exact start is
    # hdril_parameters, through the env's reset.
    group.create_dataset("states", data=np.asarray(demo.observations["state"], dtype=np.float64))
    group.create_dataset("primitive", data=np.asarray(demo.primitive, dtype=np.int64))
    group.create_dataset("phase", data=np.asarray(demo.phase, dtype=np.int64))
    group.attrs["num_samples"] = ticks
    group.attrs["hdril_index"] = int(demo.index)
    group.attrs["hdril_split"] = demo.split
    group.attrs["hdril_parameters"] = np.asarray(demo.parameters, dtype=np.float64)
    return ticks
