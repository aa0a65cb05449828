"""``hdril.training.main``: every committed config, run directories, resume, errors, DDP."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hdril import run_dirs
from hdril.models import variants as V
from hdril.training import main

ROOT = Path(__file__).resolve().parents[1]
OVERLAYS = ("trainer", "scale", "logger", "size")  # partial configs laid over a variant's
# closed-form, tested in tests/models/test_baselines.py and test_nearest_order.py
BASELINES = ("average", "nearest", "ridge", "nearest_order")
CONFIGS = sorted(
    p
    for p in (ROOT / "conf").glob("*/*.yaml")
    if p.parent.name not in OVERLAYS and p.stem.removesuffix("_multi") not in BASELINES
)
TINY = [
    "--model.init_args.hidden_size", "8",
    "--model.init_args.encoder_fc_layers", "2",
    "--model.init_args.decoder_fc_layers", "2",
    "--data.batch_size", "4",
]  # fmt: skip
QUIET = ["--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false"]


def _args(config: Path, train: Path, test: Path, runs: Path, *extra: str) -> list[str]:
    return [
        "-c", str(config), *TINY, *QUIET,
        "--data.train_path", str(train), "--data.test_path", str(test),
        "--run_root", str(runs), *extra,
    ]  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_every_variant_of_table_2_and_ode_has_a_config() -> None:
    names = {p.stem for p in CONFIGS if p.parent.name == "table_lift"}
    assert names == {
        "gru_gru", "res", "int", "resint", "gru_gru_multi", "res_multi", "int_multi",
        "resint_multi", "ode", "planner",
    }  # fmt: skip
    assert {p.stem for p in CONFIGS if p.parent.name == "peg_in_hole"} == {
        "gru_gru",
        "resint",
        "resint_multi",
        "planner",
    }


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_config_runs_fast_dev_run(
    config: Path, table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    args = _args(
        config, table_lift_train, table_lift_test, tmp_path, "--trainer.fast_dev_run", "true"
    )
    assert main(["fit", *args]) == 0


def test_fit_test_predict_run_directory(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    config = ROOT / "conf/table_lift/resint_multi.yaml"
    args = _args(config, table_lift_train, table_lift_test, tmp_path)
    fit = ["--trainer.max_epochs", "2", "--trainer.log_every_n_steps", "1"]
    assert main(["fit", *args, *fit]) == 0
    run = tmp_path / "table_lift/resint_multi/seed0"
    for name in ("config.yaml", "metrics.csv", "checkpoints/best.ckpt", "checkpoints/last.ckpt"):
        assert (run / name).is_file(), name
    epochs = {r["epoch"] for r in _rows(run / "metrics.csv") if r.get("val/err_cm/grasp")}
    assert epochs == {"0", "1"}

    assert main(["validate", *args, "--ckpt_path", "last"]) == 0
    assert any(r.get("val/err_cm/grasp") for r in _rows(run / "validate/metrics.csv"))
    assert main(["test", *args, "--ckpt_path", "best"]) == 0
    test_rows = _rows(run / "test/metrics.csv")
    assert any(r.get("test/err_cm/grasp") for r in test_rows)
    assert any(r.get("test/err_cm_std/retract") for r in test_rows)

    assert main(["predict", *args, "--ckpt_path", "last"]) == 0
    written = torch.load(run / "predict/predictions.pt")
    model = V.ResIntMulti.load_from_checkpoint(run / "checkpoints/last.ckpt", weights_only=True)
    model.eval()
    from hdril.data.reader import DemoDataset

    arrays = DemoDataset(table_lift_test).load()
    states = torch.as_tensor(arrays.states, dtype=torch.float32)
    with torch.no_grad():
        again = model.rollout(states[:, :1])
    assert torch.equal(written["index"], torch.as_tensor(arrays.index))
    assert torch.equal(written["states"][:, 1:], again)

    # resume: same directory, earlier metrics kept, training continues from epoch 2
    steps_before = run_dirs.optimiser_steps(run)
    assert steps_before is not None and steps_before > 0
    assert main(["fit", *args, "--trainer.max_epochs", "3", "--ckpt_path", "last"]) == 0
    assert run_dirs.optimiser_steps(run) == steps_before * 3 // 2  # counts the earlier epochs
    assert (run / "metrics.part1.csv").is_file()
    assert {r["epoch"] for r in _rows(run / "metrics.csv") if r.get("val/loss")} == {"2"}
    assert not (tmp_path / "table_lift/resint_multi/seed0-2").exists()
    # a fresh fit with the same seed does not overwrite the run
    assert main(["fit", *args, "--trainer.max_epochs", "1"]) == 0
    assert (tmp_path / "table_lift/resint_multi/seed0-2/checkpoints/last.ckpt").is_file()


def _step_of(checkpoint: Path) -> int:
    return torch.load(checkpoint, map_location="cpu", weights_only=False)["global_step"]


@pytest.mark.parametrize(("max_steps", "validations"), [(6, 2), (4, 1), (8, 2)])
def test_a_step_limit_ends_with_a_validation(
    max_steps: int, validations: int, table_lift_train: Path, tmp_path: Path
) -> None:
    """Epochs of 4 steps: a limit mid-epoch (6) validates at its last step as a time limit
    would; a limit on an epoch's end (4, 8) validates once there, not twice."""
    config = ROOT / "conf/table_lift/gru_gru.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path, "--data.batch_size", "1")
    fit = ["--trainer.limit_train_batches", "4", "--trainer.max_steps", str(max_steps)]
    assert main(["fit", *args, *fit]) == 0
    run = tmp_path / "table_lift/gru_gru/seed0"
    checks = [r for r in _rows(run / "metrics.csv") if r.get("val/err_cm/all")]
    assert len(checks) == validations
    assert {r["epoch"] for r in checks} == {str(e) for e in range(validations)}
    assert _step_of(run / "checkpoints/last.ckpt") == max_steps
    # the steps run, as the fit records them; the metrics' step column is the step being run
    assert run_dirs.optimiser_steps(run) == max_steps
    assert max(int(r["step"]) for r in checks) == max_steps - 1


