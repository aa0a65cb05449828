"""Storage URLs, studies, seeding and the shared trial budget, without training anything."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from hdril.errors import HdrilError
from hdril.sweep import study as S
from hdril.sweep.space import parse_space
from hdril.sweep.storage import (
    default_storage,
    describe,
    normalize_url,
    open_storage,
    storage_file,
)

SPACE = {
    "base": "conf/table_lift/gru_gru.yaml",
    "sampler": {"name": "tpe", "seed": 3, "n_startup_trials": 2},
    "params": {
        "model.init_args.hidden_size": {"type": "int", "low": 8, "high": 1024},
        "model.init_args.encoder_lr": {"type": "float", "low": 1e-5, "high": 1e-2, "log": True},
    },
}


def test_storage_urls(tmp_path: Path) -> None:
    assert default_storage("runs") == "sqlite:///runs/sweeps/optuna.db"
    assert normalize_url("a/b.db") == "sqlite:///a/b.db"
    assert normalize_url("a/b.log") == "journal:a/b.log"
    assert normalize_url("postgresql://u:pw@localhost/db").startswith("postgresql+psycopg://")
    assert "pw" not in describe("postgresql+psycopg://u:pw@localhost/db")
    with pytest.raises(HdrilError, match="not a URL"):
        normalize_url("somewhere/optuna")
    # SQLite and journal files (and their folders) are created on first use.
    for text in (str(tmp_path / "new/dir/s.db"), str(tmp_path / "new/j.log")):
        storage = open_storage(text)
        optuna.create_study(storage=storage, study_name="s")
        assert S.study_names(storage) == ["s"]


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("nosuchdb://host/x", "unknown database kind"),
        ("postgresql+psycopg://user:secret@127.0.0.1:1/x", "cannot use this database"),
        ("postgresql+nosuchdriver://user:secret@127.0.0.1/x", "unknown database kind"),
        ("mysql+pymysql://user:secret@127.0.0.1/x", "driver is not installed"),
        ("sqlite:////proc/no/such/dir/x.db", "cannot use this database"),
        ("sqlite://", "in-memory"),
        ("sqlite:///:memory:", "in-memory"),
        ("", "empty"),
        ("  ", "empty"),
    ],
)
def test_bad_storage_is_a_clear_error(url: str, message: str) -> None:
    with pytest.raises(HdrilError, match="--storage") as info:
        open_storage(url)
    assert message in str(info.value)
    assert "secret" not in str(info.value)


def test_study_refuses_a_changed_space(tmp_path: Path) -> None:
    storage = open_storage(str(tmp_path / "s.db"))
    space = parse_space(SPACE, "a.yaml")
    S.open_study(storage, "s", space, base_text="x: 1\n")
    S.open_study(storage, "s", space)  # resuming with the same space is fine
    narrower = {
        **SPACE["params"],
        "model.init_args.hidden_size": {"type": "int", "low": 8, "high": 64},
    }
    with pytest.raises(HdrilError, match=r"different space .*params"):
        S.open_study(storage, "s", parse_space({**SPACE, "params": narrower}, "b.yaml"))
    with pytest.raises(HdrilError, match=r"no study 'other'.*holds s"):
        S.load_existing(storage, "other", "sqlite:///s.db")
    assert S.load_existing(storage, None, "sqlite:///s.db").study_name == "s"


def _sample(storage: object, name: str, numbers: int) -> list[dict[str, object]]:
    space = parse_space(SPACE, "a.yaml")
    study = S.open_study(storage, name, space)
    out = []
    for _ in range(numbers):
        trial = study.ask()
        out.append({p.key: p.suggest(trial) for p in space.params})
        study.tell(trial, 1.0)
    return out


def test_trial_seeds_follow_trial_numbers_not_processes(tmp_path: Path) -> None:
    storage = open_storage(str(tmp_path / "s.db"))
    first = _sample(storage, "a", 3)
    assert first == _sample(storage, "b", 3)  # same seed, same numbers: same trials
    assert len({str(p) for p in first}) == 3  # but a different seed per trial number
    # A resumed study (a new process and sampler) does not replay trial 0's seed for trial 3.
    assert _sample(storage, "a", 1)[0] not in first
    assert S.trial_seed(3, 0) != S.trial_seed(3, 1) != S.trial_seed(4, 1)


def test_which_trials_use_up_the_budget(tmp_path: Path) -> None:
    study = optuna.create_study(storage=open_storage(str(tmp_path / "s.db")))
    states = []
    for attrs, state in [
        ({}, TrialState.COMPLETE),
        ({}, TrialState.PRUNED),
        ({S.FAILURE: "diverged: loss nan"}, TrialState.FAIL),  # its hyperparameters' fault
        ({}, TrialState.FAIL),  # interrupted or killed: redone, not counted
        ({S.SURPLUS: True}, TrialState.FAIL),  # a start past the budget
    ]:
        trial = study.ask()
        for key, value in attrs.items():
            trial.set_user_attr(key, value)
        study.tell(trial, 1.0 if state == TrialState.COMPLETE else None, state=state)
        states.append(state)
    study.ask()  # running
    study.enqueue_trial({})  # waiting
    assert S.counted(study) == 4  # complete, pruned, diverged, running (not yet the waiting one)
    assert S.counted_before(study, 4) == 3
    assert S.counted_before(study, 7) == 5  # a waiting trial holds its place for its number


def test_summary_of_missing_storage_creates_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hdril.cli import main

    assert main(["sweep", "summary", "--storage", str(tmp_path / "none.db")]) == 2
    assert "no study storage" in capsys.readouterr().err
    assert not (tmp_path / "none.db").exists()


@pytest.mark.parametrize("name", ["study.log", "stüdy é.db", "stüdy.log", "plain.db"])
def test_file_storages_are_found_again_under_the_same_name(tmp_path: Path, name: str) -> None:
    """Normalising twice is harmless (it used to add a second ``journal:``), and a non-ASCII
    SQLite path names the same file when read back as a path."""
    text = str(tmp_path / "deep" / name)
    url = normalize_url(text)
    assert normalize_url(url) == url
    storage = open_storage(url)
    optuna.create_study(storage=storage, study_name="s")
    assert storage_file(url) == Path(text) and Path(text).is_file()
    assert S.study_names(open_storage(normalize_url(url))) == ["s"]


def test_an_interrupted_trial_is_logged_without_its_traceback() -> None:
    """Ctrl-C of a sweep: optuna logs each worker's interrupted trial with the traceback of the
    KeyboardInterrupt; the sweep's filter keeps the line and drops the traceback."""
    import io
    import logging

    from hdril.sweep.workers import _NoInterruptTraceback

    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.addFilter(_NoInterruptTraceback())
    logger = logging.getLogger("hdril.test.interrupted")
    logger.addHandler(handler)
    try:
        for error in (KeyboardInterrupt(), ValueError("real")):
            try:
                raise error
            except BaseException:
                logger.warning("Trial 0 failed", exc_info=True)
    finally:
        logger.removeHandler(handler)
    text = stream.getvalue()
    assert "Trial 0 failed (interrupted)" in text
    assert text.count("Traceback") == 1 and "ValueError: real" in text
