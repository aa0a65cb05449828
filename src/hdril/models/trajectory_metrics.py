"""The errors every trajectory predictor reports, learned or closed-form, logged one way.

Dynamics models and the closed-form baselines are compared on the same numbers: the free-running
gripper error per primitive and per phase (cm) of validation and test, under the same metric
names (``val/err_cm/<primitive>``, ``test/err_cm_phase/<phase>``, ...), which checkpointing,
sweeps and reports read. A predictor mixes this in before its LightningModule base and provides
``spec``, ``rollout(observed)`` and ``_evaluate(batch, stage)``; ``error_metrics`` builds the
accumulators it updates.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from hdril.data.spec import DataSpec
from hdril.models.metrics import GroupedError


def error_metrics(spec: DataSpec) -> nn.ModuleDict:
    """Per-primitive and per-phase error accumulators of validation and test."""
    return nn.ModuleDict(
        {
            f"{stage}_{kind}": GroupedError(n)
            for stage in ("val", "test")
            for kind, n in (("primitive", spec.num_primitives), ("phase", len(spec.phase_names)))
        }
    )


class TrajectoryMetrics:
    """Lightning's validation/test/predict hooks for a model that rolls out whole trajectories
    (the class mixing this in defines ``rollout`` and ``_evaluate``)."""

    spec: DataSpec
    metrics: nn.ModuleDict

    def _log_errors(self, stage: str) -> None:
        for kind, names in (
            ("primitive", self.spec.primitive_names),
            ("phase", self.spec.phase_names),
        ):
            metric = self.metrics[f"{stage}_{kind}"]
            mean, std = metric.compute()
            prefix = f"{stage}/err_cm" if kind == "primitive" else f"{stage}/err_cm_phase"
            values = {f"{prefix}/{n}": mean[i].float() for i, n in enumerate(names)}
            values |= {f"{prefix}_std/{n}": std[i].float() for i, n in enumerate(names)}
            if kind == "primitive":
                values[f"{stage}/err_cm/all"] = mean[-1].float()
                values[f"{stage}/err_cm_std/all"] = std[-1].float()
            self.log_dict(values)  # type: ignore[attr-defined]
            metric.reset()

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "val")

    def on_validation_epoch_end(self) -> None:
        self._log_errors("val")

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def on_test_epoch_end(self) -> None:
        self._log_errors("test")

    def predict_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, Tensor]:
        states = batch["states"]
        k = self.spec.observed
        pred = self.rollout(states[:, :k])
        return {"index": batch["index"], "states": torch.cat([states[:, :k], pred], dim=1)}
