"""Studies of real (tiny) fits: pruning, divergence, resume, two workers, export, errors."""

from __future__ import annotations

import csv
import signal
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from hdril.cli import main as hdril_main
from hdril.errors import HdrilError
from hdril.sweep import storage as storage_module
from hdril.sweep import study as S
from hdril.sweep.results import export_best, summarize
from hdril.sweep.storage import open_storage
from hdril.sweep.workers import SweepRequest, prepare, run_sweep
from hdril.training import main as fit_main
from tests.sweep.conftest import ROOT, TINY_TRIAL

TOY = "tests.sweep.toy.Scored"


def _study(storage: str, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=open_storage(storage, heartbeat=False))


def _toy_space(write_space: Callable[..., Path], knob: str, choices: list[object]) -> Path:
    path = write_space(
        params={f"model.init_args.{knob}": {"type": "categorical", "choices": choices}},
        metric="val/score",
        trial_args={"model.class_path": TOY},
    )
    # The toy model is a GruGru subclass: same config, another class_path.
    config = yaml.safe_load(path.read_text())
    config["trial_args"].pop("model.class_path")
    base = yaml.safe_load((ROOT / "conf/table_lift/gru_gru.yaml").read_text())
    base["model"]["class_path"] = TOY
    base_path = path.with_name("toy_base.yaml")
    base_path.write_text(yaml.safe_dump(base))
    config["base"] = str(base_path)
    path.write_text(yaml.safe_dump(config))
    return path