def test_last_checkpoint_is_the_newest_state_not_the_best(
    table_lift_train: Path, tmp_path: Path
) -> None:
    """Monitored on the step itself (min), the first validation stays the best one, so only the
    newest-state rule can put the final step in ``last.ckpt``."""
    config = ROOT / "conf/table_lift/gru_gru.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path, "--data.batch_size", "1")
    fit = ["--trainer.limit_train_batches", "2", "--trainer.max_steps", "5"]
    monitor = ["--checkpoint.monitor", "step", "--checkpoint.mode", "min"]
    assert main(["fit", *args, *fit, *monitor]) == 0
    checkpoints = tmp_path / "table_lift/gru_gru/seed0/checkpoints"
    assert _step_of(checkpoints / "best.ckpt") == 2
    assert _step_of(checkpoints / "last.ckpt") == 5


def test_same_seed_same_loss_curve(table_lift_train: Path, tmp_path: Path) -> None:
    config = ROOT / "conf/table_lift/resint.yaml"
    curves = []
    for name in ("a", "b"):
        args = _args(config, table_lift_train, table_lift_train, tmp_path, "--run_name", name)
        extra = ["--trainer.max_epochs", "2", "--trainer.log_every_n_steps", "1"]
        assert main(["fit", *args, *extra, "--seed_everything", "3"]) == 0
        rows = _rows(tmp_path / f"table_lift/resint/{name}/metrics.csv")
        curves.append([r["train/loss"] for r in rows if r.get("train/loss")])
    assert len(curves[0]) >= 3 and curves[0] == curves[1]


