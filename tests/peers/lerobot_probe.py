"""Run by ``.venv-lerobot/bin/python`` (lerobot 0.4.4, no hdril): open an export with LeRobot's
own ``LeRobotDataset`` and write what it saw as JSON, for the main venv's test to compare.

A plain script, not a test module, because it runs in LeRobot's interpreter, where pytest and
hdril are not installed. The report goes to a file: LeRobot and ``datasets`` print progress
bars and warnings on stdout and stderr.

Usage: lerobot_probe.py REPORT.json EXPORT_DIR REPO_ID FRAME [FRAME ...]
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset
from lerobot.datasets.utils import dataset_to_policy_features

EPISODE_COLUMNS = (
    "episode_index",
    "length",
    "dataset_from_index",
    "dataset_to_index",
    "hdril/demo_index",
    "hdril/split",
)


def _plain(value: Any) -> Any:
    """JSON-able copy of tensors, arrays and nested dicts."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (torch.Tensor, np.ndarray)):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def main(root: str, repo_id: str, frames: list[int]) -> dict[str, Any]:
    dataset = LeRobotDataset(repo_id, root=root)
    meta = dataset.meta
    report: dict[str, Any] = {
        "codebase_version": CODEBASE_VERSION,
        "num_episodes": dataset.num_episodes,
        "num_frames": dataset.num_frames,
        "len": len(dataset),
        "fps": dataset.fps,
        "tasks": list(meta.tasks.index),
        "task_index": {task: meta.get_task_index(task) for task in meta.tasks.index},
        "stats": _plain(meta.stats),
        "episodes": {
            key: _plain(list(meta.episodes[key]))  # a datasets Column: list it
            for key in EPISODE_COLUMNS
        },
        "splits": meta.info["splits"],
        "policy_features": sorted(dataset_to_policy_features(meta.features)),
        "frames": {str(i): _plain(dataset[i]) for i in frames},
    }
    # One episode alone, with an action chunk and the previous observation (LeRobot pads
    # past the episode's ends and says so in ``<key>_is_pad``), as policies load it.
    last = dataset.num_episodes - 1
    chunk = LeRobotDataset(
        repo_id,
        root=root,
        episodes=[last],
        delta_timestamps={"action": [0.0, 0.1, 0.2], "observation.state": [-0.1, 0.0]},
    )
    report["chunk"] = {
        "len": len(chunk),
        "first": _plain(chunk[0]),
        "final": _plain(chunk[len(chunk) - 1]),
    }
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=False)))
    report["batch_shapes"] = {
        key: list(value.shape) for key, value in batch.items() if isinstance(value, torch.Tensor)
    }
    return report


if __name__ == "__main__":
    report_path, export_root, repo, *frame_indices = sys.argv[1:]
    result = main(export_root, repo, [int(i) for i in frame_indices])
    with open(report_path, "w") as stream:
        json.dump(result, stream)