def test_three_trial_study_prunes_through_the_lightning_callback(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    space = _toy_space(write_space, "penalty", [0.0, 100.0])
    request = SweepRequest(str(space), trials=3, storage=str(tmp_path / "s.db"), study="p",
                           run_root=str(tmp_path / "runs"))  # fmt: skip
    _, name, _ = prepare(request)
    study = _study(str(tmp_path / "s.db"), name)
    for penalty in (0.0, 0.0, 100.0):  # the third trial's score is 100 worse at every epoch
        study.enqueue_trial({"model.init_args.penalty": penalty})
    run_sweep(request)
    trials = _study(str(tmp_path / "s.db"), name).trials
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2 + [TrialState.PRUNED]
    assert [sorted(t.intermediate_values) for t in trials] == [[0, 1], [0, 1], [0]]
    for trial in trials:  # every trial, pruned or not, is a real run with its own directory
        run = Path(trial.user_attrs[S.RUN_DIR])
        assert run == tmp_path / f"runs/sweeps/p/table_lift/gru_gru/trial-{trial.number:04d}"
        assert (run / "config.yaml").is_file() and (run / "metrics.csv").is_file()
        assert trial.user_attrs[S.VARIANT] == "gru_gru" and trial.user_attrs[S.TASK] == "table_lift"
    # The objective is the best validation score over the epochs, as logged in metrics.csv.
    rows = list(csv.DictReader((Path(trials[0].user_attrs[S.RUN_DIR]) / "metrics.csv").open()))
    scores = [float(r["val/score"]) for r in rows if r.get("val/score")]
    assert trials[0].value == pytest.approx(min(scores))
    summary = summarize(_study(str(tmp_path / "s.db"), name))
    assert summary.counts["complete"] == 2 and summary.counts["pruned"] == 1


def test_nan_trial_fails_cleanly_and_the_study_goes_on(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    space = _toy_space(write_space, "nan_loss", [True, False])
    request = SweepRequest(str(space), trials=2, storage=str(tmp_path / "s.db"), study="n",
                           run_root=str(tmp_path / "runs"))  # fmt: skip
    prepare(request)
    study = _study(str(tmp_path / "s.db"), "n")
    study.enqueue_trial({"model.init_args.nan_loss": True})
    study.enqueue_trial({"model.init_args.nan_loss": False})
    outcome = run_sweep(request)
    trials = _study(str(tmp_path / "s.db"), "n").trials
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.COMPLETE]
    assert trials[0].user_attrs[S.FAILURE].startswith("diverged: training loss nan")
    assert outcome.counted_after == 2  # the diverged trial used up its place in the budget
    assert summarize(_study(str(tmp_path / "s.db"), "n")).counts["failed"] == 1


def test_interrupted_trial_is_not_counted_and_is_redone(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    space = _toy_space(write_space, "interrupt", [True, False])
    request = SweepRequest(str(space), trials=1, storage=str(tmp_path / "s.db"), study="i",
                           run_root=str(tmp_path / "runs"))  # fmt: skip
    prepare(request)
    _study(str(tmp_path / "s.db"), "i").enqueue_trial({"model.init_args.interrupt": True})
    try:
        with pytest.raises(KeyboardInterrupt):  # Lightning turns it into SystemExit(1)
            run_sweep(request)
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # Lightning ignores it after
    trial = _study(str(tmp_path / "s.db"), "i").trials[0]
    assert trial.state == TrialState.FAIL and not S.counts(trial)
    _study(str(tmp_path / "s.db"), "i").enqueue_trial({"model.init_args.interrupt": False})
    assert run_sweep(request).counted_after == 1  # the same command resumes: trial 1 runs
    assert [t.state for t in _study(str(tmp_path / "s.db"), "i").trials][1] == TrialState.COMPLETE


def test_resume_continues_numbering_and_best_config_trains(
    write_space: Callable[..., Path],
    tmp_path: Path,
    table_lift_train: Path,
    table_lift_test: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    space = write_space()
    db = str(tmp_path / "s.db")
    request = SweepRequest(str(space), trials=2, storage=db, study="r", run_root=str(tmp_path))
    assert run_sweep(request).counted_after == 2
    # A worker killed mid-trial leaves it RUNNING; its heartbeat stops, and once that is older
    # than the grace period the next worker fails it and runs its place again.
    monkeypatch.setattr(storage_module, "HEARTBEAT_INTERVAL_S", 1)
    monkeypatch.setattr(storage_module, "GRACE_PERIOD_S", 1)
    ghost_storage = open_storage(db)
    ghost = optuna.load_study(study_name="r", storage=ghost_storage).ask()
    ghost_storage.record_heartbeat(ghost._trial_id)
    time.sleep(2.5)
    outcome = run_sweep(replace(request, trials=3))  # the same command, with one more trial
    assert (outcome.counted_before, outcome.counted_after) == (2, 3)
    again = run_sweep(replace(request, trials=3))
    assert again.exit_codes == () and again.counted_after == 3  # nothing left to do
    study = _study(db, "r")
    assert [t.number for t in study.trials] == [0, 1, 2, 3]
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2 + [
        TrialState.FAIL,  # the ghost
        TrialState.COMPLETE,
    ]
    runs = sorted(p.name for p in (tmp_path / "sweeps/r/table_lift/gru_gru").iterdir())
    assert runs == ["trial-0000", "trial-0001", "trial-0003"]

    out = tmp_path / "conf/best.yaml"
    assert hdril_main(["sweep", "best", "--storage", db, "--study", "r", "--out", str(out)]) == 0
    best = yaml.safe_load(out.read_text())
    init = best["model"]["init_args"]
    for key, value in study.best_params.items():
        assert init[key.rsplit(".", 1)[1]] == value
    assert best["trainer"]["max_epochs"] == 200  # the base's, not the search-only 2 epochs
    assert "Best trial of study r" in out.read_text()
    with pytest.raises(HdrilError, match="exists"):
        export_best(study, out)  # never replaced without --overwrite
    fit = [
        "fit", "-c", str(out),
        *[a for k, v in TINY_TRIAL.items() for a in (f"--{k}", str(v).lower())],
        "--data.train_path", str(table_lift_train), "--data.test_path", str(table_lift_test),
        "--trainer.enable_progress_bar", "false", "--run_root", str(tmp_path / "retrain"),
    ]  # fmt: skip
    assert fit_main(fit) == 0
    assert list((tmp_path / "retrain/table_lift/gru_gru").glob("*/metrics.csv"))


def test_two_workers_share_one_study(write_space: Callable[..., Path], tmp_path: Path) -> None:
    """``hdril sweep SPACE --workers 2``: 4 trials, both processes ran some, none lost."""
    space = write_space()
    db = str(tmp_path / "s.db")
    argv = ["sweep", str(space), "--trials", "4", "--workers", "2", "--storage", db,
            "--study", "w", "--run-root", str(tmp_path)]  # fmt: skip
    assert hdril_main(argv) == 0
    everything = _study(db, "w").trials
    trials = [t for t in everything if S.counts(t)]
    assert len(trials) == 4  # exactly the budget: no trial lost, none too many
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
    # Two workers racing for the last place can start one surplus trial, failed at once.
    assert all(t.user_attrs.get(S.SURPLUS) for t in everything if not S.counts(t))
    assert len({t.user_attrs[S.WORKER] for t in trials}) == 2
    assert all((Path(t.user_attrs[S.RUN_DIR]) / "config.yaml").is_file() for t in trials)


def test_errors_that_would_repeat_every_trial_stop_the_sweep(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    # A name of the logged kind (a misspelt one is refused before any trial, see test_space)
    # that this model does not log: only the first trial can tell.
    space = write_space(metric="val/err_cm/nope")
    request = SweepRequest(str(space), trials=2, storage=str(tmp_path / "s.db"), study="e",
                           run_root=str(tmp_path))  # fmt: skip
    with pytest.raises(HdrilError, match="'val/err_cm/nope' was not logged"):
        run_sweep(request)
    # An earlier study's runs under the same name are never overwritten.
    (tmp_path / "sweeps/fresh/x").mkdir(parents=True)
    with pytest.raises(HdrilError, match="earlier study named 'fresh'"):
        prepare(replace(request, study="fresh", space=str(write_space(name="ok"))))
    code = hdril_main(["sweep", str(space), "--trials", "1", "--storage", "nosuchdb://x"])
    assert code == 2
