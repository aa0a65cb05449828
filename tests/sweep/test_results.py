"""Summary table, export of a stored study, and what the dashboard sees (no training)."""

from __future__ import annotations

import json
import wsgiref.util
from pathlib import Path
from typing import Any

import optuna
import pytest
import yaml
from rich.console import Console

from hdril.errors import HdrilError
from hdril.sweep import study as S
from hdril.sweep.results import best_config, export_best, render_summary, summarize
from hdril.sweep.space import parse_space
from hdril.sweep.storage import open_storage

ROOT = Path(__file__).resolve().parents[2]
SPACE = {
    "base": "conf/table_lift/gru_gru.yaml",
    "sampler": {"name": "random", "seed": 0},
    "params": {
        "model.init_args.hidden_size": {"type": "int", "low": 8, "high": 64},
        "model.init_args.encoder_lr": {"type": "float", "low": 1e-5, "high": 1e-2, "log": True},
        "model.init_args.gat_layers": {"type": "categorical", "choices": [1, 2]},
    },
}


def _study(tmp_path: Path, run_root: str = "runs/sweeps/s") -> optuna.Study:
    """A stored study with complete, pruned and failed trials, as hdril sweep leaves it."""
    space = parse_space(SPACE, "space.yaml")
    base = (ROOT / "conf/table_lift/gru_gru.yaml").read_text()
    study = S.open_study(open_storage(str(tmp_path / "s.db")), "s", space, base_text=base)
    for n in range(6):
        trial = study.ask()
        values = {p.key: p.suggest(trial) for p in space.params}
        trial.set_user_attr(S.RUN_DIR, f"{run_root}/table_lift/gru_gru/trial-{n:04d}")
        trial.set_user_attr(S.VARIANT, "gru_gru")
        if n == 4:
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        elif n == 5:
            trial.set_user_attr(S.FAILURE, "diverged: training loss nan at step 3")
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
        else:
            study.tell(trial, values["model.init_args.hidden_size"] / 10)
    return study


def test_summary_counts_best_and_importances(tmp_path: Path) -> None:
    summary = summarize(_study(tmp_path))
    assert summary.counts == {
        "complete": 4, "pruned": 1, "failed": 1, "running": 0, "waiting": 0, "not counted": 0,
    }  # fmt: skip
    assert (
        summary.best_run_dir == f"runs/sweeps/s/table_lift/gru_gru/trial-{summary.best_number:04d}"
    )
    assert summary.importances is not None and set(summary.importances) == set(SPACE["params"])
    console = Console(record=True, width=120)
    console.print(render_summary(summary))
    text = console.export_text()
    assert "4 complete, 1 pruned, 1 failed" in text and "model.init_args.hidden_size" in text


def test_export_writes_base_with_best_values(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the base config's text is stored with the study: no repo needed
    study = _study(tmp_path)
    config, _ = best_config(study, study.best_trial)
    assert (
        config["model"]["init_args"]["hidden_size"]
        == study.best_params["model.init_args.hidden_size"]
    )
    assert config["data"]["windows"] == "demo"  # the rest of the base is kept
    out = export_best(study, tmp_path / "best.yaml")
    assert yaml.safe_load(out.read_text()) == config
    assert not list(tmp_path.glob(".best.yaml*"))  # no scratch file left behind
    with pytest.raises(HdrilError, match="no complete trial 4"):
        export_best(study, tmp_path / "other.yaml", number=4)


def test_params_only_export_is_an_overlay_of_the_searched_values(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)  # the overlay is checked on top of the study's base config
    study = _study(tmp_path)
    out = export_best(study, tmp_path / "recipe.yaml", params_only=True)
    text = out.read_text()
    assert yaml.safe_load(text) == {
        "model": {"init_args": {k.rsplit(".", 1)[1]: v for k, v in study.best_params.items()}}
    }
    assert "hdril fit -c conf/table_lift/gru_gru.yaml -c" in text  # how to use it, in its header
    with pytest.raises(HdrilError, match="exists"):
        export_best(study, out, params_only=True)


def test_export_names_a_run_directory_under_the_working_directory_relatively(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Sweeps store absolute run directories; a committed overlay must not name this machine's."""
    monkeypatch.chdir(tmp_path)
    for sub, root, shown in [
        ("inside", str(tmp_path / "runs"), "runs"),
        ("outside", "/elsewhere/runs", "/elsewhere/runs"),  # not under it: kept as it is
    ]:
        (tmp_path / sub).mkdir()
        study = _study(tmp_path / sub, run_root=root)
        text = export_best(study, tmp_path / sub / "best.yaml").read_text()
        run = f"{shown}/table_lift/gru_gru/trial-{study.best_trial.number:04d}"
        assert f"# Trial run: {run}\n" in text


def _get(app: Any, path: str) -> Any:
    environ: dict[str, Any] = {"PATH_INFO": path, "REQUEST_METHOD": "GET"}
    wsgiref.util.setup_testing_defaults(environ)
    status: list[str] = []
    body = b"".join(app(environ, lambda s, h, *a: status.append(s)))
    assert status[0].startswith("200"), status
    return json.loads(body)


def test_dashboard_shows_run_directory_and_variant(tmp_path: Path) -> None:
    """optuna-dashboard (a dependency) serves the study with the trials' hdril attrs."""
    from optuna_dashboard import wsgi

    study = _study(tmp_path)
    app = wsgi(open_storage(str(tmp_path / "s.db"), heartbeat=False))
    studies = _get(app, "/api/studies")["study_summaries"]
    assert [s["study_name"] for s in studies] == ["s"]
    detail = _get(app, f"/api/studies/{study._study_id}")
    attrs = {a["key"]: a["value"] for a in detail["trials"][0]["user_attrs"]}
    assert attrs[S.RUN_DIR].endswith("trial-0000") and attrs[S.VARIANT] == "gru_gru"
