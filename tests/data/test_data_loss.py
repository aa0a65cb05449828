"""Nothing written is lost, nothing unwritten is counted: full disks, wrong outputs, races."""

from __future__ import annotations

import errno
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.cli import main
from hdril.data.generate import GenerateRequest, GeneratorSpec, generate
from hdril.data.reader import DemoDataset, validate_dataset
from hdril.data.schema import DEMO_FIELDS
from hdril.data.writer import DatasetWriter
from hdril.errors import DatasetError, HdrilError, WriteFailed
from hdril.sim.seeding import demo_seed_value


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hdril.cli", *args], capture_output=True, text=True, timeout=300
    )


def one_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip() and "note:" not in line]
    assert len(lines) == 1, stderr
    assert "error:" in lines[0]
    return lines[0]


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[callable]:
    """A tmpfs of a given size (needs root and mount rights; skipped elsewhere)."""
    mounted: list[Path] = []

    def make(size: str) -> Path:
        point = tmp_path / f"disk{len(mounted)}"
        point.mkdir()
        if shutil.which("mount") is None:
            pytest.skip("no mount command")
        result = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(point)],
            capture_output=True,
            text=True,
        )
        if result.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs here ({result.stderr.strip()})")
        mounted.append(point)
        return point

    yield make
    for point in mounted:
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def source_rows(path: Path) -> list[dict[str, np.ndarray]]:
    arrays = DemoDataset(path).load()
    return [arrays.demo(k) for k in range(len(arrays))]


def renumbered(rows: list[dict], i: int) -> dict:
    """A copy of a real demo as demo ``i`` of the train split (seed 0), its seed to match."""
    demo = dict(rows[i % len(rows)])
    demo["index"] = i
    demo["seed"] = np.uint64(demo_seed_value(0, "train", i, int(demo["attempt"])))
    return demo


def fill_until_full(writer: DatasetWriter, rows: list[dict], limit: int) -> int:
    """Append copies of real demos (renumbered) until the writer refuses; returns how many."""
    for i in range(limit):
        demo = renumbered(rows, i)
        try:
            writer.append(demo)
        except WriteFailed:
            return i
    raise AssertionError(f"{limit} demos fitted on the small disk")


def meta_for(path: Path, target: int):
    import dataclasses

    meta = DemoDataset(path).meta
    return dataclasses.replace(meta, target_demos=target, num_demos=0, attempts=0, successes=0)


def test_full_disk_keeps_every_committed_demo_and_counts_no_other(
    small_disk, table_lift_train: Path
) -> None:
    disk = small_disk("1200k")
    rows = source_rows(table_lift_train)
    out = disk / "train.h5"
    with DatasetWriter.create(out, meta_for(table_lift_train, 64)) as writer:
        written = fill_until_full(writer, rows, 64)
    assert 0 < written < 64
    meta, problems = validate_dataset(out)
    assert meta.num_demos == written
    assert len(problems) == 1 and problems[0].startswith(f"incomplete: {written} of 64 planned")
    stored = DemoDataset(out).load()
    for k in range(written):
        for name in ("states", "joint_positions", "ik_targets", "parameters"):
            np.testing.assert_array_equal(getattr(stored, name)[k], rows[k % len(rows)][name])


def test_generate_on_a_full_disk_fails_in_one_line_and_never_claims_completion(
    small_disk,
) -> None:
    disk = small_disk("700k")
    out = disk / "train.h5"
    args = ("generate", "--task", "table_lift", "--split", "train", "--demos", "2")
    first = run_cli(*args, "--out", str(out), "--quiet")
    assert first.returncode != 0
    line = one_error_line(first.stderr)
    assert "free" in line and str(out) in line
    assert "wrote" not in first.stdout
    assert DemoDataset(out).meta.num_demos == 0
    again = run_cli(*args, "--out", str(out), "--quiet")
    assert again.returncode != 0 and "already complete" not in again.stdout


