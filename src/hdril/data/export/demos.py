"""An hdril dataset as transitions: what every exported format holds, computed once.

The dataset records the state *after* each tick; a policy acts on the observation *before* it.
So the observation before tick 0 is the start itself, which the dataset does not store: it is
rebuilt in the simulator from the demo's start parameters exactly as the environment's
``reset(options={"parameters": ...})`` returns it (the same call), and the observation before
tick t > 0 is the recorded row t - 1. Actions are the expert's recorded commands, the ones the
environment replays bit for bit. Every stored demo succeeded, so the reward is 1 on its last
tick and 0 elsewhere, as the environment's sparse reward is.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hdril.data.reader import DemoArrays, DemoDataset
from hdril.errors import HdrilError

OBSERVATION_KEYS = ("state", "joint_positions")
FPS = 10  # one tick is 0.1 s (design §2)


@dataclass(frozen=True)
class ExportInfo:
    """What a format records about the whole export."""

    task: str
    env_id: str
    env_kwargs: dict[str, Any]  # BimanualEnv keyword arguments: the dataset's generator config
    fps: int
    observation_names: dict[str, tuple[str, ...]]
    action_names: tuple[str, ...]
    num_ticks: int  # of the longest primitive order; a demo of a shorter one has fewer
    num_demos: int
    source: str
    source_split: str  # the dataset file's own split ("train" or "test")
    split_seed: int
    val_fraction: float


@dataclass(frozen=True)
class ExportDemo:
    """One demonstration as (observation, action, reward, done, next observation) rows."""

    name: str  # "demo_<k>", k = 0.. in demo-index order
    index: int  # the demo's index in the source file
    split: str  # "train" | "valid" (the DataModule's split) | "test" (a test file)
    parameters: np.ndarray  # (P,), for env.reset(options={"parameters": ...})
    observations: dict[str, np.ndarray]  # before each action: (T, F), (T, 18)
    next_observations: dict[str, np.ndarray]  # after each action: the dataset's rows
    actions: np.ndarray  # (T, 16)
    rewards: np.ndarray  # (T,) float64
    dones: np.ndarray  # (T,) int64
    primitive: np.ndarray  # (T,)
    phase: np.ndarray  # (T,)

    @property
    def num_samples(self) -> int:
        return int(self.actions.shape[0])


def demo_splits(num_demos: int, file_split: str, val_fraction: float, split_seed: int) -> list[str]:
    """The split of each demo (in index order): the DataModule's train/validation permutation
    for a training file, "test" for every demo of a test file."""
    from hdril.data.split import split_demos

    if file_split != "train":
        return ["test"] * num_demos
    _, valid = split_demos(num_demos, val_fraction, split_seed)
    splits = ["train"] * num_demos
    for row in valid:
        splits[int(row)] = "valid"
    return splits


def read_export(
    dataset: str | Path, *, val_fraction: float = 0.1, split_seed: int = 0
) -> tuple[ExportInfo, Iterator[ExportDemo]]:
    """The export's description and a lazy iterator over its demos (one simulator reset each).

    ``val_fraction`` and ``split_seed`` are the DataModule's (``data.val_fraction``,
    ``data.split_seed``), so that the exported train/valid masks are the split hdril trains on.
    """
    from hdril.envs import env_id
    from hdril.envs.bimanual import BimanualEnv, action_names, joint_names

    source = DemoDataset(dataset)
    meta = source.meta
    if meta.num_demos == 0:
        raise HdrilError(f"{source.path}: holds no demos; nothing to export")
    splits = demo_splits(meta.num_demos, meta.split, val_fraction, split_seed)
    config = meta.generator_config
    env_kwargs = {
        "task": meta.task,
        "task_config": config.get("task_config"),
        "physics": config.get("physics"),
        "rig": config.get("rig"),
    }
    info = ExportInfo(
        task=meta.task,
        env_id=env_id(meta.task),
        env_kwargs=env_kwargs,
        fps=FPS,
        observation_names={"state": tuple(meta.feature_names), "joint_positions": joint_names()},
        action_names=action_names(),
        num_ticks=meta.num_ticks,
        num_demos=meta.num_demos,
        source=str(source.path),
        source_split=meta.split,
        split_seed=split_seed,
        val_fraction=val_fraction,
    )
    arrays = source.load()

    def demos() -> Iterator[ExportDemo]:
        env = BimanualEnv.from_config(config)
        try:
            for k in range(len(arrays)):
                start, _ = env.reset(options={"parameters": arrays.parameters[k]})
                yield _demo(arrays, k, splits[k], start, meta.sequence_ticks(arrays.sequence[k]))
        finally:
            env.close()

    return info, demos()


def _demo(
    arrays: DemoArrays, k: int, split: str, start: dict[str, np.ndarray], ticks: int
) -> ExportDemo:
    """Demo ``k`` as an episode of its own ``ticks`` (the file's padding left out)."""
    from hdril.envs import actions_from_demo

    states = arrays.states[k, :ticks]
    joints = arrays.joint_positions[k, :ticks].reshape(ticks, -1)
    after = {"state": states, "joint_positions": joints}
    before = {key: np.concatenate([start[key][None], after[key][:-1]]) for key in after}
    rewards = np.zeros(ticks)
    rewards[-1] = 1.0
    dones = np.zeros(ticks, dtype=np.int64)
    dones[-1] = 1
    return ExportDemo(
        name=f"demo_{k}",
        index=int(arrays.index[k]),
        split=split,
        parameters=arrays.parameters[k].copy(),
        observations=before,
        next_observations=after,
        actions=actions_from_demo(arrays.ik_targets[k, :ticks], arrays.gripper_closed[k, :ticks]),
        rewards=rewards,
        dones=dones,
        primitive=arrays.primitive[k, :ticks].astype(np.int64),
        phase=arrays.phase[k, :ticks].astype(np.int64),
    )
