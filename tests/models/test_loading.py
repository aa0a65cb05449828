"""The class a checkpoint names is checked before it is imported: hdril's own, or allowed."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from hdril.cli import main
from hdril.errors import HdrilError
from hdril.models import loading
from hdril.models.loading import allow_classes, checkpoint_class, is_allowed

TRAP = """
IMPORTED = True  # harmless, but being imported at all is the failure
import lightning as L
class Model(L.LightningModule):
    pass
"""


@pytest.fixture
def trap_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """An importable module outside hdril; a test fails if anything imports it."""
    name = "hdril_test_trap_module"
    (tmp_path / f"{name}.py").write_text(TRAP)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.setattr(loading, "_allowed", set())
    monkeypatch.delenv(loading.ALLOW_ENV, raising=False)
    return name


def crafted(tmp_path: Path, class_path: str | None, config_class: str | None = None) -> Path:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    ckpt = run / "checkpoints" / "best.ckpt"
    payload: dict = {"state_dict": {}, "hyper_parameters": {}}
    if class_path is not None:
        payload["hdril_class"] = class_path
    torch.save(payload, ckpt)
    if config_class is not None:
        (run / "config.yaml").write_text(f"model:\n  class_path: {config_class}\n")
    return ckpt


@pytest.mark.parametrize("where", ["checkpoint", "config"])
def test_a_foreign_class_is_refused_before_import(tmp_path: Path, trap_module: str, where):
    name = f"{trap_module}.Model"
    ckpt = crafted(tmp_path, name if where == "checkpoint" else None, name)
    with pytest.raises(HdrilError, match="not one of hdril's; refusing to import"):
        checkpoint_class(ckpt)
    assert trap_module not in sys.modules


def test_evaluate_refuses_it_in_one_line(
    tmp_path: Path, trap_module: str, capsys, table_lift_test: Path
) -> None:
    ckpt = crafted(tmp_path, f"{trap_module}.Model")
    code = main(
        [
            "evaluate",
            "--ckpt",
            str(ckpt),
            "--test",
            str(table_lift_test),
            "--out",
            str(tmp_path / "ev"),
            "--max-starts",
            "1",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "refusing to import" in err and "Traceback" not in err
    assert trap_module not in sys.modules


def test_explicitly_allowed_classes_load(
    tmp_path: Path, trap_module: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    ckpt = crafted(tmp_path, f"{trap_module}.Model")
    allow_classes([f"{trap_module}.*"])
    assert checkpoint_class(ckpt).__name__ == "Model"
    assert trap_module in sys.modules
    monkeypatch.setattr(loading, "_allowed", set())
    assert not is_allowed(f"{trap_module}.Model")
    monkeypatch.setenv(loading.ALLOW_ENV, f"other.Thing, {trap_module}.Model")
    assert is_allowed(f"{trap_module}.Model") and not is_allowed(f"{trap_module}.Other")


@pytest.mark.parametrize(
    "name",
    ["os.system", "builtins.eval", "subprocess.Popen", "hdril", "hdril.models..x", "a b.c", ""],
)
def test_names_outside_hdril_or_malformed_are_not_allowed(name: str) -> None:
    assert not is_allowed(name)


def test_hdril_classes_are_allowed() -> None:
    assert is_allowed("hdril.models.variants.resint.ResIntMulti")


@pytest.mark.parametrize("pattern", ["", "not a class", "*", "a.b.*.c"])
def test_bad_allow_patterns_are_named(pattern: str) -> None:
    with pytest.raises(HdrilError, match="--allow-class"):
        allow_classes([pattern])


def test_truncated_and_foreign_checkpoints_are_one_line(tmp_path: Path) -> None:
    good = crafted(tmp_path, "hdril.models.planner.Planner")
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(good.read_bytes()[:40])
    with pytest.raises(HdrilError, match="not a readable checkpoint"):
        checkpoint_class(cut)
    other = tmp_path / "other.ckpt"
    torch.save([1, 2, 3], other)
    with pytest.raises(HdrilError, match="not a Lightning checkpoint"):
        checkpoint_class(other)


def test_report_on_an_untrusted_folder_skips_the_checkpoint(tmp_path: Path, trap_module: str):
    from hdril.eval.results import load_runs
    from hdril.report.dashboard import ReportOptions, write_report
    from tests.report.fabricate import fabricate_eval_dir

    ckpt = crafted(tmp_path, f"{trap_module}.Model")
    runs = tmp_path / "runs"
    fabricate_eval_dir(runs, "a", label="A", variant="int", gifs=0, checkpoint=str(ckpt))
    report = write_report(load_runs([runs]), tmp_path / "out", ReportOptions())
    assert any("refusing to import" in note for note in report.notes), report.notes
    assert trap_module not in sys.modules
    assert (tmp_path / "out/index.html").is_file()