def test_print_config_shows_the_schema(
    table_lift_train: Path, capsys: pytest.CaptureFixture
) -> None:
    config = ROOT / "conf/table_lift/ode.yaml"
    assert main(["fit", "-c", str(config), "--print_config"]) == 0
    out = capsys.readouterr().out
    assert "class_path: hdril.models.variants.ODE" in out
    assert "ode_solver: rk4" in out and "kl_weight" in out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--model.init_args.hidden_size", "0"], "hidden_size must be >= 1"),
        (["--model.init_args.kl_weight", "-0.5"], "kl_weight must be >= 0"),
        (["--data.val_fraction", "1.5"], "val_fraction"),
        (["--data.observed", "70"], "observed=70 leaves nothing"),
        (["--model.init_args.hidden_size", "big"], "hidden_size"),
        (["--model.init_args.fc_activation", "sigmoidish"], "fc_activation"),
        (["--model.init_args.ode_solver", "magic"], "ode_solver"),
        (["--data.train_path", "/nonexistent/train.h5"], "no such file"),
    ],
)
def test_bad_config_value_is_a_clear_error(
    extra: list[str],
    message: str,
    table_lift_train: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture,
) -> None:
    config = ROOT / "conf/table_lift/ode.yaml"
    args = _args(
        config, table_lift_train, table_lift_train, tmp_path, "--trainer.fast_dev_run", "true"
    )
    assert main(["fit", *args, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_multi_model_with_demo_windows_is_a_clear_error(
    table_lift_train: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    config = ROOT / "conf/table_lift/res_multi.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path, "--data.windows", "demo")
    assert main(["fit", *args, "--trainer.fast_dev_run", "true"]) == 2
    assert "data.windows: primitive" in capsys.readouterr().err


def test_two_process_ddp_fit(table_lift_train: Path, tmp_path: Path) -> None:
    config = ROOT / "conf/table_lift/resint.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path)
    ddp = [
        "--trainer.accelerator", "cpu", "--trainer.devices", "2", "--trainer.strategy", "ddp",
        "--trainer.max_epochs", "1", "--data.val_fraction", "0.25",
    ]  # fmt: skip
    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    env.pop("LOCAL_RANK", None)
    env.pop("HDRIL_RUN_DIR", None)
    script = Path(sys.executable).with_name("hdril")  # the console script users run
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "hdril.training"]
    proc = subprocess.run(
        [*command, "fit", *args, *ddp],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "table_lift/resint/seed0"
    assert (run / "checkpoints/last.ckpt").is_file()
    assert not (tmp_path / "table_lift/resint/seed0-2").exists()  # both ranks used one run dir
    rows = _rows(run / "metrics.csv")
    assert any(r.get("val/err_cm/all") for r in rows)
    ckpt = torch.load(run / "checkpoints/last.ckpt", weights_only=True)
    # 6 training demos, 2 processes, batch 4: each rank sees 3 demos in 1 batch
    assert ckpt["global_step"] == 1


def test_tensorboard_and_wandb_loggers(table_lift_train: Path, tmp_path: Path) -> None:
    config = ROOT / "conf/table_lift/gru_gru.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path)
    extra = ["--trainer.max_epochs", "1", "--trainer.limit_train_batches", "1"]
    assert main(["fit", *args, *extra, "--log_to", "[csv, tensorboard, wandb]"]) == 0
    run = tmp_path / "table_lift/gru_gru/seed0"
    assert (run / "metrics.csv").is_file()
    assert list(run.glob("events.out.tfevents.*"))


def test_hdril_command_hands_over_to_lightning(capsys: pytest.CaptureFixture) -> None:
    from hdril.cli import main as hdril_main

    assert (
        hdril_main(["fit", "-c", str(ROOT / "conf/table_lift/resint.yaml"), "--print_config"]) == 0
    )
    assert "hdril.models.variants.ResInt" in capsys.readouterr().out


def test_ckpt_path_last_before_any_run(
    table_lift_train: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    config = ROOT / "conf/table_lift/gru_gru.yaml"
    args = _args(config, table_lift_train, table_lift_train, tmp_path)
    assert main(["test", *args, "--ckpt_path", "last"]) == 2
    assert "no last*.ckpt" in capsys.readouterr().err
    quick = ["--trainer.max_epochs", "1", "--trainer.limit_train_batches", "1"]
    assert main(["fit", *args, *quick, "--ckpt_path", "last"]) == 0  # starts a new run
    assert (tmp_path / "table_lift/gru_gru/seed0/checkpoints/last.ckpt").is_file()
    bigger = ["--model.init_args.hidden_size", "16"]
    assert main(["test", *args, *bigger, "--ckpt_path", "last"]) == 2
    assert "does not fit the configured model" in capsys.readouterr().err


def test_peg_like_layout_logs_errors_per_phase(synthetic_peg: Path, tmp_path: Path) -> None:
    config = ROOT / "conf/peg_in_hole/resint_multi.yaml"
    args = _args(config, synthetic_peg, synthetic_peg, tmp_path)
    assert main(["test", *args]) == 0  # an untrained model: only the metric names matter here
    rows = _rows(tmp_path / "synthetic/resint_multi/seed0/test/metrics.csv")
    logged = {k for r in rows for k, v in r.items() if v}
    assert {
        "test/err_cm_phase/table_1",
        "test/err_cm_phase/connect",
        "test/err_cm/prim12",
    } <= logged
