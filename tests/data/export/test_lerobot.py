"""The LeRobot export: layout, frames, episode ranges, splits and stats against the source demos,
and what it leaves behind when it refuses or fails. LeRobot's own loader reading it back is the
``peers`` test (tests/peers/test_lerobot_loader.py); this one needs only pyarrow."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hdril.data.export import lerobot
from hdril.data.export.demos import ExportDemo, ExportInfo
from hdril.data.export.lerobot import task_string, write_lerobot
from hdril.errors import HdrilError
from tests.data.export.conftest import VAL_FRACTION

STAT_KEYS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
FRAME_KEYS = (
    "observation.state",
    "action",
    "next.reward",
    "next.done",
    "primitive_index",
    "phase_index",
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
)


@pytest.fixture(scope="module")
def exported(
    source: tuple[ExportInfo, list[ExportDemo]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    info, demos = source
    out = tmp_path_factory.mktemp("lerobot") / "table_lift"
    assert write_lerobot(info, demos, out) == out
    return out


def _info(root: Path) -> dict:
    return json.loads((root / "meta/info.json").read_text())


def _frames(root: Path) -> dict[str, np.ndarray]:
    """Every data file's columns, concatenated in file order, as numpy."""
    tables = [
        pq.read_table(path) for path in sorted((root / "data").glob("chunk-*/file-*.parquet"))
    ]
    columns: dict[str, list[np.ndarray]] = {}
    for table in tables:
        for name in table.column_names:
            columns.setdefault(name, []).append(np.array(table[name].to_pylist()))
    return {name: np.concatenate(parts) for name, parts in columns.items()}


def _episodes(root: Path) -> dict[str, list]:
    return pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pydict()


def _expected_order(demos: list[ExportDemo]) -> list[ExportDemo]:
    order = ("train", "valid", "test")
    return sorted(demos, key=lambda demo: order.index(demo.split))


