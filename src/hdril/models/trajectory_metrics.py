"""The errors every trajectory predictor reports, learned or closed-form, logged one way.

Dynamics models and the closed-form baselines are compared on the same numbers: the free-running
gripper error per primitive and per phase (cm) of validation and test, under the same metric
names (``val/err_cm/<primitive>``, ``test/err_cm_phase/<phase>``, ...), which checkpointing,
sweeps and reports read. A predictor mixes this in before its LightningModule base and provides
``spec``, ``position_indices``, ``normalize``, ``rollout(observed)`` and ``_evaluate(batch,
stage)`` (which calls :meth:`TrajectoryMetrics.update_rollout_errors`); ``error_metrics`` builds
the accumulators it updates.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hdril.data.spec import DataSpec
from hdril.models.metrics import GroupedError, tick_error_cm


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
    position_indices: list[int]

    def update_rollout_errors(self, batch: dict[str, Any], stage: str) -> None:
        """Free-run the batch from its observed states: log the normalised MSE and add the
        per-tick gripper errors (cm) to the stage's per-primitive and per-phase accumulators."""
        states = batch["states"]
        k = self.spec.observed
        pred = self.rollout(states[:, :k], batch.get("sequence"))  # type: ignore[attr-defined]
        target = states[:, k:]
        normalize = self.normalize  # type: ignore[attr-defined]
        primitive, phase = batch["primitive"][:, k:], batch["phase"][:, k:]
        errors = tick_error_cm(pred, target, self.position_indices)
        if self.spec.fixed_sequence:
            free_mse = F.mse_loss(normalize(pred), normalize(target))
        else:  # only the ticks each demo ran: a shorter order's padding is no prediction
            valid = primitive >= 0
            free_mse = F.mse_loss(normalize(pred)[valid], normalize(target)[valid])
            errors, primitive, phase = errors[valid], primitive[valid], phase[valid]
        self.log(  # type: ignore[attr-defined]
            f"{stage}/free_mse", free_mse, batch_size=states.shape[0], sync_dist=True
        )
        self.metrics[f"{stage}_primitive"].update(errors, primitive)
        self.metrics[f"{stage}_phase"].update(errors, phase)

    def _log_errors(self, stage: str) -> None:
        for kind, names in (
            ("primitive", self.spec.primitive_names),
            ("phase", self.spec.phase_names),
        ):
            metric = self.metrics[f"{stage}_{kind}"]
            mean, std = metric.compute()
            prefix = f"{stage}/err_cm" if kind == "primitive" else f"{stage}/err_cm_phase"
            # a primitive no demo of the stage ran (a skippable one) has no error, not a NaN one
            seen = [i for i, n in enumerate(names) if float(metric.count[i]) > 0]
            values = {f"{prefix}/{names[i]}": mean[i].float() for i in seen}
            values |= {f"{prefix}_std/{names[i]}": std[i].float() for i in seen}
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
        pred = self.rollout(states[:, :k], batch.get("sequence"))
        return {"index": batch["index"], "states": torch.cat([states[:, :k], pred], dim=1)}
