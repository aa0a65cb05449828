"""One trial: a real ``hdril fit`` of the space's base config with the sampled values.

The fit goes through :func:`hdril.training.run_cli`, the same LightningCLI as ``hdril fit``
(run directory, config.yaml, metrics.csv, checkpoints), with two callbacks added:

* :class:`TrialMonitor` records the validation metric each epoch, tags the trial with its run
  directory, task and variant (user attrs the dashboard shows), and stops a trial whose training
  loss or metric is NaN/inf;
* optuna-integration's ``PyTorchLightningPruningCallback`` (it supports ``lightning.pytorch``)
  reports the metric each epoch and raises ``TrialPruned`` when the pruner says so.

Outcomes: COMPLETE with the space's score of the trial's validations (by default the best, the
epoch ``best.ckpt`` holds; :mod:`hdril.sweep.score`); PRUNED;
FAIL with a ``failure`` attr for a diverged or out-of-memory trial, which ends that trial only.
Errors that would repeat in every trial (a missing data file, a metric the model never logs)
propagate and stop the worker with a clear message instead of burning the whole budget.
"""

from __future__ import annotations

import logging
import math
import os
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import optuna
import torch
from lightning.pytorch.utilities.exceptions import SIGTERMException
from optuna_integration import PyTorchLightningPruningCallback

from hdril.errors import HdrilError
from hdril.models.catalog import variant_of
from hdril.run_dirs import CONFIG_FILE, trial_name
from hdril.sweep import study as S
from hdril.sweep.space import SearchSpace, config_args, override_args

log = logging.getLogger("hdril.sweep")

# Trial defaults the space or --set may override: no progress bars from parallel workers.
QUIET_ARGS: dict[str, Any] = {
    "trainer.enable_progress_bar": False,
    "trainer.enable_model_summary": False,
}


class Diverged(Exception):
    """The trial's loss or metric became NaN or infinite."""


class Surplus(Exception):
    """The trial started after the budget was used up by other workers (a start race)."""


def _value(x: Any) -> float:
    return float(x.detach().float().item()) if isinstance(x, torch.Tensor) else float(x)


class TrialMonitor(L.Callback):
    """Metric history, divergence guard and run-directory tags for one trial."""

    def __init__(self, trial: optuna.Trial, metric: str, direction: str) -> None:
        self.trial = trial
        self.metric = metric
        self.maximize = direction == "maximize"
        self.history: list[float] = []

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        run_dir = Path(trainer.default_root_dir)  # HdrilCLI's run directory
        cls = type(pl_module)
        datamodule = getattr(trainer, "datamodule", None)
        meta = getattr(datamodule, "meta", None)
        self.trial.set_user_attr(S.RUN_DIR, str(run_dir))
        self.trial.set_user_attr(S.CONFIG, str(run_dir / CONFIG_FILE))
        self.trial.set_user_attr(S.VARIANT, variant_of(cls))
        if meta is not None:
            self.trial.set_user_attr(S.TASK, meta.task)
        log.info("trial %d: %s", self.trial.number, run_dir)

    def on_train_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
    ) -> None:
        loss = outputs.get("loss") if isinstance(outputs, Mapping) else outputs
        if loss is not None and not math.isfinite(_value(loss)):
            raise Diverged(f"training loss {_value(loss)} at step {trainer.global_step}")

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        value = trainer.callback_metrics.get(self.metric)
        if value is None:
            logged = ", ".join(sorted(k for k in trainer.callback_metrics if "/" in k)[:12])
            raise HdrilError(
                f"metric {self.metric!r} was not logged by {type(pl_module).__name__} "
                f"(it logs e.g. {logged or 'nothing'}); set 'metric' in the space file"
            )
        number = _value(value)
        if not math.isfinite(number):
            raise Diverged(f"{self.metric} = {number} at epoch {trainer.current_epoch}")
        self.history.append(number)


def worker_label(index: int) -> str:
    """Which process ran a trial (host, pid, worker index): for multi-machine bookkeeping."""
    return f"{socket.gethostname()}:{os.getpid()}:w{index}"


@dataclass
class Objective:
    """The Optuna objective of a sweep; one instance per worker process."""

    space: SearchSpace
    n_trials: int
    study_root: Path  # the study's runs: <run_root>/sweeps/<study>
    extra_configs: Sequence[str] = ()
    extra_args: Mapping[str, Any] = field(default_factory=dict)
    worker: str = "w0"

    def argv(self, values: Mapping[str, Any], number: int) -> list[str]:
        """The ``hdril fit`` arguments of trial ``number``: later ones override earlier ones."""
        return [
            "fit",
            *config_args(self.space, self.extra_configs),
            *override_args(QUIET_ARGS),
            *override_args(self.space.trial_args),
            *override_args(self.extra_args),
            *override_args(values),
            "--run_root",
            str(self.study_root),
            "--run_name",
            trial_name(number),
        ]

    def __call__(self, trial: optuna.Trial) -> float:
        if S.counted_before(trial.study, trial.number) >= self.n_trials:
            trial.set_user_attr(S.SURPLUS, True)
            raise Surplus(f"trial {trial.number}: the study already has its {self.n_trials}")
        values = {p.key: p.suggest(trial) for p in self.space.params}
        argv = self.argv(values, trial.number)
        trial.set_user_attr(S.FIT_ARGS, argv)
        trial.set_user_attr(S.WORKER, self.worker)
        monitor = TrialMonitor(trial, self.space.metric, self.space.direction)
        pruning = PyTorchLightningPruningCallback(trial, monitor=self.space.metric)
        from hdril.training import run_cli

        try:
            run_cli(argv, callbacks=[monitor, pruning])
        except Diverged as exc:
            return self._failed(trial, f"diverged: {exc}")
        except torch.OutOfMemoryError:
            return self._failed(trial, "out of memory")
        except SystemExit as exc:
            if isinstance(exc, SIGTERMException) or isinstance(exc.__context__, KeyboardInterrupt):
                # Lightning turns Ctrl-C and SIGTERM inside fit into SystemExit. Stop the worker
                # as Ctrl-C would: the trial is marked FAIL (not counted); a resume fills its place.
                raise KeyboardInterrupt from None
            raise HdrilError(
                f"trial {trial.number}: hdril fit rejected its arguments (exit status "
                f"{exc.code}; the parser's message is above): {' '.join(argv)}"
            ) from None
        if not monitor.history:
            raise HdrilError(
                f"trial {trial.number}: no validation epoch ran, so there is no {self.space.metric}"
                " to optimise (check trainer.limit_val_batches / check_val_every_n_epoch)"
            )
        score = self.space.score
        if not score.is_default:
            trial.set_user_attr(S.SCORE, score.spelling())
            trial.set_user_attr(S.SCORE_READ, score.validations_read(monitor.history))
        return score.of(monitor.history, monitor.maximize)

    def _failed(self, trial: optuna.Trial, reason: str) -> float:
        """Fail this trial only: NaN tells Optuna it failed, the attr says why (it counts)."""
        trial.set_user_attr(S.FAILURE, reason)
        log.warning("trial %d failed: %s", trial.number, reason)
        return float("nan")
