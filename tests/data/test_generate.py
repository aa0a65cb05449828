"""Generation: workers, resuming after a crash, never overwriting, shards and merging."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.data.generate import GenerateRequest, GeneratorSpec, generate, parse_shard
from hdril.data.merge import merge_datasets
from hdril.data.reader import DemoDataset, validate_dataset
from hdril.data.writer import DatasetWriter
from hdril.errors import DatasetError, HdrilError

SPEC = GeneratorSpec("table_lift")


def request(out: Path, demos: int, **kw) -> GenerateRequest:
    return GenerateRequest(SPEC, split=kw.pop("split", "train"), demos=demos, out=out, **kw)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def same_demos(a: Path, b: Path) -> None:
    x, y = DemoDataset(a).load(), DemoDataset(b).load()
    for name in ("index", "attempt", "states", "joint_positions", "parameters", "gripper_closed"):
        np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)


def test_two_workers_produce_the_same_demos_as_one(tmp_path: Path, table_lift_train: Path):
    out = tmp_path / "w2.h5"
    result = generate(request(out, 8, workers=2))
    assert result.written == 8 and result.successes == 8
    same_demos(out, table_lift_train)


def test_resume_completes_missing_demos_without_duplicates(tmp_path: Path, table_lift_train):
    out = tmp_path / "partial.h5"
    assert generate(request(out, 3)).written == 3
    result = generate(request(out, 8))
    assert result.written == 5
    meta, problems = validate_dataset(out)
    assert problems == [] and meta.num_demos == 8
    same_demos(out, table_lift_train)
    again = generate(request(out, 8))
    assert again.written == 0


def test_interrupted_append_is_trimmed_on_resume(tmp_path: Path, table_lift_train: Path):
    out = tmp_path / "torn.h5"
    generate(request(out, 4))
    # what a crash between writing rows and the commit marker leaves behind
    with h5py.File(out, "r+") as f:
        for ds in f["demos"].values():
            ds.resize(5, axis=0)
        f["demos/index"][4] = 4
    assert DemoDataset(out).meta.num_demos == 4
    assert len(DemoDataset(out).load()) == 4
    generate(request(out, 8))
    meta, problems = validate_dataset(out)
    assert problems == [] and meta.num_demos == 8
    same_demos(out, table_lift_train)


def test_killed_generation_resumes_to_the_same_file_contents(tmp_path: Path, table_lift_train):
    out = tmp_path / "killed.h5"
    cmd = [sys.executable, "-m", "hdril.cli", "generate", "--task", "table_lift", "--split"]
    cmd += ["train", "--demos", "8", "--seed", "0", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    written = 0
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        if out.exists():
            try:
                with h5py.File(out, "r", locking=False) as f:
                    written = int(f.attrs["num_demos"])
            except (OSError, KeyError):
                continue
            if written >= 2:
                break
    assert proc.poll() is None, "generation finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    survived = DemoDataset(out).meta.num_demos
    assert 2 <= survived < 8
    result = generate(request(out, 8))
    assert result.written == 8 - survived
    assert validate_dataset(out)[1] == []
    same_demos(out, table_lift_train)


def test_a_finished_file_is_never_silently_overwritten(tmp_path: Path):
    out = tmp_path / "done.h5"
    generate(request(out, 2))
    before = digest(out)
    with pytest.raises(HdrilError, match=r"different seed.*left untouched"):
        generate(request(out, 2, seed=1))
    with pytest.raises(HdrilError, match="different split"):
        generate(request(out, 2, split="test"))
    other = GenerateRequest(GeneratorSpec("table_lift", {"lift_height": 0.2}), "train", 2, out)
    with pytest.raises(HdrilError, match="different generator config"):
        generate(other)
    assert digest(out) == before
    with pytest.raises(DatasetError, match="already exists"):
        DatasetWriter.create(out, DemoDataset(out).meta)
    assert digest(out) == before
    generate(request(out, 2, seed=1, overwrite=True))
    assert DemoDataset(out).meta.root_seed == 1


def test_shards_are_disjoint_and_merge_into_the_unsharded_file(tmp_path: Path, table_lift_train):
    shards = []
    for k in (1, 2, 3):
        path = tmp_path / f"shard{k}.h5"
        generate(request(path, 8, shard=(k, 3)))
        shards.append(path)
    indices = [set(DemoDataset(p).load().index.tolist()) for p in shards]
    assert indices == [{0, 3, 6}, {1, 4, 7}, {2, 5}]
    merged = tmp_path / "merged.h5"
    meta = merge_datasets(shards, merged)
    assert meta.num_demos == 8 and meta.shard == (1, 1)
    assert validate_dataset(merged)[1] == []
    same_demos(merged, table_lift_train)
    with pytest.raises(DatasetError, match="already exists"):
        merge_datasets(shards, merged)
    with pytest.raises(HdrilError, match="missing"):
        merge_datasets(shards[:2], tmp_path / "partial.h5")
    assert merge_datasets(shards[:2], tmp_path / "p.h5", allow_incomplete=True).num_demos == 6
    with pytest.raises(HdrilError, match="same shard appears twice"):
        merge_datasets([shards[0], shards[0]], tmp_path / "twice.h5")


def test_merge_refuses_shards_of_different_generators(tmp_path: Path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    generate(request(a, 2, shard=(1, 2)))
    generate(
        GenerateRequest(
            GeneratorSpec("table_lift", {"lift_height": 0.2}), "train", 2, b, shard=(2, 2)
        )
    )
    with pytest.raises(HdrilError, match="different generator config"):
        merge_datasets([a, b], tmp_path / "m.h5")
    c = tmp_path / "c.h5"
    generate(request(c, 2, shard=(2, 2), seed=5))
    with pytest.raises(HdrilError, match="root_seed"):
        merge_datasets([a, c], tmp_path / "m2.h5")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"demos": 0}, "--demos must be between 1 and"),
        ({"workers": 0}, "--workers must be between 1 and"),
        ({"seed": -1}, "--seed must be between 0 and"),
    ],
)
def test_bad_generation_arguments_are_named(tmp_path: Path, kwargs, message) -> None:
    demos = kwargs.pop("demos", 2)
    with pytest.raises(HdrilError, match=message):
        generate(request(tmp_path / "x.h5", demos, **kwargs))
    assert not (tmp_path / "x.h5").exists()


def test_bad_generator_config_is_named(tmp_path: Path) -> None:
    bad = GenerateRequest(
        GeneratorSpec("table_lift", {"lift_hieght": 1}), "train", 2, tmp_path / "x.h5"
    )
    with pytest.raises(HdrilError, match="lift_hieght"):
        generate(bad)
    with pytest.raises(HdrilError, match="K/N"):
        parse_shard("2of3")
    with pytest.raises(HdrilError, match="1 <= K <= N"):
        parse_shard("4/3")