def test_a_failed_flush_is_reported_and_nothing_past_it_is_committed(
    tmp_path: Path, table_lift_train: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same failure injected, for machines without mount rights: HDF5 reports a full disk
    from a dataset flush as RuntimeError with the errno text inside."""
    rows = source_rows(table_lift_train)
    out = tmp_path / "train.h5"
    calls = {"n": 0}
    original = h5py.Dataset.flush

    def failing_flush(self: h5py.Dataset) -> None:
        calls["n"] += 1
        if calls["n"] > 3 * len(DEMO_FIELDS):  # a flush per field: the fourth demo fails
            raise RuntimeError(
                "Unable to flush dataset (file write failed: errno = 28, error message = "
                f"'{__import__('os').strerror(errno.ENOSPC)}')"
            )
        original(self)

    monkeypatch.setattr(h5py.Dataset, "flush", failing_flush)
    writer = DatasetWriter.create(out, meta_for(table_lift_train, 8))
    with pytest.raises(WriteFailed, match="No space left on device") as info:
        for i in range(8):
            writer.append(renumbered(rows, i))
    assert "keeps its 3 complete demos" in str(info.value)
    with pytest.raises(DatasetError, match="earlier write failed"):
        writer.append(rows[0])
    writer.close()
    monkeypatch.setattr(h5py.Dataset, "flush", original)
    assert DemoDataset(out).meta.num_demos == 3
    resumed = DatasetWriter.resume(out)  # trims the half-written fourth row
    assert resumed.present_indices().tolist() == [0, 1, 2]
    resumed.close()


def test_render_never_touches_an_existing_dataset(
    table_lift_train: Path, tmp_path: Path, capsys
) -> None:
    victim = tmp_path / "other.h5"
    victim.write_bytes(table_lift_train.read_bytes())
    before = victim.read_bytes()
    for out in (victim, table_lift_train, tmp_path / "noext", tmp_path / "x.png"):
        assert main(["render", "--dataset", str(table_lift_train), "--out", str(out)]) == 2
        one_error_line(capsys.readouterr().err)
    assert victim.read_bytes() == before
    assert DemoDataset(table_lift_train).meta.num_demos == 8


def test_overwrite_refuses_a_file_another_process_is_writing(
    tmp_path: Path, table_lift_train: Path
) -> None:
    out = tmp_path / "busy.h5"
    out.write_bytes(table_lift_train.read_bytes())
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import h5py, sys, time; f = h5py.File(sys.argv[1], 'r+'); print('open', flush=True);"
            " time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "open"
        request = GenerateRequest(
            GeneratorSpec("table_lift"), split="test", demos=1, out=out, overwrite=True
        )
        with pytest.raises(HdrilError, match="in use by another process"):
            generate(request)
    finally:
        holder.kill()
        holder.wait()
    assert DemoDataset(out).meta.num_demos == 8  # still the first writer's file


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seed", str(2**64)], "--seed must be between"),
        (["--seed", "-1"], "--seed must be between"),
        (["--demos", "0"], "--demos must be between"),
        (["--demos", str(10**12)], "--demos must be between"),
        (["--workers", "100000"], "--workers must be between"),
        (["--max-attempts", "0"], "--max-attempts must be between"),
    ],
)
def test_out_of_range_generation_leaves_no_stub_file(
    tmp_path: Path, extra: list[str], message: str, capsys
) -> None:
    out = tmp_path / "x.h5"
    argv = [
        "generate",
        "--task",
        "table_lift",
        "--split",
        "train",
        "--demos",
        "2",
        "--out",
        str(out),
        *extra,
    ]
    assert main(argv) == 2
    assert message in one_error_line(capsys.readouterr().err)
    assert not out.exists()


def test_more_workers_than_missing_demos_are_capped_and_said(tmp_path: Path, capsys) -> None:
    out = tmp_path / "x.h5"
    argv = [
        "generate",
        "--task",
        "table_lift",
        "--split",
        "test",
        "--demos",
        "1",
        "--out",
        str(out),
        "--workers",
        "6",
        "--quiet",
    ]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "only 1 demos are missing, starting 1 simulator" in err
    assert DemoDataset(out).meta.num_demos == 1
