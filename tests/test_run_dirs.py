"""Run directories: names, free names, finding checkpoints again, curves, and no torch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hdril import run_dirs
from hdril.errors import HdrilError
from hdril.run_dirs import load_curves
from tests.report.fabricate import write_train_run


def test_names_of_runs_trials_and_checkpoints(tmp_path: Path) -> None:
    run = run_dirs.training_run(tmp_path, "table_lift", "gru_gru", run_dirs.seed_name(3))
    assert run == tmp_path / "table_lift" / "gru_gru" / "seed3"
    assert run_dirs.checkpoint(run) == run / "checkpoints" / "best.ckpt"
    assert run_dirs.run_of(run_dirs.checkpoint(run, "last")) == run
    assert run_dirs.run_of(tmp_path / "loose.ckpt") == tmp_path
    assert run_dirs.trial_name(7) == "trial-0007"
    assert run_dirs.study_root("runs", "s") == Path("runs/sweeps/s")


def test_free_dir_skips_taken_names_but_reuses_empty_ones(tmp_path: Path) -> None:
    assert run_dirs.free_dir(tmp_path, "seed0") == tmp_path / "seed0"
    (tmp_path / "seed0").mkdir()
    assert run_dirs.free_dir(tmp_path, "seed0") == tmp_path / "seed0"  # empty: free
    (tmp_path / "seed0" / "config.yaml").write_text("x")
    (tmp_path / "seed0-2").mkdir()
    (tmp_path / "seed0-2" / "f").write_text("x")
    assert run_dirs.free_dir(tmp_path, "seed0") == tmp_path / "seed0-3"
    assert run_dirs.is_taken(tmp_path / "seed0") and not run_dirs.is_taken(tmp_path / "nope")


def test_find_checkpoint_takes_the_newest_of_the_named_runs(tmp_path: Path) -> None:
    with pytest.raises(HdrilError, match=r"--ckpt_path last: no last\*\.ckpt under"):
        run_dirs.find_checkpoint(tmp_path, "seed0", "last")
    for k, name in enumerate(("seed0", "seed0-2")):
        ckpt = run_dirs.checkpoint(tmp_path / name, "last")
        ckpt.parent.mkdir(parents=True)
        ckpt.write_bytes(b"x")
        os.utime(ckpt, (1000 + k, 1000 + k))
    assert run_dirs.find_checkpoint(tmp_path, "seed0", "last") == tmp_path / "seed0-2" / (
        "checkpoints/last.ckpt"
    )


def test_evaluation_dirs_and_metrics_parts_are_numbered(tmp_path: Path) -> None:
    assert run_dirs.evaluation_dir(tmp_path) == tmp_path / "evaluation"
    (tmp_path / "evaluation").mkdir()
    assert run_dirs.evaluation_dir(tmp_path) == tmp_path / "evaluation-2"
    assert run_dirs.set_aside_metrics(tmp_path) is None
    for n in (1, 2):
        (tmp_path / "metrics.csv").write_text(f"step\n{n}\n")
        assert run_dirs.set_aside_metrics(tmp_path) == tmp_path / f"metrics.part{n}.csv"
    assert [p.name for p in run_dirs.metrics_parts(tmp_path)] == [
        "metrics.part1.csv",
        "metrics.part2.csv",
    ]


def test_config_class_path_and_seed(tmp_path: Path) -> None:
    assert run_dirs.config_class_path(tmp_path) is None and run_dirs.train_seed(tmp_path) is None
    (tmp_path / "config.yaml").write_text(
        "seed_everything: 4\nmodel:\n  class_path: hdril.models.variants.Int\n"
    )
    assert run_dirs.config_class_path(tmp_path) == "hdril.models.variants.Int"
    assert run_dirs.train_seed(tmp_path) == 4
    (tmp_path / "config.yaml").write_text("model: [unclosed")
    assert run_dirs.config_class_path(tmp_path) is None  # unreadable: as if absent


def test_resumed_metrics_parts_are_read_first(tmp_path: Path) -> None:
    run = write_train_run(tmp_path / "r", ["grasp"], epochs=2)
    (run / "metrics.part1.csv").write_text("epoch,step,train/loss\n0,1,9.0\n")
    curves = load_curves(run)
    assert curves.get("train/loss").value[0] == 9.0
    with pytest.raises(HdrilError, match=r"no metrics\.csv"):
        load_curves(tmp_path)


def test_run_dirs_and_results_do_not_import_torch() -> None:
    code = "import sys, hdril.run_dirs, hdril.eval.results; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_fit_summary_round_trip_and_bad_files(tmp_path: Path) -> None:
    assert run_dirs.optimiser_steps(tmp_path) is None  # a fit still running, or an old run
    run_dirs.write_fit_summary(tmp_path, optimiser_steps=297, epochs=4, interrupted=False)
    assert run_dirs.optimiser_steps(tmp_path) == 297
    (tmp_path / run_dirs.FIT_FILE).write_text("[1]")
    with pytest.raises(HdrilError, match=r"fit\.json: not a fit summary"):
        run_dirs.optimiser_steps(tmp_path)
    (tmp_path / run_dirs.FIT_FILE).write_text('{"optimiser_steps": -1}')
    with pytest.raises(HdrilError, match="'optimiser_steps' must be a non-negative integer"):
        run_dirs.optimiser_steps(tmp_path)
