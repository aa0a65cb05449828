"""Export hdril demonstrations as a LeRobot dataset (codebase version v3.0, as lerobot 0.4.x reads).

The layout is LeRobot's own, so that ``LeRobotDataset(repo_id, root=out)`` opens the export with
no conversion and no hub access::

    out/
      meta/info.json                               format version, fps, features, splits
      meta/stats.json                              per feature: min max mean std count q01..q99
      meta/tasks.parquet                           the task string (pandas index) -> task_index
      meta/episodes/chunk-000/file-000.parquet     one row per episode: length, frame range,
                                                   data file, per-episode stats, hdril columns
      data/chunk-000/file-000.parquet              one row per frame

Per frame: ``observation.state`` is every observation of the demo concatenated (the state
features, then the 18 joint positions: what a policy sees before action t), ``action`` the 16
commands, ``next.reward`` / ``next.done`` what followed action t, plus ``primitive_index`` and
``phase_index`` (hdril's hierarchy, which LeRobot's policies ignore: only ``observation.*`` and
``action`` keys become policy features). No videos: the datasets are state-only.

Episodes are ordered train, then valid, then test (each in source order), so that every split
is one ``"start:stop"`` range in ``info.json``'s ``splits``; the hdril demo index of every
episode is kept in the episodes metadata (``hdril/demo_index``), with its split and its start
parameters, so an episode can be traced back to the HDF5 file and replayed in the simulator.

Statistics are exact over the export (numpy on the values as stored, in float64), not LeRobot's
histogram estimates: quantiles come from ``np.quantile``. Everything is first written into a
temporary directory beside ``out`` and renamed into place, so a failure leaves no half dataset.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hdril import jsonsafe
from hdril.errors import HdrilError

if TYPE_CHECKING:
    from hdril.data.export.demos import ExportDemo, ExportInfo

CODEBASE_VERSION = "v3.0"
"""The LeRobot dataset format written (``lerobot.datasets.lerobot_dataset.CODEBASE_VERSION``)."""

DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"

CHUNKS_SIZE = 1000
"""Files per chunk folder (LeRobot's default, recorded in info.json)."""
DATA_FILES_SIZE_IN_MB = 100
"""A data file is closed once its frames would pass this size (LeRobot's default)."""
VIDEO_FILES_SIZE_IN_MB = 200
"""Recorded in info.json for LeRobot's sake; this export has no videos."""

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
"""The quantiles LeRobot 0.4 keeps in its stats (``q01`` ... ``q99``), which some of its
normalisation modes read."""

SPLIT_ORDER = ("train", "valid", "test")
ROBOT_TYPE = "bimanual_panda"

TASK_STRINGS = {
    "table_lift": "lift the table onto the platform",
    "peg_in_hole": "insert the peg into the dock and lift the tables",
    "table_lift_wide": "lift the table onto the platform, wherever each stands",
    "peg_in_hole_wide": "join the tables at the marked spot with the peg in the dock and lift them",
    "table_lift_turn": "turn the table straight if it stands askew, then lift it onto the platform",
}
"""The natural-language task of each hdril task (LeRobot's language-conditioned policies read
it as ``item["task"]``)."""

_INDEX_COLUMN = "__index_level_0__"
"""Where pandas keeps an unnamed index in parquet: LeRobot's tasks table is a DataFrame whose
index is the task string, and it reads it back with ``pandas.read_parquet``."""


def task_string(task: str) -> str:
    """The task sentence for hdril task ``task``; an unknown task reads as its name in words."""
    return TASK_STRINGS.get(task, task.replace("_", " "))


@dataclass(frozen=True)
class _Episode:
    """One demo's frames as LeRobot stores them (float32 vectors, bool done)."""

    name: str
    demo_index: int
    split: str
    parameters: np.ndarray  # (P,) float64
    state: np.ndarray  # (T, D) float32
    action: np.ndarray  # (T, A) float32
    reward: np.ndarray  # (T,) float32
    done: np.ndarray  # (T,) bool
    primitive: np.ndarray  # (T,) int64
    phase: np.ndarray  # (T,) int64

    @property
    def length(self) -> int:
        return int(self.state.shape[0])


def write_lerobot(
    info: ExportInfo, demos: Iterable[ExportDemo], out: Path, *, overwrite: bool = False
) -> Path:
    """Write ``demos`` as a LeRobot v3.0 dataset at ``out`` and return ``out``.

    ``out`` must not exist, unless ``overwrite``; even then only a LeRobot dataset (a folder
    with ``meta/info.json``) or an empty folder is replaced, never some other folder that a
    mistyped path named. The demos are held in memory until all are read, because the episode
    order (train first) and the exact quantiles both need the whole export.
    """
    out = Path(out)
    _check_target(out, overwrite)
    observation_keys = tuple(info.observation_names)
    state_names = [name for key in observation_keys for name in info.observation_names[key]]
    action_names = list(info.action_names)
    episodes = _collect(demos, observation_keys, len(state_names), len(action_names))
    if not episodes:
        raise HdrilError(f"{info.source}: no demos to export")

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        try:
            _write_tree(tmp, info, episodes, state_names, action_names)
            _move_into_place(tmp, out, overwrite)
        except OSError as exc:  # a full disk, a permission; pyarrow's IO errors are OSErrors
            raise HdrilError(f"{out}: could not write the LeRobot dataset ({exc})") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _check_target(out: Path, overwrite: bool) -> None:
    """Refuse to write over anything unless asked, and never over a folder that isn't ours."""
    if not out.exists() and not out.is_symlink():
        return
    if not overwrite:
        raise HdrilError(f"{out}: already exists; pass overwrite to replace it")
    if not out.is_dir() or out.is_symlink():
        raise HdrilError(f"{out}: exists and is not a folder; not replacing it")
    if not (out / INFO_PATH).is_file() and any(out.iterdir()):
        raise HdrilError(
            f"{out}: a folder that is not a LeRobot dataset (no {INFO_PATH}); not replacing it"
        )


def _move_into_place(tmp: Path, out: Path, overwrite: bool) -> None:
    """Rename the finished tree to ``out``; an old ``out`` is moved aside first and only
    removed once the new one is in place, so a failed rename restores it."""
    if not out.exists():
        tmp.rename(out)
        return
    if not overwrite:  # appeared while we were writing
        raise HdrilError(f"{out}: already exists; pass overwrite to replace it")
    aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    aside.rmdir()
    out.rename(aside)
    try:
        tmp.rename(out)
    except BaseException:
        aside.rename(out)
        raise
    shutil.rmtree(aside, ignore_errors=True)


def _collect(
    demos: Iterable[ExportDemo], observation_keys: Sequence[str], state_size: int, action_size: int
) -> list[_Episode]:
    """Convert and check every demo, then order them train, valid, test (stable)."""
    episodes = [_episode(demo, observation_keys, state_size, action_size) for demo in demos]
    for episode in episodes:
        if episode.split not in SPLIT_ORDER:
            raise HdrilError(
                f"{episode.name}: unknown split {episode.split!r}; one of {', '.join(SPLIT_ORDER)}"
            )
    return sorted(episodes, key=lambda episode: SPLIT_ORDER.index(episode.split))


def _episode(
    demo: ExportDemo, observation_keys: Sequence[str], state_size: int, action_size: int
) -> _Episode:
    try:
        parts = [np.asarray(demo.observations[key], dtype=np.float32) for key in observation_keys]
    except KeyError as exc:
        raise HdrilError(f"{demo.name}: no observation {exc.args[0]!r}") from None
    length = int(np.asarray(demo.actions).shape[0])
    if length == 0:
        raise HdrilError(f"{demo.name}: no ticks")
    parts = [part[:, None] if part.shape == (length,) else part for part in parts]
    for key, part in zip(observation_keys, parts):
        if part.ndim != 2 or part.shape[0] != length:
            raise HdrilError(
                f"{demo.name}: observation {key!r} has shape {part.shape}, expected ({length}, n)"
            )
    state = np.concatenate(parts, axis=1)
    action = np.asarray(demo.actions, dtype=np.float32)
    if state.shape[1] != state_size:
        raise HdrilError(
            f"{demo.name}: {state.shape[1]} observation values, but {state_size} names"
        )
    if action.shape != (length, action_size):
        raise HdrilError(
            f"{demo.name}: actions of shape {action.shape}, expected ({length}, {action_size})"
        )
    if not (np.isfinite(state).all() and np.isfinite(action).all()):
        raise HdrilError(f"{demo.name}: observations or actions are not finite")
    columns = {
        "rewards": np.asarray(demo.rewards, dtype=np.float32),
        "dones": np.asarray(demo.dones) != 0,
        "primitive": np.asarray(demo.primitive, dtype=np.int64),
        "phase": np.asarray(demo.phase, dtype=np.int64),
    }
    for key, column in columns.items():
        if column.shape != (length,):
            raise HdrilError(f"{demo.name}: {key} of shape {column.shape}, expected ({length},)")
    return _Episode(
        name=str(demo.name),
        demo_index=int(demo.index),
        split=str(demo.split),
        parameters=np.asarray(demo.parameters, dtype=np.float64).reshape(-1),
        state=state,
        action=action,
        reward=columns["rewards"],
        done=columns["dones"],
        primitive=columns["primitive"],
        phase=columns["phase"],
    )


def _features(state_names: list[str], action_names: list[str]) -> dict[str, dict[str, Any]]:
    """info.json's ``features``, in the order of the data columns."""

    def scalar(dtype: str) -> dict[str, Any]:
        return {"dtype": dtype, "shape": [1], "names": None}

    return {
        "observation.state": {
            "dtype": "float32",
            "shape": [len(state_names)],
            "names": state_names,
        },
        "action": {"dtype": "float32", "shape": [len(action_names)], "names": action_names},
        "next.reward": scalar("float32"),
        "next.done": scalar("bool"),
        "primitive_index": scalar("int64"),
        "phase_index": scalar("int64"),
        "timestamp": scalar("float32"),
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
    }


def _frame_columns(
    episode: _Episode, episode_index: int, start: int, fps: int
) -> dict[str, np.ndarray]:
    """The episode's data columns (numpy), keyed by feature name."""
    frames = np.arange(episode.length, dtype=np.int64)
    return {
        "observation.state": episode.state,
        "action": episode.action,
        "next.reward": episode.reward,
        "next.done": episode.done,
        "primitive_index": episode.primitive,
        "phase_index": episode.phase,
        "timestamp": (frames / fps).astype(np.float32),
        "frame_index": frames,
        "episode_index": np.full(episode.length, episode_index, dtype=np.int64),
        "index": start + frames,
        "task_index": np.zeros(episode.length, dtype=np.int64),
    }


def _arrow_column(values: np.ndarray) -> pa.Array:
    """A (T,) column as a plain array, a (T, n) one as fixed-size lists (LeRobot's
    ``datasets.Sequence(length=n)``)."""
    if values.ndim == 1:
        return pa.array(values)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot's statistics of one feature over frames (axis 0), exact.

    Scalars (T,) give (1,)-shaped statistics, vectors (T, n) n-shaped; ``count`` is (1,).
    ``min`` and ``max`` keep the column's dtype (ints stay ints, ``next.done`` bools), as
    LeRobot's own are; the others are float64, quantiles from ``np.quantile`` (linear).
    """
    column = np.asarray(values).reshape(len(values), -1)
    data = column.astype(np.float64)
    stats = {
        "min": column.min(axis=0),
        "max": column.max(axis=0),
        "mean": data.mean(axis=0),
        "std": data.std(axis=0),
        "count": np.array([len(data)], dtype=np.int64),
    }
    for q in QUANTILES:
        stats[f"q{round(q * 100):02d}"] = np.quantile(data, q, axis=0)
    return stats


def _hf_features(features: Mapping[str, Mapping[str, Any]]) -> str:
    """The ``huggingface`` schema metadata that ``datasets`` writes into LeRobot's data files:
    the column types (vectors as fixed-length lists), so that ``datasets`` and the Hub's
    viewer read the file with LeRobot's types even without info.json."""
    hf: dict[str, Any] = {}
    for key, ft in features.items():
        value = {"dtype": ft["dtype"], "_type": "Value"}
        shape = list(ft["shape"])
        hf[key] = value if shape == [1] else {"feature": value, "length": shape[0], "_type": "List"}
    return json.dumps({"info": {"features": hf}})


def _write_tree(
    root: Path,
    info: ExportInfo,
    episodes: list[_Episode],
    state_names: list[str],
    action_names: list[str],
) -> None:
    features = _features(state_names, action_names)
    fps = int(info.fps)
    task = task_string(info.task)
    frame_bytes = sum(
        np.dtype(ft["dtype"]).itemsize * int(np.prod(ft["shape"])) for ft in features.values()
    )
    file_limit = DATA_FILES_SIZE_IN_MB * 1024**2
    schema_metadata = {"huggingface": _hf_features(features)}

    episode_rows: list[dict[str, Any]] = []
    all_columns: dict[str, list[np.ndarray]] = {key: [] for key in features}
    file_tables: list[pa.Table] = []
    file_frames = 0
    chunk_index = file_index = 0
    start = 0

    def flush() -> None:
        path = root / DATA_PATH.format(chunk_index=chunk_index, file_index=file_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        table = pa.concat_tables(file_tables).replace_schema_metadata(schema_metadata)
        pq.write_table(table, path, compression="snappy")
        file_tables.clear()

    for episode_index, episode in enumerate(episodes):
        if file_tables and (file_frames + episode.length) * frame_bytes > file_limit:
            flush()
            file_frames = 0
            file_index += 1
            if file_index == CHUNKS_SIZE:
                chunk_index, file_index = chunk_index + 1, 0
        columns = _frame_columns(episode, episode_index, start, fps)
        file_tables.append(pa.table({key: _arrow_column(value) for key, value in columns.items()}))
        for key, value in columns.items():
            all_columns[key].append(value)
        row: dict[str, Any] = {
            "episode_index": episode_index,
            "tasks": [task],
            "length": episode.length,
            "data/chunk_index": chunk_index,
            "data/file_index": file_index,
            "dataset_from_index": start,
            "dataset_to_index": start + episode.length,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for key, value in columns.items():
            for stat, array in feature_stats(value).items():
                row[f"stats/{key}/{stat}"] = array.tolist()
        row["hdril/name"] = episode.name
        row["hdril/demo_index"] = episode.demo_index
        row["hdril/split"] = episode.split
        row["hdril/parameters"] = episode.parameters.tolist()
        episode_rows.append(row)
        file_frames += episode.length
        start += episode.length
    flush()

    _write_episodes(root, episode_rows)
    _write_tasks(root, [task])
    stats = {
        key: {stat: array.tolist() for stat, array in feature_stats(np.concatenate(parts)).items()}
        for key, parts in all_columns.items()
    }
    _write_json(root / STATS_PATH, stats)
    _write_json(
        root / INFO_PATH,
        {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": ROBOT_TYPE,
            "total_episodes": len(episodes),
            "total_frames": start,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": fps,
            "splits": _split_ranges(episodes),
            "data_path": DATA_PATH,
            "video_path": None,
            "features": features,
            "hdril": _hdril_info(info, observation_keys=list(info.observation_names)),
        },
    )


def _split_ranges(episodes: list[_Episode]) -> dict[str, str]:
    """``{"train": "0:N", "valid": "N:M", ...}`` for the splits present (episodes are sorted)."""
    ranges: dict[str, str] = {}
    for split in SPLIT_ORDER:
        where = [i for i, episode in enumerate(episodes) if episode.split == split]
        if where:
            ranges[split] = f"{where[0]}:{where[-1] + 1}"
    return ranges


def _hdril_info(info: ExportInfo, observation_keys: list[str]) -> dict[str, Any]:
    """What LeRobot has no field for: how to rebuild the environment and where the data came
    from (LeRobot ignores unknown keys of info.json)."""
    return {
        "task": info.task,
        "env_id": info.env_id,
        "env_kwargs": info.env_kwargs,
        "num_ticks": int(info.num_ticks),
        "num_demos": int(info.num_demos),
        "source": str(info.source),
        "source_split": str(info.source_split),
        "split_seed": int(info.split_seed),
        "val_fraction": float(info.val_fraction),
        "observation_keys": observation_keys,
        "observation_sizes": {key: len(info.observation_names[key]) for key in observation_keys},
    }


def _write_episodes(root: Path, rows: list[dict[str, Any]]) -> None:
    columns = {key: [row[key] for row in rows] for key in rows[0]}
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    types: dict[str, pa.DataType] = {}
    for key in columns:
        if key.startswith("stats/") and key.rsplit("/", 1)[-1] not in ("min", "max", "count"):
            types[key] = pa.list_(pa.float64())  # mean, std and quantiles of int columns too
        elif key == "hdril/parameters":
            types[key] = pa.list_(pa.float64())
    table = pa.table(
        {key: pa.array(values, type=types.get(key)) for key, values in columns.items()}
    )
    pq.write_table(table, path, compression="snappy")


def _write_tasks(root: Path, tasks: list[str]) -> None:
    """The tasks table as pandas writes LeRobot's DataFrame (task string as the unnamed index),
    without needing pandas: the pandas schema metadata tells ``read_parquet`` the index."""
    table = pa.table(
        {
            "task_index": pa.array(range(len(tasks)), type=pa.int64()),
            _INDEX_COLUMN: pa.array(tasks, type=pa.string()),
        }
    )
    pandas_meta = {
        "index_columns": [_INDEX_COLUMN],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": _INDEX_COLUMN,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
    path = root / TASKS_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(jsonsafe.dumps(data, indent=4) + "\n", encoding="utf-8")
