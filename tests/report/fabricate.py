"""Evaluation directories made up to the ``hdril evaluate`` contract, with small arrays.

The report must not wait for real evaluations (minutes of simulation) to be tested, and its
tests must not break when the evaluation code changes how it computes things, only when the
contract changes. So this writes ``evaluation.json``, ``projections.npz``, rollout GIFs and a
training run's ``metrics.csv`` exactly as the contract describes, from seeded random data.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np

COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")
TABLE_LIFT_ENTITIES = ("right_gripper", "left_gripper", "table")
TABLE_LIFT_PRIMITIVES = ("grasp", "move", "lift", "extend", "place", "retract")
TABLE_LIFT_TICKS = (10, 12, 12, 12, 12, 12)


def feature_names(entities: Sequence[str] = TABLE_LIFT_ENTITIES) -> tuple[str, ...]:
    return tuple(f"{e}.{c}" for e in entities for c in COMPONENTS)


def write_gif(path: Path, seed: int, frames: int = 4, size: int = 24) -> Path:
    """A tiny animated GIF (coloured squares), standing in for a rendered rollout."""
    rng = np.random.default_rng(seed)
    data = np.zeros((frames, size, size, 3), dtype=np.uint8)
    for k in range(frames):
        data[k, : size // 2 + k, :, :] = rng.integers(0, 255, 3, dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, data, extension=".gif", duration=100, loop=0)
    return path


def write_train_run(path: Path, primitives: Sequence[str], seed: int = 0, epochs: int = 4) -> Path:
    """A training run dir as ``hdril fit`` leaves it: interleaved train/val rows of metrics.csv."""
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True, exist_ok=True)
    val_cols = ["val/loss", "val/err_cm/all", *(f"val/err_cm/{p}" for p in primitives)]
    header = ["epoch", "step", "train/loss", *val_cols]
    lines = [",".join(header)]
    step = 0
    for epoch in range(epochs):
        for _ in range(2):
            step += 1
            train = f"{1.0 / (step + 1) + 0.01 * rng.random():.6f}"
            lines.append(",".join([str(epoch), str(step), train, *[""] * len(val_cols)]))
        vals = [f"{(2.0 + rng.random()) / (epoch + 1):.6f}" for _ in val_cols]
        lines.append(",".join([str(epoch), str(step), "", *vals]))
    (path / "metrics.csv").write_text("\n".join(lines) + "\n")
    (path / "config.yaml").write_text(f"seed_everything: {seed}\nmodel:\n  class_path: x.Y\n")
    return path


def fabricate_eval_dir(
    root: Path,
    name: str,
    *,
    label: str,
    variant: str,
    task: str = "table_lift",
    entities: Sequence[str] = TABLE_LIFT_ENTITIES,
    primitives: Sequence[str] = TABLE_LIFT_PRIMITIVES,
    ticks: Sequence[int] = TABLE_LIFT_TICKS,
    group_by: str = "primitive",
    starts: int = 3,
    samples: int = 4,
    seed: int = 0,
    error_scale: float = 5.0,
    successes: int = 2,
    gifs: int = 2,
    uses_planner: bool = False,
    checkpoint: str | None = None,
    train_run: str | None = None,
    demo_states: np.ndarray | None = None,
    projections: bool = True,
    overrides: dict[str, Any] | None = None,
) -> Path:
    """Write one evaluation directory following the contract; returns its path."""
    rng = np.random.default_rng(seed)
    out = root / name
    out.mkdir(parents=True, exist_ok=True)
    features = feature_names(entities)
    t, f = sum(ticks), len(features)
    true_primitive = np.repeat(np.arange(len(primitives)), ticks).astype(np.int64)
    if demo_states is None:
        demo = np.cumsum(rng.normal(0, 0.01, (starts, t, f)), axis=1).astype(np.float32)
    else:
        demo = np.asarray(demo_states[:starts], dtype=np.float32)
        starts, t = demo.shape[0], demo.shape[1]
        true_primitive = true_primitive[:t]
    mean = demo + rng.normal(0, 0.01 * error_scale, demo.shape).astype(np.float32)
    mean[:, 0] = demo[:, 0]
    std = np.abs(rng.normal(0.01, 0.005, demo.shape)).astype(np.float32)
    primitive = np.tile(true_primitive, (starts, 1))
    primitive[0, -3:] = -1  # the first start's plan ends early
    index = np.arange(starts, dtype=np.int64) * 2 + 1
    if projections:
        np.savez_compressed(
            out / "projections.npz",
            index=index,
            demo=demo,
            mean=mean,
            std=std,
            primitive=primitive,
            true_primitive=true_primitive,
            feature_names=np.asarray(features),
            primitive_names=np.asarray(primitives),
        )
    names = list(primitives) if group_by == "primitive" else ["phase 1", "phase 2", "phase 3"]
    means = (error_scale * (1 + rng.random(len(names)))).round(3).tolist()
    stds = (0.5 * error_scale * rng.random(len(names))).round(3).tolist()
    rollouts = []
    for k, idx in enumerate(index.tolist()):
        gif = None
        if k < gifs:
            write_gif(out / "rollouts" / f"{idx}.gif", seed * 100 + k)
            gif = f"rollouts/{idx}.gif"
        ok = k < successes
        rollouts.append(
            {
                "index": idx,
                "success": ok,
                "reason": "" if ok else "table not on the platform",
                "replanned_success": ok or k == successes,
                "gif": gif,
            }
        )
    lo, hi = max(0.0, successes / starts - 0.3), min(1.0, successes / starts + 0.3)
    data: dict[str, Any] = {
        "schema": 1,
        "task": task,
        "label": label,
        "variant": variant,
        "uses_planner": uses_planner,
        "checkpoint": checkpoint,
        "planner_checkpoint": None,
        "train_run": train_run,
        "planner_run": None,
        "test_path": "data/test.h5",
        "num_starts": starts,
        "samples": samples,
        "seed": 0,
        "errors": {
            "group_by": group_by,
            "names": names,
            "mean_cm": means,
            "std_cm": stds,
            "all_mean_cm": float(np.mean(means)),
            "all_std_cm": float(np.mean(stds)),
        },
        "success": {
            "open_loop": {
                "successes": successes,
                "trials": starts,
                "rate": successes / starts,
                "ci95": [lo, hi],
            },
            "replanned": {
                "successes": min(starts, successes + 1),
                "trials": starts,
                "rate": min(starts, successes + 1) / starts,
                "ci95": [lo, min(1.0, hi + 0.1)],
            },
        },
        "planner_accuracy": 0.9 if uses_planner else None,
        "planner_confusion": {
            "labels": [*primitives, "done"],
            "matrix": (np.eye(len(primitives) + 1, dtype=int) * 5 + 1).tolist(),
        }
        if uses_planner
        else None,
        "rollouts": rollouts,
        "command": f"hdril evaluate --ckpt {checkpoint} --out {out.name}",
        "versions": {"hdril": "0.1.0", "torch": "x", "lightning": "y", "pybullet": "z"},
        "created": "2026-01-01T00:00:00+00:00",
        "wall_s": 1.5,
    }
    data.update(overrides or {})
    (out / "evaluation.json").write_text(json.dumps(data, indent=2))
    return out


def fabricate_study(root: Path, train_runs: bool = True) -> Path:
    """A folder of three evaluation dirs (expert, GRU-GRU, HDR-IL), like ``runs/demo/eval``."""
    study = root / "study"
    for k, (name, label, variant, scale) in enumerate(
        (
            ("expert", "Expert", "expert", 0.0),
            ("gru_gru", "GRU-GRU", "gru_gru", 6.0),
            ("hdr_il", "HDR-IL", "resint_multi", 3.0),
        )
    ):
        run = None
        if train_runs and variant != "expert":
            run = str(write_train_run(root / "train" / name, TABLE_LIFT_PRIMITIVES, seed=k))
        fabricate_eval_dir(
            study,
            name,
            label=label,
            variant=variant,
            seed=k,
            error_scale=scale,
            successes=3 if variant == "expert" else k,
            uses_planner=variant == "resint_multi",
            train_run=run,
        )
    return study
