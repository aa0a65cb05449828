"""A trial's score: its spellings and formulas, the study it belongs to, and real tiny fits
scored by the median of their last validations."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from hdril.cli import main as hdril_main
from hdril.errors import HdrilError
from hdril.sweep import study as S
from hdril.sweep.score import TrialScore, parse_score
from hdril.sweep.space import load_space, parse_space
from hdril.sweep.storage import open_storage
from hdril.sweep.workers import SweepRequest, prepare, run_sweep

HISTORY = [8.2, 4.85, 3.74, 4.71, 3.29, 1.9, 3.09]  # a real trial's validations, oldest first


def test_spellings_read_back() -> None:
    assert parse_score(None) == parse_score("best") == TrialScore()
    assert parse_score("mean:3") == TrialScore("mean", 3)
    assert parse_score(" median:5 ") == TrialScore("median", 5)
    for spec in ("best", "mean:3", "median:1"):
        assert parse_score(spec).spelling() == spec


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("worst", r"where: the reduction must be one of best, mean, median, got 'worst'"),
        ("mean", r"mean needs a count of validations of at least 1, e\.g\. mean:3; got None"),
        ("median:0", r"at least 1, e\.g\. median:3; got 0"),
        ("median:-2", r"got -2"),
        ("mean:two", r"the count after 'mean:' must be a whole number, got 'two'"),
        ("mean:2.5", r"whole number, got '2\.5'"),
        ("best:3", r"'best' reads every validation; it takes no count"),
        (3, r"where: expected best, mean:K or median:K \(K validations\), got 3"),
        (["mean", 3], r"got \['mean', 3\]"),
    ],
)
def test_bad_spellings_are_named(spec: object, message: str) -> None:
    with pytest.raises(HdrilError, match=message):
        parse_score(spec, "where")


def test_the_formulas() -> None:
    assert TrialScore().of(HISTORY) == 1.9
    assert TrialScore().of(HISTORY, maximize=True) == 8.2
    assert TrialScore("mean", 3).of(HISTORY) == pytest.approx((3.29 + 1.9 + 3.09) / 3)
    assert TrialScore("median", 3).of(HISTORY) == 3.09
    assert TrialScore("median", 4).of(HISTORY) == pytest.approx((3.29 + 3.09) / 2)
    # fewer validations than asked for: all of them, and the count says so
    assert TrialScore("mean", 10).of(HISTORY) == pytest.approx(statistics.fmean(HISTORY))
    assert TrialScore("mean", 10).validations_read(HISTORY) == 7
    assert TrialScore("median", 3).validations_read(HISTORY) == 3
    assert TrialScore().validations_read(HISTORY) == 7
    with pytest.raises(ValueError, match="no validation"):
        TrialScore("mean", 2).of([])


def _space(score: object = None) -> dict[str, object]:
    data: dict[str, object] = {
        "base": "conf/table_lift/gru_gru.yaml",
        "params": {"model.init_args.encoder_lr": {"type": "float", "low": 1e-4, "high": 1e-2}},
    }
    if score is not None:
        data["score"] = score
    return data


def test_a_space_file_names_its_score_and_a_study_keeps_it(tmp_path: Path) -> None:
    default = parse_space(_space(), "s.yaml")
    assert default.score == TrialScore()
    # The default leaves the stored definition as it was before scores existed, so those
    # studies resume unchanged; any other score is part of what makes the study.
    assert "score" not in default.definition()
    assert parse_space(_space("best"), "s.yaml").definition() == default.definition()
    median = parse_space(_space("median:3"), "s.yaml")
    assert median.definition()["score"] == "median:3"
    bad_count = r"s\.yaml: score: the count after 'mean:' must be a whole number, got 'x'"
    with pytest.raises(HdrilError, match=bad_count):
        parse_space(_space("mean:x"), "s.yaml")

    storage = f"sqlite:///{tmp_path / 's.db'}"
    S.open_study(storage, "st", default)
    S.open_study(storage, "st", parse_space(_space("best"), "s.yaml"))  # the same study
    with pytest.raises(HdrilError, match=r"'st' scores its trials by best, not median:3"):
        S.open_study(storage, "st", median)
    S.open_study(storage, "sm", median)
    with pytest.raises(HdrilError, match=r"'sm' scores its trials by median:3, not best"):
        S.open_study(storage, "sm", default)
    with pytest.raises(HdrilError, match=r"'sm' scores its trials by median:3, not mean:3"):
        S.open_study(storage, "sm", replace(median, score=TrialScore("mean", 3)))


def test_real_trials_are_scored_by_the_median_of_their_last_validations(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    space = write_space(score="median:2", trial_args={"trainer.max_epochs": 3})
    assert load_space(space).score == TrialScore("median", 2)
    db = tmp_path / "s.db"
    request = SweepRequest(str(space), trials=2, storage=str(db), study="m",
                           run_root=str(tmp_path / "runs"))  # fmt: skip
    run_sweep(request)
    study = optuna.load_study(study_name="m", storage=open_storage(str(db), heartbeat=False))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    for trial in study.trials:
        history = [trial.intermediate_values[k] for k in sorted(trial.intermediate_values)]
        assert len(history) == 3
        # what metrics.csv logged is what was scored: the median of the last two validations
        rows = csv.DictReader((Path(trial.user_attrs[S.RUN_DIR]) / "metrics.csv").open())
        logged = [float(r["val/err_cm/all"]) for r in rows if r.get("val/err_cm/all")]
        assert logged == pytest.approx(history)
        assert trial.value == pytest.approx((logged[1] + logged[2]) / 2)
        assert trial.user_attrs[S.SCORE] == "median:2"
        assert trial.user_attrs[S.SCORE_READ] == 2
    # --score replaces the file's score, and a study made with one refuses another
    with pytest.raises(HdrilError, match=r"'m' scores its trials by median:2, not best"):
        prepare(replace(request, trials=3, score="best"))
    with pytest.raises(HdrilError, match=r"--score: .*got 'middle'"):
        prepare(replace(request, score="middle"))


def test_sweep_run_score_option(
    write_space: Callable[..., Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    space = write_space(trial_args={"trainer.max_epochs": 2})
    db = tmp_path / "s.db"
    common = ["sweep", "run", str(space), "--storage", str(db), "--run-root", str(tmp_path)]
    assert hdril_main([*common, "--trials", "1", "--study", "a", "--score", "mean:2"]) == 0
    assert "val/err_cm/all (score mean:2)" in capsys.readouterr().out  # the summary says so
    study = optuna.load_study(study_name="a", storage=f"sqlite:///{db}")
    (trial,) = study.trials
    history = [trial.intermediate_values[k] for k in sorted(trial.intermediate_values)]
    assert trial.value == pytest.approx(statistics.fmean(history))
    assert study.user_attrs[S.SPACE_ATTR]["score"] == "mean:2"
    out = tmp_path / "recipe.yaml"
    best = ["sweep", "best", "--storage", str(db), "--study", "a", "--params-only"]
    assert hdril_main([*best, "--out", str(out)]) == 0
    assert f"val/err_cm/all = {trial.value:.6g} (score mean:2)." in out.read_text()
    # the file says best: without --score, the same study is refused, not silently mixed
    assert hdril_main([*common, "--trials", "2", "--study", "a"]) == 2
    assert "scores its trials by mean:2, not best" in capsys.readouterr().err
    assert len(optuna.load_study(study_name="a", storage=f"sqlite:///{db}").trials) == 1
    assert hdril_main([*common, "--trials", "1", "--study", "b", "--score", "mean"]) == 2
    assert "--score: mean needs a count" in capsys.readouterr().err
    assert yaml.safe_load(space.read_text()).get("score") is None  # the file is untouched
