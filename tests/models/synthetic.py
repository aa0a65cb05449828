"""Small synthetic datasets written with the real writer, for layouts not generated yet."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hdril.data.schema import FORMAT_VERSION, DatasetMeta
from hdril.data.writer import DatasetWriter

COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")


def write_synthetic(
    path: Path,
    objects: tuple[str, ...],
    primitive_ticks: tuple[int, ...],
    primitive_phases: tuple[int, ...],
    phase_names: tuple[str, ...],
    demos: int,
    seed: int = 0,
) -> Path:
    """Smooth random trajectories (unit quaternions) with the given layout."""
    entities = ("right_gripper", "left_gripper", *objects)
    features = tuple(f"{e}.{c}" for e in entities for c in COMPONENTS)
    names = tuple(f"prim{k}" for k in range(len(primitive_ticks)))
    t = sum(primitive_ticks)
    meta = DatasetMeta(
        format_version=FORMAT_VERSION,
        task="synthetic",
        split="train",
        root_seed=seed,
        target_demos=demos,
        shard=(1, 1),
        feature_names=features,
        entity_names=entities,
        primitive_names=names,
        primitive_ticks=primitive_ticks,
        phase_names=phase_names,
        primitive_phases=primitive_phases,
        parameter_names=("offset",),
        generator_config={},
        code_version="test",
        num_demos=0,
        attempts=0,
        successes=0,
    )
    rng = np.random.default_rng(seed)
    primitive = np.repeat(np.arange(len(primitive_ticks)), primitive_ticks)
    with DatasetWriter.create(path, meta) as writer:
        for k in range(demos):
            states = np.cumsum(rng.normal(0, 0.01, (t, len(entities), 7)), axis=0)
            quat = np.zeros((t, len(entities), 4))
            quat[..., 3] = 1.0
            states[..., 3:] = quat
            writer.append(
                {
                    "states": states.reshape(t, -1),
                    "primitive": primitive,
                    "phase": np.asarray(primitive_phases)[primitive],
                    "gripper_closed": np.zeros((t, 2)),
                    "joint_positions": np.zeros((t, 2, 9)),
                    "ik_targets": np.zeros((t, 2, 7)),
                    "parameters": np.zeros(1),
                    "index": k,
                    "attempt": 0,
                    "seed": k,
                }
            )
    return path
