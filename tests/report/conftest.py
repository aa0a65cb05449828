"""Fixtures for report tests: fabricated evaluation folders and one real, tiny trained model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.eval.results import load_runs
from hdril.report.dashboard import Report, ReportOptions, write_report
from tests.report.fabricate import fabricate_eval_dir, fabricate_study

CONF = Path(__file__).resolve().parents[2] / "conf"


@dataclass(frozen=True)
class TrainedRun:
    run_dir: Path
    checkpoint: Path
    states: np.ndarray  # (N, T, F) real table-lift demos the model was trained on


@pytest.fixture(scope="session")
def trained_int(table_lift_train: Path, tmp_path_factory: pytest.TempPathFactory) -> TrainedRun:
    """A ResInt Multi model (graph attention) trained one tiny epoch on the real fixture."""
    from hdril.data.reader import DemoDataset
    from hdril.training import main

    root = tmp_path_factory.mktemp("fit")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    status = main(
        [
            "fit",
            "-c",
            str(CONF / "table_lift" / "resint_multi.yaml"),
            "-c",
            str(CONF / "trainer" / "quick.yaml"),
            "--data.train_path",
            str(table_lift_train),
            "--data.test_path",
            str(table_lift_train),
            "--data.batch_size",
            "4",
            "--model.init_args.hidden_size",
            "16",
            "--run_root",
            str(root),
            "--trainer.max_epochs",
            "1",
            "--trainer.log_every_n_steps",
            "1",
        ]
    )
    torch.set_num_threads(before)
    assert status == 0
    run_dir = root / "table_lift" / "resint_multi" / "seed0"
    checkpoint = run_dir / "checkpoints" / "best.ckpt"
    assert checkpoint.is_file()
    states = DemoDataset(table_lift_train).load(("states",)).states
    return TrainedRun(run_dir, checkpoint, states)


@dataclass(frozen=True)
class BuiltReport:
    study: Path
    out: Path
    report: Report
    written: set[Path]  # every file the report wrote, anywhere under the fixture's folder


@pytest.fixture(scope="session")
def model_report(trained_int: TrainedRun, tmp_path_factory: pytest.TempPathFactory) -> BuiltReport:
    """One full dashboard (expert, GRU-GRU, HDR-IL with a real checkpoint), drawn once and
    shared: the dashboard, browser and wandb tests all look at the same page."""
    root = tmp_path_factory.mktemp("report")
    study = fabricate_study(root)
    fabricate_eval_dir(
        study,
        "hdr_il",
        label="HDR-IL",
        variant="resint_multi",
        seed=2,
        error_scale=3.0,
        successes=2,
        uses_planner=True,
        checkpoint=str(trained_int.checkpoint),
        train_run=str(trained_int.run_dir),
        demo_states=trained_int.states,
    )
    before = {p for p in root.rglob("*") if p.is_file()}
    out = root / "out"
    options = ReportOptions(attention_primitive="lift", attention_step=2, max_gifs=1)
    report = write_report(load_runs([study]), out, options)
    written = {p for p in root.rglob("*") if p.is_file()} - before
    return BuiltReport(study, out, report, written)
