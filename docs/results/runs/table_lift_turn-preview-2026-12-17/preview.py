"""Trivial baselines' trajectory errors on table_lift_wide and table_lift_turn, offline.

Not ``hdril evaluate``: that refuses data with several primitive orders until the models take
them. This fits the three closed-form baselines on the first state of each training demo and
scores the predicted gripper positions against the held-out demos, on each demo's own ticks
(padding excluded). No execution, so no success rates.

    .venv/bin/python docs/results/runs/table_lift_turn-preview-2026-12-17/preview.py
"""

from __future__ import annotations

import numpy as np

from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec

FILES = {
    "table_lift_wide": "runs/wide/data/table_lift_wide/{}.h5",
    "table_lift_turn": "runs/turn/data/table_lift_turn/{}.h5",
}


def main() -> None:
    for task, pattern in FILES.items():
        train = DemoDataset(pattern.format("train"))
        test = DemoDataset(pattern.format("test"))
        a, b = train.load(("states", "primitive")), test.load(("states", "primitive", "sequence"))
        positions = DataSpec.from_meta(train.meta).position_indices()
        first_mean, first_std = a.states[:, 0].mean(0), a.states[:, 0].std(0) + 1e-3
        x_train = (a.states[:, 0] - first_mean) / first_std
        x_test = (b.states[:, 0] - first_mean) / first_std
        y_train = a.states[:, :, positions].reshape(len(a), -1)
        design = np.c_[np.ones(len(a)), x_train]
        weights = np.linalg.solve(
            design.T @ design + 1e-3 * np.eye(design.shape[1]), design.T @ y_train
        )
        nearest = np.argmin(((x_test[:, None] - x_train[None]) ** 2).sum(-1), axis=1)
        predictions = {
            "average": np.broadcast_to(y_train.mean(0), (len(b), y_train.shape[1])),
            "nearest": y_train[nearest],
            "ridge": np.c_[np.ones(len(b)), x_test] @ weights,
        }
        truth = b.states[:, :, positions]
        valid = b.primitive >= 0
        for name, flat in predictions.items():
            predicted = flat.reshape(truth.shape)
            gap = (predicted - truth).reshape(*truth.shape[:2], -1, 3)
            error = 100 * np.linalg.norm(gap, axis=-1).mean(-1)  # cm per tick, grippers averaged
            by_order = [
                f"order {s}: {error[(b.sequence == s)[:, None] & valid].mean():.2f}"
                for s in np.unique(b.sequence)
            ]
            print(f"{task} {name}: {error[valid].mean():.2f} cm ({', '.join(by_order)})")


if __name__ == "__main__":
    main()
