"""wandb export, offline: one run per evaluation and one comparison run, media on disk."""

from __future__ import annotations

from pathlib import Path

import pytest

from hdril.eval.results import load_runs
from hdril.report.wandb_log import log_to_wandb
from tests.report.conftest import BuiltReport


def test_offline_runs_hold_tables_and_videos(
    model_report: BuiltReport, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb_dir"))
    runs = load_runs([model_report.study])
    folders = log_to_wandb(runs, tmp_path / "out", model_report.report, max_videos=1)
    assert len(folders) == 4  # three evaluations and one comparison
    assert all(f.is_relative_to(tmp_path / "wandb_dir") for f in folders)
    assert all(f.name.startswith("offline-run-") for f in folders)
    by_kind: dict[str, Path] = {}
    for folder in folders:
        (record,) = folder.glob("run-*.wandb")
        data = record.read_bytes()
        assert b"table_lift/study" in data  # the group: task/study
        kind = "comparison" if b"study/comparison" in data else "evaluation"
        by_kind.setdefault(kind, folder)
        if b"study/HDR-IL" in data:
            by_kind["hdr"] = folder
            for tag in (b"resint_multi", b"seed0", b"table_lift"):
                assert tag in data
    media = by_kind["hdr"] / "files" / "media"
    tables = {p.name.split("_")[0] for p in (media / "table" / "eval").glob("*.table.json")}
    assert tables == {"errors", "rollouts"}
    assert len(list((media / "videos" / "rollouts").glob("*.gif"))) == 1  # max_videos=1
    assert list((media / "images" / "eval").glob("trajectories_*.png"))
    assert list((media / "images" / "eval").glob("attention_*.png"))
    comparison = by_kind["comparison"] / "files" / "media"
    assert list((comparison / "table" / "comparison").glob("errors_*.table.json"))
    assert list((comparison / "images" / "comparison").glob("error_bars_*.png"))


def test_disabled_wandb_writes_nothing(study: Path, tmp_path: Path) -> None:
    """``WANDB_MODE=disabled`` (the fixtures' and CI's default) is honoured: no run folders."""
    assert log_to_wandb(load_runs([study]), tmp_path / "out") == []
    assert not list((tmp_path / "out").rglob("*.wandb"))
