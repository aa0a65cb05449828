"""LeRobot's own loader reads hdril's LeRobot export: ``LeRobotDataset`` from lerobot 0.4.4 (PyPI),
in its own virtual environment (``make peers-lerobot`` builds ``.venv-lerobot/``), offline.

The export is written here, in the main venv; ``tests/peers/lerobot_probe.py`` opens it in
LeRobot's interpreter and reports what LeRobot saw, which is compared with the demos exported.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hdril.data.export.demos import ExportDemo, read_export
from hdril.data.export.lerobot import task_string, write_lerobot
from tests.peers.conftest import peer_interpreter

pytestmark = pytest.mark.peers

REPO = Path(__file__).resolve().parents[2]
LEROBOT_PYTHON = REPO / ".venv-lerobot" / "bin" / "python"
PROBE = Path(__file__).with_name("lerobot_probe.py")


def _run_probe(export: Path, repo_id: str, frames: list[int], tmp_path: Path) -> dict:
    report = tmp_path / "report.json"
    env = {
        key: value
        for key, value in os.environ.items()
        if key not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
    }
    env.update(
        HF_HUB_OFFLINE="1",  # no hub: the loader must find everything under root
        HF_HOME=str(tmp_path / "hf"),  # datasets' arrow cache, not the user's
        OMP_NUM_THREADS="1",
        TOKENIZERS_PARALLELISM="false",
    )
    command = [str(LEROBOT_PYTHON), str(PROBE), str(report), str(export), repo_id]
    done = subprocess.run(
        command + [str(i) for i in frames],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, f"LeRobot's loader failed:\n{done.stderr[-4000:]}"
    return json.loads(report.read_text())


def test_lerobot_dataset_reads_the_export(table_lift_train: Path, tmp_path: Path) -> None:
    peer_interpreter(LEROBOT_PYTHON, "peers-lerobot")
    info, demos_iter = read_export(table_lift_train, val_fraction=0.25, split_seed=0)
    demos = list(demos_iter)
    export = write_lerobot(info, demos, tmp_path / "export")
    order = ("train", "valid", "test")
    ordered: list[ExportDemo] = sorted(demos, key=lambda demo: order.index(demo.split))
    starts = np.cumsum([0] + [demo.num_samples for demo in ordered])
    total = int(starts[-1])
    valid_start = int(starts[[demo.split for demo in ordered].index("valid")])
    frames = [0, 37, valid_start, total - 1]

    seen = _run_probe(export, f"hdril/{info.task}", frames, tmp_path)

    assert seen["codebase_version"] == "v3.0"
    assert seen["num_episodes"] == len(demos) == 8
    assert seen["num_frames"] == seen["len"] == total
    assert seen["fps"] == info.fps == 10
    assert seen["tasks"] == [task_string(info.task)]
    assert seen["task_index"] == {task_string(info.task): 0}
    assert seen["splits"] == {"train": "0:6", "valid": "6:8"}
    assert seen["episodes"]["hdril/demo_index"] == [demo.index for demo in ordered]
    assert seen["episodes"]["length"] == [demo.num_samples for demo in ordered]
    assert seen["episodes"]["dataset_from_index"] == starts[:-1].tolist()
    assert seen["policy_features"] == ["action", "observation.state"]

    for frame in frames:
        k = int(np.searchsorted(starts, frame, side="right")) - 1
        demo, t = ordered[k], frame - int(starts[k])
        item = seen["frames"][str(frame)]
        state = np.concatenate(
            [demo.observations["state"][t], demo.observations["joint_positions"][t]]
        )
        np.testing.assert_array_equal(item["observation.state"], state.astype(np.float32))
        np.testing.assert_array_equal(item["action"], demo.actions[t].astype(np.float32))
        assert item["next.reward"] == demo.rewards[t]
        assert item["next.done"] == bool(demo.dones[t])
        assert (item["episode_index"], item["frame_index"], item["index"]) == (k, t, frame)
        assert item["timestamp"] == pytest.approx(t / info.fps)
        assert item["task"] == task_string(info.task)
        assert item["primitive_index"] == demo.primitive[t]

    # stats as LeRobot loaded them (numpy arrays) equal numpy's over the exported demos
    actions = np.concatenate([demo.actions for demo in ordered]).astype(np.float32)
    stats = seen["stats"]["action"]
    np.testing.assert_allclose(stats["mean"], actions.astype(np.float64).mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(stats["std"], actions.astype(np.float64).std(axis=0), rtol=1e-12)
    np.testing.assert_array_equal(stats["min"], actions.min(axis=0))
    np.testing.assert_array_equal(stats["max"], actions.max(axis=0))
    assert stats["count"] == [total]
    assert set(seen["stats"]["observation.state"]) >= {"q01", "q50", "q99"}

    # the last episode alone, with an action chunk padded past its end
    last = ordered[-1]
    chunk = seen["chunk"]
    assert chunk["len"] == last.num_samples
    np.testing.assert_array_equal(chunk["first"]["action"], last.actions[:3].astype(np.float32))
    assert chunk["first"]["observation.state_is_pad"] == [True, False]
    assert chunk["final"]["action_is_pad"] == [False, True, True]
    assert seen["batch_shapes"]["observation.state"] == [4, state.shape[0]]
    assert seen["batch_shapes"]["action"] == [4, 16]