def test_info_json_describes_the_export(
    exported: Path, source: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    info, demos = source
    meta = _info(exported)
    assert meta["codebase_version"] == "v3.0"
    assert meta["fps"] == info.fps == 10
    assert meta["total_episodes"] == len(demos) == 8
    assert meta["total_frames"] == sum(demo.num_samples for demo in demos)
    assert meta["total_tasks"] == 1
    assert meta["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert meta["video_path"] is None
    assert meta["chunks_size"] == 1000 and meta["data_files_size_in_mb"] == 100
    features = meta["features"]
    assert list(features) == list(FRAME_KEYS)
    state_names = list(info.observation_names["state"]) + list(
        info.observation_names["joint_positions"]
    )
    assert len(state_names) == len(info.observation_names["state"]) + 18
    assert features["observation.state"] == {
        "dtype": "float32",
        "shape": [len(state_names)],
        "names": state_names,
    }
    assert features["action"] == {
        "dtype": "float32",
        "shape": [16],
        "names": list(info.action_names),
    }
    assert features["next.done"] == {"dtype": "bool", "shape": [1], "names": None}
    for key in ("timestamp", "next.reward"):
        assert features[key]["dtype"] == "float32" and features[key]["shape"] == [1]
    for key in ("frame_index", "episode_index", "index", "task_index"):
        assert features[key] == {"dtype": "int64", "shape": [1], "names": None}
    assert meta["hdril"]["env_id"] == info.env_id == "hdril/TableLift-v0"
    assert meta["hdril"]["env_kwargs"] == json.loads(json.dumps(info.env_kwargs))
    assert meta["hdril"]["val_fraction"] == VAL_FRACTION
    assert (exported / "meta/stats.json").is_file()
    assert not list(exported.parent.glob(".table_lift.*")), "a temporary folder was left behind"


def test_frames_equal_the_source_demos_train_first(
    exported: Path, source: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    info, demos = source
    frames = _frames(exported)
    episodes = _episodes(exported)
    ordered = _expected_order(demos)
    assert episodes["hdril/demo_index"] == [demo.index for demo in ordered]
    assert episodes["hdril/split"] == [demo.split for demo in ordered]
    assert episodes["hdril/name"] == [demo.name for demo in ordered]
    assert episodes["episode_index"] == list(range(len(demos)))
    assert frames["index"].tolist() == list(range(len(frames["index"])))
    start = 0
    for k, demo in enumerate(ordered):
        ticks = demo.num_samples
        assert episodes["length"][k] == ticks
        assert (episodes["dataset_from_index"][k], episodes["dataset_to_index"][k]) == (
            start,
            start + ticks,
        )
        assert episodes["tasks"][k] == [task_string(info.task)]
        assert (episodes["data/chunk_index"][k], episodes["data/file_index"][k]) == (0, 0)
        np.testing.assert_array_equal(episodes["hdril/parameters"][k], demo.parameters)
        rows = slice(start, start + ticks)
        state = np.concatenate(
            [demo.observations["state"], demo.observations["joint_positions"]], axis=1
        )
        np.testing.assert_array_equal(frames["observation.state"][rows], state.astype(np.float32))
        np.testing.assert_array_equal(frames["action"][rows], demo.actions.astype(np.float32))
        np.testing.assert_array_equal(frames["next.reward"][rows], demo.rewards)
        np.testing.assert_array_equal(frames["next.done"][rows], demo.dones.astype(bool))
        np.testing.assert_array_equal(frames["primitive_index"][rows], demo.primitive)
        np.testing.assert_array_equal(frames["phase_index"][rows], demo.phase)
        np.testing.assert_array_equal(frames["frame_index"][rows], np.arange(ticks))
        np.testing.assert_array_equal(
            frames["timestamp"][rows], (np.arange(ticks) / info.fps).astype(np.float32)
        )
        assert set(frames["episode_index"][rows].tolist()) == {k}
        assert set(frames["task_index"][rows].tolist()) == {0}
        start += ticks
    assert start == len(frames["index"])


def test_splits_are_ranges_of_the_datamodule_split(
    exported: Path, source: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    _, demos = source
    valid = sorted(demo.index for demo in demos if demo.split == "valid")
    assert len(valid) == 2
    splits = _info(exported)["splits"]
    assert splits == {"train": "0:6", "valid": "6:8"}
    episodes = _episodes(exported)
    lo, hi = (int(x) for x in splits["valid"].split(":"))
    assert sorted(episodes["hdril/demo_index"][lo:hi]) == valid


def test_stats_equal_numpy_on_the_exported_frames(exported: Path) -> None:
    frames = _frames(exported)
    stats = json.loads((exported / "meta/stats.json").read_text())
    assert set(stats) == set(FRAME_KEYS)
    for key, column in frames.items():
        values = column.reshape(len(column), -1)
        as_float = values.astype(np.float64)
        assert list(stats[key]) == list(STAT_KEYS), key
        np.testing.assert_array_equal(stats[key]["min"], values.min(axis=0), err_msg=key)
        np.testing.assert_array_equal(stats[key]["max"], values.max(axis=0), err_msg=key)
        np.testing.assert_allclose(stats[key]["mean"], as_float.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(stats[key]["std"], as_float.std(axis=0), rtol=1e-12, atol=1e-15)
        assert stats[key]["count"] == [len(column)]
        for q in (1, 10, 50, 90, 99):
            np.testing.assert_allclose(
                stats[key][f"q{q:02d}"], np.quantile(as_float, q / 100, axis=0), rtol=1e-12
            )
    assert stats["next.done"]["min"] == [False] and stats["next.done"]["max"] == [True]
    # The per-episode stats LeRobot keeps beside each episode, for its merge and edit tools.
    episodes = _episodes(exported)
    first = slice(episodes["dataset_from_index"][0], episodes["dataset_to_index"][0])
    np.testing.assert_allclose(
        episodes["stats/action/mean"][0], frames["action"][first].astype(np.float64).mean(axis=0)
    )
    assert episodes["stats/action/count"][0] == [first.stop - first.start]


def test_tasks_table_is_the_pandas_frame_lerobot_reads(
    exported: Path, source: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    table = pq.read_table(exported / "meta/tasks.parquet")
    assert table.column("task_index").to_pylist() == [0]
    assert table.column("__index_level_0__").to_pylist() == [task_string(source[0].task)]
    pandas_meta = json.loads(table.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    assert task_string("table_lift") == "lift the table onto the platform"
    assert task_string("some_new_task") == "some new task"


def test_data_files_and_chunks_roll_over(
    source: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past ``data_files_size_in_mb`` an episode starts a new file, past ``chunks_size`` files
    a new chunk; every episode's row names the file that holds its frames."""
    info, demos = source
    monkeypatch.setattr(lerobot, "DATA_FILES_SIZE_IN_MB", 0)  # one episode per file
    monkeypatch.setattr(lerobot, "CHUNKS_SIZE", 3)
    out = write_lerobot(info, demos[:5], tmp_path / "rolled")
    episodes = _episodes(out)
    where = list(zip(episodes["data/chunk_index"], episodes["data/file_index"]))
    assert where == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]
    for k, (chunk, file) in enumerate(where):
        table = pq.read_table(out / f"data/chunk-{chunk:03d}/file-{file:03d}.parquet")
        assert set(table.column("episode_index").to_pylist()) == {k}
        assert table.column("index").to_pylist() == list(
            range(episodes["dataset_from_index"][k], episodes["dataset_to_index"][k])
        )
    assert _info(out)["chunks_size"] == 3


def test_interleaved_splits_are_reordered_into_ranges(
    source: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = source
    splits = ["valid", "train", "test", "train", "valid", "test"]
    mixed = [dataclasses.replace(demo, split=s) for demo, s in zip(demos, splits)]
    out = write_lerobot(info, mixed, tmp_path / "mixed")
    assert _info(out)["splits"] == {"train": "0:2", "valid": "2:4", "test": "4:6"}
    episodes = _episodes(out)
    assert episodes["hdril/demo_index"] == [demos[k].index for k in (1, 3, 0, 4, 2, 5)]


def test_refuses_an_existing_target_unless_overwrite(
    source: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = source
    out = write_lerobot(info, demos[:2], tmp_path / "ds")
    with pytest.raises(HdrilError, match=f"{out}: already exists"):
        write_lerobot(info, demos[:3], out)
    assert _info(out)["total_episodes"] == 2
    write_lerobot(info, demos[:3], out, overwrite=True)
    assert _info(out)["total_episodes"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]

    # overwrite replaces a LeRobot dataset or an empty folder, never anything else
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(HdrilError, match="not a LeRobot dataset"):
        write_lerobot(info, demos[:1], other, overwrite=True)
    assert (other / "keep.txt").read_text() == "mine"
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with pytest.raises(HdrilError, match="not a folder"):
        write_lerobot(info, demos[:1], a_file, overwrite=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _info(write_lerobot(info, demos[:1], empty, overwrite=True))["total_episodes"] == 1


def _failing(demos: list[ExportDemo]) -> Iterator[ExportDemo]:
    yield from demos
    raise RuntimeError("the source broke mid-way")


def test_a_failure_leaves_no_half_directory(
    source: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    info, demos = source
    with pytest.raises(RuntimeError, match="mid-way"):
        write_lerobot(info, _failing(demos[:2]), tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []

    bad = dataclasses.replace(demos[1], actions=demos[1].actions[:, :15])
    with pytest.raises(HdrilError, match=r"demo_\d+: actions of shape"):
        write_lerobot(info, [demos[0], bad], tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []

    # a failure while writing files (here the stats) removes the temporary tree, and an
    # overwrite that fails keeps the dataset that was there
    out = write_lerobot(info, demos[:2], tmp_path / "ds")

    def broken_stats(values: np.ndarray) -> dict[str, np.ndarray]:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(lerobot, "feature_stats", broken_stats)
    with pytest.raises(HdrilError, match="could not write the LeRobot dataset"):
        write_lerobot(info, demos[:3], out, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]
    assert _info(out)["total_episodes"] == 2


def test_no_demos_is_an_error(source: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path) -> None:
    info, _ = source
    with pytest.raises(HdrilError, match="no demos to export"):
        write_lerobot(info, [], tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []
