"""``dataset validate`` checks every array and the recorded counts, and survives odd files."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.cli import main
from hdril.data.reader import DemoDataset, validate_dataset
from hdril.errors import DatasetError


def copy_of(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


@pytest.mark.parametrize(
    ("field", "where"),
    [
        ("states", (1, 5, 3)),
        ("joint_positions", (2, 7, 0, 4)),
        ("ik_targets", (3, 0, 1, 2)),
        ("parameters", (4, 0)),
    ],
)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_values_in_any_array_are_named(
    tmp_path: Path, table_lift_train: Path, field: str, where: tuple, bad: float
) -> None:
    path = copy_of(table_lift_train, tmp_path / "bad.h5")
    with h5py.File(path, "r+") as f:
        data = f[f"demos/{field}"]
        row = data[where[0]]
        row[where[1:]] = bad
        data[where[0]] = row
        index = int(f["demos/index"][where[0]])
    _, problems = validate_dataset(path)
    assert any(f"non-finite {field} in demos [{index}]" in p for p in problems), problems


def test_never_written_rows_of_zeros_are_caught(tmp_path: Path, table_lift_train: Path) -> None:
    """What a full disk used to leave behind: the rows counted, their chunks all zero."""
    path = copy_of(table_lift_train, tmp_path / "zeros.h5")
    with h5py.File(path, "r+") as f:
        for name in ("joint_positions", "ik_targets", "parameters"):
            f[f"demos/{name}"][6] = 0
        index = int(f["demos/index"][6])
    _, problems = validate_dataset(path)
    assert any(
        f"all-zero joint_positions (never written) in demos [{index}]" in p for p in problems
    )
    assert any("non-unit quaternions in ik_targets" in p for p in problems)


def test_damaged_bytes_fail_the_chunk_checksum(
    tmp_path: Path, table_lift_train: Path, capsys
) -> None:
    path = copy_of(table_lift_train, tmp_path / "damaged.h5")
    with h5py.File(path, "r") as f:
        chunk = f["demos/joint_positions"].id.get_chunk_info(0)
    raw = bytearray(path.read_bytes())
    middle = chunk.byte_offset + chunk.size // 2
    raw[middle : middle + 8] = bytes(8)
    raw[middle + 1] ^= 0xFF
    path.write_bytes(bytes(raw))
    _, problems = validate_dataset(path)
    assert problems and "damaged data in /demos/joint_positions" in problems[0]
    assert main(["dataset", "validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "damaged data" in err


def test_a_file_with_no_demos_validates_as_incomplete(
    tmp_path: Path, table_lift_train: Path, capsys
) -> None:
    path = copy_of(table_lift_train, tmp_path / "empty.h5")
    with h5py.File(path, "r+") as f:
        f.attrs["num_demos"] = 0
        f.attrs["successes"] = 0
        f.attrs["attempts"] = 0
    _, problems = validate_dataset(path)
    assert problems == [
        "incomplete: 0 of 8 planned demos (run the same generate command again to finish it)"
    ]
    assert main(["dataset", "validate", str(path)]) == 1
    assert main(["dataset", "info", str(path)]) == 0
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("attrs", "message"),
    [
        ({"num_demos": -3}, "negative counts"),
        ({"attempts": -1}, "negative counts"),
        ({"target_demos": 0}, "target_demos is 0"),
        ({"num_demos": 9}, "9 demos but its share of the 8 planned holds 8"),
        ({"shard": "[3, 2]"}, "shard [3, 2] is not K/N"),
    ],
)
def test_impossible_counts_in_the_header_are_refused(
    tmp_path: Path, table_lift_train: Path, attrs: dict, message: str, capsys
) -> None:
    path = copy_of(table_lift_train, tmp_path / "counts.h5")
    with h5py.File(path, "r+") as f:
        f.attrs.update(attrs)
    with pytest.raises(DatasetError, match="inconsistent header"):
        DemoDataset(path)
    for argv in (
        ["dataset", "info", str(path)],
        ["dataset", "validate", str(path)],
        ["plot", "--dataset", str(path), "--out", str(tmp_path / "p.png")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


def test_damage_anywhere_in_the_metadata_is_one_line(
    tmp_path: Path, table_lift_train: Path, capsys
) -> None:
    """Garbage over each 64-byte stretch of the first 8 KB (superblock, object headers,
    attributes, heaps): always a verdict or one error line, never a traceback."""
    original = table_lift_train.read_bytes()
    path = tmp_path / "header.h5"
    verdicts = set()
    for start in range(0, 8192, 128):
        raw = bytearray(original)
        raw[start : start + 64] = bytes((i * 37 + start) % 256 for i in range(64))
        path.write_bytes(bytes(raw))
        verdicts.add(main(["dataset", "validate", str(path)]))
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        assert all("error:" in line or "header.h5:" in line for line in captured.err.splitlines())
    assert {1, 2} <= verdicts
