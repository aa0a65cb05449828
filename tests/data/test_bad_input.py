"""Every kind of bad dataset file gets one clear line naming the problem, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.data.reader import DemoDataset, validate_dataset
from hdril.data.writer import DatasetWriter
from hdril.errors import DatasetError


def copy_of(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hdril.cli", *args], capture_output=True, text=True, timeout=120
    )


def assert_one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such file"):
        DemoDataset(tmp_path / "nope.h5")
    for command in ("info", "validate"):
        result = run_cli("dataset", command, str(tmp_path / "nope.h5"))
        assert_one_line_error(result, "no such file")


def test_not_an_hdf5_file(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("these are not demonstrations\n")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        DemoDataset(path)
    assert_one_line_error(run_cli("dataset", "validate", str(path)), "not an HDF5 file")


def test_foreign_hdf5_file(tmp_path: Path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DatasetError, match="not an hdril dataset"):
        DemoDataset(path)


def test_wrong_format_version(tmp_path: Path, table_lift_test: Path) -> None:
    path = copy_of(table_lift_test, tmp_path / "future.h5")
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(DatasetError, match="format version 99, this hdril reads versions 1, 2"):
        DemoDataset(path)
    assert_one_line_error(run_cli("dataset", "info", str(path)), "format version 99")
    before = path.read_bytes()
    with pytest.raises(DatasetError, match="format version 99"):
        DatasetWriter.resume(path)
    assert path.read_bytes() == before, "a refused resume must not touch the file"


def test_truncated_file(tmp_path: Path, table_lift_test: Path) -> None:
    path = tmp_path / "cut.h5"
    path.write_bytes(table_lift_test.read_bytes()[: table_lift_test.stat().st_size // 2])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        DemoDataset(path)
    assert_one_line_error(run_cli("dataset", "validate", str(path)), "truncated or corrupt")


def test_missing_attribute(tmp_path: Path, table_lift_test: Path) -> None:
    path = copy_of(table_lift_test, tmp_path / "noattr.h5")
    with h5py.File(path, "r+") as f:
        del f.attrs["feature_names"]
    with pytest.raises(DatasetError, match="missing file attribute 'feature_names'"):
        DemoDataset(path)


def test_truncated_demo_rows(tmp_path: Path, table_lift_test: Path) -> None:
    path = copy_of(table_lift_test, tmp_path / "short.h5")
    with h5py.File(path, "r+") as f:
        f["demos/states"].resize(2, axis=0)
    _, problems = validate_dataset(path)
    assert any("demos/states has 2 rows" in p and "truncated" in p for p in problems)
    with pytest.raises(DatasetError, match="truncated or inconsistent"):
        DemoDataset(path).load()
    result = run_cli("dataset", "validate", str(path))
    assert result.returncode == 1 and "truncated demo" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (lambda f: f["demos/states"].__setitem__((1, 5, 3), np.nan), "non-finite states"),
        (lambda f: f["demos/states"].__setitem__((0, 5, 3), 3.0), "non-unit quaternions"),
        (lambda f: f["demos/primitive"].__setitem__((0, 0), 4), "primitive ids off their"),
        (lambda f: f["demos/index"].__setitem__(1, 0), "duplicate demo indices"),
        (lambda f: f["demos/index"].__setitem__(1, 999), "outside this file's share"),
        (lambda f: f["demos/gripper_closed"].__setitem__((0, 0, 0), 7), "gripper_closed"),
    ],
)
def test_inconsistent_demo(tmp_path: Path, table_lift_test: Path, corrupt, message) -> None:
    path = copy_of(table_lift_test, tmp_path / "bad.h5")
    with h5py.File(path, "r+") as f:
        corrupt(f)
    _, problems = validate_dataset(path)
    assert any(message in p for p in problems), problems
    result = run_cli("dataset", "validate", str(path))
    assert result.returncode == 1 and message in result.stderr and "Traceback" not in result.stderr


def test_generate_into_a_corrupt_file_refuses_and_keeps_it(tmp_path: Path) -> None:
    path = tmp_path / "garbage.h5"
    path.write_bytes(b"\x00" * 100)
    result = run_cli(
        "generate", "--task", "table_lift", "--split", "train", "--demos", "2", "--out", str(path)
    )
    assert_one_line_error(result, "not an HDF5 file")
    assert path.read_bytes() == b"\x00" * 100


def test_file_in_use_by_a_writer_is_named_not_called_corrupt(tmp_path, table_lift_test) -> None:
    path = copy_of(table_lift_test, tmp_path / "busy.h5")
    with h5py.File(path, "r+"):
        result = run_cli("dataset", "info", str(path))
    if result.returncode == 0:
        pytest.skip("HDF5 file locking is disabled in this environment")
    assert_one_line_error(result, "in use by another process")


def test_asking_again_for_a_complete_file_that_is_being_read_only_reads_it(
    tmp_path, table_lift_test
) -> None:
    """Every ``hdril reproduce`` asks for its data again; one running beside another's fit or
    evaluation must find the file complete without opening it for writing."""
    path = copy_of(table_lift_test, tmp_path / "test.h5")
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    args = ("generate", "--task", "table_lift", "--split", "test", "--demos", "4")
    with h5py.File(path, "r"):
        result = run_cli(*args, "--out", str(path), "--quiet")
        fewer = run_cli(*args[:-1], "3", "--out", str(path), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "already complete (4 demos), nothing to do" in result.stdout
    assert fewer.returncode == 0 and "already complete (4 demos)" in fewer.stdout
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before


def test_appending_to_a_file_another_process_reads_is_refused_by_name(
    tmp_path, table_lift_test
) -> None:
    path = copy_of(table_lift_test, tmp_path / "test.h5")
    before = path.read_bytes()
    args = ("generate", "--task", "table_lift", "--split", "test", "--demos", "5")
    with h5py.File(path, "r"):
        result = run_cli(*args, "--out", str(path), "--quiet")
    if result.returncode == 0:
        pytest.skip("HDF5 file locking is disabled in this environment")
    assert_one_line_error(result, str(path), "in use by another process", "appended")
    assert path.read_bytes() == before
