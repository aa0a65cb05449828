"""``hdril fit|validate|test|predict`` on bad input: one line, non-zero, nothing lost."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import h5py
import pytest
import torch

from hdril import run_dirs
from hdril.cli import main as hdril
from hdril.errors import HdrilError
from hdril.training import SIGTERM_STATUS, FiniteGuard
from tests.test_training import ROOT, _args

CONFIG = ROOT / "conf/table_lift/gru_gru.yaml"
ONE_EPOCH = [
    "--trainer.max_epochs", "1",
    "--trainer.limit_train_batches", "1",
    "--trainer.limit_val_batches", "1",
]  # fmt: skip


def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "error:" in lines[0]
    return lines[0]


@pytest.fixture
def trained(table_lift_train: Path, table_lift_test: Path, tmp_path: Path) -> tuple[list, Path]:
    args = _args(CONFIG, table_lift_train, table_lift_test, tmp_path / "runs")
    assert hdril(["fit", *args, *ONE_EPOCH]) == 0
    return args, tmp_path / "runs/table_lift/gru_gru/seed0"


def test_logger_files_combine_and_write_into_the_run(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    args = _args(CONFIG, table_lift_train, table_lift_test, tmp_path / "runs")
    loggers = ["-c", str(ROOT / "conf/logger/csv.yaml")]
    loggers += ["-c", str(ROOT / "conf/logger/tensorboard.yaml")]
    assert hdril(["fit", *args, *ONE_EPOCH, *loggers]) == 0
    run = tmp_path / "runs/table_lift/gru_gru/seed0"
    assert (run / "metrics.csv").is_file()
    assert list(run.glob("events.out.tfevents.*")), sorted(p.name for p in run.iterdir())
    assert not (Path.cwd() / "lightning_logs").exists()


def test_the_wandb_logger_file_builds_a_run_in_the_run_directory(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path, monkeypatch
) -> None:
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "disabled")
    args = _args(CONFIG, table_lift_train, table_lift_test, tmp_path / "runs")
    logger = ["-c", str(ROOT / "conf/logger/wandb.yaml")]
    monkeypatch.chdir(tmp_path)
    assert hdril(["fit", *args, *ONE_EPOCH, *logger]) == 0
    run = tmp_path / "runs/table_lift/gru_gru/seed0"
    assert (run / "checkpoints/best.ckpt").is_file() and (run / "config.yaml").is_file()
    assert not (tmp_path / "config.yaml").exists() and not (tmp_path / "wandb").exists()


def test_nan_training_data_is_refused_before_training(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path, capsys
) -> None:
    bad = tmp_path / "nan.h5"
    bad.write_bytes(table_lift_train.read_bytes())
    with h5py.File(bad, "r+") as f:
        f["demos/states"][2, 10, 3] = float("nan")
    args = _args(CONFIG, bad, table_lift_test, tmp_path / "runs")
    assert hdril(["fit", *args, *ONE_EPOCH]) == 2
    assert "non-finite states in demos" in one_line(capsys.readouterr().err)
    assert not list((tmp_path / "runs").rglob("*.ckpt"))
    args = _args(CONFIG, table_lift_train, bad, tmp_path / "runs2")
    assert hdril(["test", *args]) == 2
    assert "non-finite states" in one_line(capsys.readouterr().err)


def test_a_diverged_loss_or_nan_metric_stops_the_run() -> None:
    guard = FiniteGuard()
    trainer = SimpleNamespace(current_epoch=0, global_step=3, sanity_checking=False)
    guard.on_train_batch_end(trainer, None, {"loss": torch.tensor(1.0)}, None, 0)
    with pytest.raises(HdrilError, match="training loss is nan"):
        guard.on_train_batch_end(trainer, None, {"loss": torch.tensor(float("nan"))}, None, 0)
    trainer.callback_metrics = {"test/err_cm/all": torch.tensor(float("inf")), "x": 1}
    with pytest.raises(HdrilError, match=r"test metrics are NaN or infinite \(test/err_cm/all"):
        guard.on_test_epoch_end(trainer, None)
    guard.on_validation_epoch_end(trainer, None)  # only val/ metrics count there


class _SigtermAfterTwoSteps(FiniteGuard):
    """The fit's own guard, which also sends this process SIGTERM after its second step (its
    first validation has written a checkpoint), as a job scheduler or ``kill`` would."""

    def on_train_batch_end(self, trainer: Any, *args: Any) -> None:
        super().on_train_batch_end(trainer, *args)
        if trainer.global_step == 2:
            os.kill(os.getpid(), signal.SIGTERM)


def test_a_fit_stopped_by_sigterm_fails_and_resumes(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    """Lightning ends a fit on SIGTERM with a SystemExit that carries no code; read as success,
    ``hdril reproduce`` marked such a run trained and evaluated its early checkpoint."""
    args = _args(CONFIG, table_lift_train, table_lift_test, tmp_path / "runs")
    steps = ["--trainer.max_steps", "4", "--trainer.val_check_interval", "1"]
    run = tmp_path / "runs/table_lift/gru_gru/seed0"
    monkeypatch.setattr("hdril.training.FiniteGuard", _SigtermAfterTwoSteps)
    before = signal.getsignal(signal.SIGTERM)
    try:
        assert hdril(["fit", *args, *steps]) == SIGTERM_STATUS == 143
    finally:
        signal.signal(signal.SIGTERM, before)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "hdril: error: stopped by SIGTERM before the fit ended" in err.splitlines()[-1]
    assert not (run / run_dirs.FIT_FILE).exists()  # no summary of a fit that did not end
    assert (run / "checkpoints/last.ckpt").is_file()
    monkeypatch.setattr("hdril.training.FiniteGuard", FiniteGuard)
    assert hdril(["fit", *args, *steps, "--ckpt_path", "last"]) == 0
    assert run_dirs.optimiser_steps(run) == 4


@pytest.mark.parametrize("command", ["fit", "test", "predict", "validate"])
def test_truncated_checkpoints_are_one_line_and_keep_the_metrics(
    trained: tuple[list, Path], command: str, capsys
) -> None:
    args, run = trained
    last = run / "checkpoints/last.ckpt"
    last.write_bytes(last.read_bytes()[:1000])
    metrics = (run / "metrics.csv").read_text()
    capsys.readouterr()
    for ckpt in (str(last), "last"):
        assert hdril([command, *args, "--ckpt_path", ckpt]) == 2
        assert "not a readable checkpoint" in one_line(capsys.readouterr().err)
    assert (run / "metrics.csv").read_text() == metrics
    assert not list(run.glob("metrics.part*.csv"))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seed_everything", str(2**40)], "--seed_everything must be between 0 and"),
        (["--seed_everything", "-5"], "--seed_everything must be between 0 and"),
        (["--trainer.max_epochs", "abc"], "trainer.max_epochs"),
        (["--no_such_option", "1"], "unrecognized arguments"),
        (["--ckpt_path", "/proc"], "a directory, not a checkpoint file"),
    ],
)
def test_bad_fit_arguments_are_one_line(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path, extra, message, capsys
) -> None:
    args = _args(CONFIG, table_lift_train, table_lift_test, tmp_path / "runs")
    assert hdril(["fit", *args, *extra]) == 2
    assert message in one_line(capsys.readouterr().err)
