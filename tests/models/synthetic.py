"""Small synthetic datasets written with the real writer, for layouts not generated yet."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hdril.data.generate import pad_ticks
from hdril.data.schema import FORMAT_VERSION, PAD, DatasetMeta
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
    primitive_sequences: tuple[tuple[int, ...], ...] = (),
) -> Path:
    """Smooth random trajectories (unit quaternions) with the given layout.

    With several ``primitive_sequences`` (primitive ids), demo k runs order k mod their number,
    padded like generated data.
    """
    entities = ("right_gripper", "left_gripper", *objects)
    features = tuple(f"{e}.{c}" for e in entities for c in COMPONENTS)
    names = tuple(f"prim{k}" for k in range(len(primitive_ticks)))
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
        primitive_sequences=primitive_sequences,
    )
    rng = np.random.default_rng(seed)
    orders = meta.primitive_sequences
    with DatasetWriter.create(path, meta) as writer:
        for k in range(demos):
            sequence = k % len(orders)
            t = meta.sequence_ticks(sequence)
            primitive = meta.tick_primitives(sequence)[:t]
            states = np.cumsum(rng.normal(0, 0.01, (t, len(entities), 7)), axis=0)
            quat = np.zeros((t, len(entities), 4))
            quat[..., 3] = 1.0
            states[..., 3:] = quat
            writer.append(
                {
                    "states": pad_ticks(states.reshape(t, -1), meta.num_ticks),
                    "primitive": pad_ticks(primitive, meta.num_ticks, fill=PAD),
                    "phase": pad_ticks(
                        np.asarray(primitive_phases)[primitive], meta.num_ticks, fill=PAD
                    ),
                    "gripper_closed": np.zeros((meta.num_ticks, 2)),
                    "joint_positions": np.zeros((meta.num_ticks, 2, 9)),
                    "ik_targets": np.zeros((meta.num_ticks, 2, 7)),
                    "parameters": np.zeros(1),
                    "index": k,
                    "attempt": 0,
                    "seed": k,
                    "sequence": sequence,
                }
            )
    return path
