"""``docs/results/study_trials.py``: every trial of a run's studies with its seeds, beside the
closed-form baselines' validation error on the same split."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import optuna
import pytest
import yaml

from hdril.run_dirs import write_fit_summary
from hdril.sweep.recipes import ENQUEUED_FROM
from hdril.sweep.study import RUN_DIR, SEARCH_ATTR, trial_seed

SCRIPT = Path(__file__).resolve().parents[2] / "docs/results/study_trials.py"


def _run(monkeypatch: pytest.MonkeyPatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *args])
    runpy.run_path(str(SCRIPT), run_name="__main__")


def test_trials_are_listed_with_their_seeds_and_the_baselines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    (run / "tuning").mkdir(parents=True)
    storage = f"sqlite:///{run / 'tuning' / 'optuna.db'}"
    study = optuna.create_study(study_name="toy-recipe-multi", storage=storage)
    study.set_user_attr(SEARCH_ATTR, {"sampler": {"name": "tpe", "seed": 7}})
    for number, (lr, value) in enumerate([(1e-3, 2.5), (3e-4, 1.25), (2e-3, 3.0)]):
        config = tmp_path / f"trial-{number}.yaml"
        config.write_text(yaml.safe_dump({"seed_everything": 3, "data": {"split_seed": 5}}))
        run_dir = tmp_path / f"trial-{number}"
        run_dir.mkdir()
        if number != 1:  # trial 1's fit left no fit.json (e.g. written before the file existed)
            write_fit_summary(run_dir, optimiser_steps=100 + number, epochs=1, interrupted=False)
        attrs = {"config": str(config), RUN_DIR: str(run_dir)}
        if number == 2:  # a recipe enqueued (hdril sweep run --enqueue), not sampled
            attrs[ENQUEUED_FROM] = "wide/tuned/multi.yaml"
        trial = optuna.trial.create_trial(
            params={"model.init_args.encoder_lr": lr},
            distributions={
                "model.init_args.encoder_lr": optuna.distributions.FloatDistribution(1e-4, 1e-2)
            },
            value=value,
            user_attrs=attrs,
        )
        study.add_trial(trial)
    for name, error in (("average", 2.0), ("ridge", 0.5)):
        fit = run / "runs" / "toy" / name / "seed0"
        fit.mkdir(parents=True)
        (fit / "metrics.csv").write_text(f"epoch,step,val/err_cm/all\n0,0,{error}\n")
        (fit / "config.yaml").write_text(
            yaml.safe_dump({"data": {"split_seed": 5, "val_fraction": 0.1}})
        )
    _run(monkeypatch, str(run), "--baselines", "average", "ridge")
    out = capsys.readouterr().out
    assert "| average | 2.000 | 5 / 0.1 |" in out and "| ridge | 0.500 | 5 / 0.1 |" in out
    assert "## toy-recipe-multi (sampler seed 7, score best)" in out
    assert f"| 0 | {trial_seed(7, 0)} | 3 / 5 | 100 | 2.5 | 0.001 |" in out
    assert f"| 1 **(best)** | {trial_seed(7, 1)} | 3 / 5 | — | 1.25 | 0.0003 |" in out
    assert "| 2 | enqueued: `wide/tuned/multi.yaml` | 3 / 5 | 102 | 3 | 0.002 |" in out


def test_a_missing_storage_or_baseline_is_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(SystemExit, match=r"optuna\.db: no such study storage"):
        _run(monkeypatch, str(tmp_path))
    (tmp_path / "tuning").mkdir()
    optuna.create_study(study_name="s", storage=f"sqlite:///{tmp_path / 'tuning' / 'optuna.db'}")
    with pytest.raises(SystemExit, match="no fit of baseline 'nearest'"):
        _run(monkeypatch, str(tmp_path), "--baselines", "nearest")


def test_another_storage_and_rescoring_from_the_reported_validations(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """--storage reads a study outside RUN_DIR/tuning; --rescore recomputes each trial's value
    from the values it reported at each validation and marks the trial each score picks."""
    run = tmp_path / "run"
    fit = run / "runs" / "toy" / "ridge" / "seed0"
    fit.mkdir(parents=True)
    (fit / "metrics.csv").write_text("epoch,step,val/err_cm/all\n0,0,0.5\n")
    (fit / "config.yaml").write_text(yaml.safe_dump({"data": {"split_seed": 5}}))
    db = tmp_path / "elsewhere.db"
    study = optuna.create_study(study_name="toy-recipe-single", storage=f"sqlite:///{db}")
    lr = optuna.distributions.FloatDistribution(1e-4, 1e-2)
    # trial 0: one lucky validation; trial 1: lower at the end
    for histories in ([4.0, 1.0, 4.0, 4.0], [3.0, 2.0, 1.5, 1.25]):
        study.add_trial(
            optuna.trial.create_trial(
                params={"model.init_args.encoder_lr": 1e-3},
                distributions={"model.init_args.encoder_lr": lr},
                value=min(histories),
                intermediate_values=dict(enumerate(histories)),
            )
        )
    _run(monkeypatch, str(run), "--baselines", "ridge", "--storage", str(db),
         "--rescore", "best", "mean:2", "median:3")  # fmt: skip
    out = capsys.readouterr().out
    assert "## toy-recipe-single (sampler seed None, score best)" in out
    assert "| value | by best | by mean:2 | by median:3 | encoder_lr |" in out
    # best: 1.0 for trial 0 (chosen); mean of the last two 4.0 and 1.375; median of three 4.0, 1.5
    assert "| 0 **(best)** | — | — | — | 1 | 1 (chooses) | 4 | 4 | 0.001 |" in out
    assert "| 1 | — | — | — | 1.25 | 1.25 | 1.375 (chooses) | 1.5 (chooses) | 0.001 |" in out
    with pytest.raises(SystemExit, match=r"--storage .*nowhere\.db: no such study storage"):
        _run(monkeypatch, str(run), "--storage", str(tmp_path / "nowhere.db"))
    with pytest.raises(SystemExit, match=r"--rescore mean: mean needs a count"):
        _run(monkeypatch, str(run), "--storage", str(db), "--rescore", "mean")
