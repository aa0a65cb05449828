"""The contract end to end: real ``hdril evaluate`` output (simulated rollouts) into the report.

Slow tier: it executes rollouts in the simulator. The fabricated directories of the other tests
follow the contract as written; this one checks the evaluation code really writes it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hdril.eval.results import load_runs
from hdril.report.dashboard import ReportOptions, write_report
from tests.report.conftest import TrainedRun


@pytest.mark.slow
def test_report_of_real_evaluations(
    trained_int: TrainedRun, table_lift_test: Path, tmp_path: Path
) -> None:
    from hdril.eval.evaluate import EvaluationRequest, evaluate

    study = tmp_path / "eval"
    evaluate(EvaluationRequest(test_path=table_lift_test, out=study / "expert", max_starts=2))
    evaluate(
        EvaluationRequest(
            test_path=table_lift_test,
            out=study / "resint_multi",
            checkpoint=trained_int.checkpoint,
            samples=2,
            max_starts=2,
            gifs=1,
            replan=False,
        )
    )
    runs = load_runs([study])
    assert [r.variant for r in runs] == ["expert", "resint_multi"]
    model = runs[1]
    assert model.projections is not None and model.projections.demo.shape[0] == 2
    assert model.curves is not None  # train_run points at the fit's run directory
    assert sum(r.gif is not None and r.gif.is_file() for r in model.rollouts) == 1
    report = write_report(runs, tmp_path / "out", ReportOptions(attention_step=1))
    page = report.path.read_text()
    assert page.count("data:image/gif;base64,") == 1
    assert list(report.attention) == ["ResInt Multi"]
