"""robomimic 0.3's own loader reads hdril's robomimic export (in .venv-robomimic, `make
peers-robomimic`): the number of sequences per filter key, one sequence's values, and the shape
metadata robomimic's trainers build their networks from.

The export runs here in the main venv; robomimic runs in a subprocess of its own venv
(tests/peers/robomimic_probe.py), which reports what it read as JSON.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hdril.data.export.demos import ExportDemo, ExportInfo, read_export
from hdril.data.export.robomimic import env_args, write_robomimic
from tests.peers.conftest import peer_interpreter

pytestmark = pytest.mark.peers

ROOT = Path(__file__).resolve().parents[2]
PEER_PYTHON = ROOT / ".venv-robomimic" / "bin" / "python"
PROBE = Path(__file__).with_name("robomimic_probe.py")
SEQ_LENGTH = 10
VAL_FRACTION = 0.25


def peer_python() -> Path:
    return peer_interpreter(PEER_PYTHON, "peers-robomimic")


def peer_env() -> dict[str, str]:
    """The peer's own interpreter only: none of the main venv's paths, one thread each."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


@pytest.fixture(scope="module")
def export(
    table_lift_train: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[ExportInfo, list[ExportDemo], Path]:
    info, demos = read_export(table_lift_train, val_fraction=VAL_FRACTION, split_seed=0)
    rows = list(demos)
    out = write_robomimic(info, iter(rows), tmp_path_factory.mktemp("rm") / "export.hdf5")
    return info, rows, out


def probe(path: Path, tmp_path: Path, *probes: str) -> dict[str, Any]:
    report = tmp_path / "report.json"
    run = subprocess.run(
        [str(peer_python()), str(PROBE), str(report), str(path), str(SEQ_LENGTH), *probes],
        capture_output=True,
        text=True,
        env=peer_env(),
        timeout=300,
        check=False,
    )
    if run.returncode != 0:
        sys.stderr.write(run.stdout + run.stderr)
        pytest.fail(f"robomimic's loader failed on the export (exit {run.returncode})")
    return json.loads(report.read_text())


def window(values: np.ndarray, start: int) -> np.ndarray:
    """robomimic's sequence from ``start``: ``SEQ_LENGTH`` rows, the last one repeated past the
    demo's end (``pad_seq_length=True``)."""
    rows = np.arange(start, start + SEQ_LENGTH).clip(max=len(values) - 1)
    return values[rows]


def test_robomimic_reads_the_export(
    export: tuple[ExportInfo, list[ExportDemo], Path], tmp_path: Path
) -> None:
    info, demos, path = export
    by_name = {d.name: d for d in demos}
    train = [d for d in demos if d.split == "train"]
    ticks = train[0].num_samples
    # The first train sequence, one that runs past its demo's end, and the first of validation.
    report = probe(path, tmp_path, "train:0", f"train:{ticks - 3}", "valid:0", "all:0")

    filters = report["filters"]
    for key, split in (("train", "train"), ("valid", "valid")):
        members = [d for d in demos if d.split == split]
        assert filters[key]["demos"] == [d.name for d in members]
        # One sequence per tick with end padding, as robomimic's trainers sample them.
        assert filters[key]["len"] == sum(d.num_samples for d in members)
    assert filters["all"]["len"] == sum(d.num_samples for d in demos)
    assert len(filters["valid"]["demos"]) == 2

    for name, item in report["items"].items():
        demo = by_name[item["demo"]]
        start = item["start"]
        expected_start = ticks - 3 if name == f"train:{ticks - 3}" else 0
        assert start == expected_start, name
        for key, columns in info.observation_names.items():
            got = np.asarray(item["obs"][key])
            assert got.shape == (SEQ_LENGTH, len(columns)), (name, key)
            np.testing.assert_array_equal(got, window(demo.observations[key], start))
            np.testing.assert_array_equal(
                np.asarray(item["next_obs"][key]), window(demo.next_observations[key], start)
            )
        actions = np.asarray(item["actions"])
        assert actions.shape == (SEQ_LENGTH, len(info.action_names))
        # robomimic hands dataset keys (actions, rewards, dones) over as float32.
        np.testing.assert_allclose(actions, window(demo.actions, start), rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(item["rewards"], window(demo.rewards, start))
        np.testing.assert_array_equal(item["dones"], window(demo.dones, start))

    assert report["items"]["train:0"]["demo"] == train[0].name
    padded = report["items"][f"train:{ticks - 3}"]
    assert padded["rewards"][2:] == [1.0] * (SEQ_LENGTH - 2)  # the last tick, repeated


def test_robomimic_shape_and_env_metadata(
    export: tuple[ExportInfo, list[ExportDemo], Path], tmp_path: Path
) -> None:
    info, _, path = export
    report = probe(path, tmp_path, "all:0")
    shape_meta = report["shape_meta"]
    assert shape_meta["ac_dim"] == 16
    assert shape_meta["all_shapes"] == {
        "joint_positions": [18],
        "state": [len(info.observation_names["state"])],
    }
    assert shape_meta["use_images"] is False
    assert report["env_meta"] == json.loads(json.dumps(env_args(info)))
    assert report["env_meta"]["type"] == 2  # robomimic's EnvType.GYM_TYPE
