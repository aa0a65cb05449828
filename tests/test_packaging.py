"""The wheel carries what a user outside the checkout needs; the shipped configs are found."""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from hdril import resources
from hdril.errors import HdrilError

ROOT = Path(__file__).resolve().parents[1]


def build_wheel(tmp: Path) -> Path:
    """A wheel built from a copy of the tracked and new (not ignored) files of the checkout."""
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    source = tmp / "source"
    for name in files:
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp / "wheel"), str(source)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    (wheel,) = (tmp / "wheel").glob("hdril-*.whl")
    return wheel


def test_the_wheel_ships_configs_spaces_and_license(tmp_path: Path) -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout")
    wheel = zipfile.ZipFile(build_wheel(tmp_path))
    names = set(wheel.namelist())
    for config in ROOT.glob("conf/**/*.yaml"):
        assert f"hdril/_shipped/{config.relative_to(ROOT)}" in names, config
    for space in ROOT.glob("sweeps/**/*.yaml"):
        assert f"hdril/_shipped/{space.relative_to(ROOT)}" in names, space
    assert any(n.endswith(".dist-info/licenses/LICENSE") or n.endswith("/LICENSE") for n in names)
    metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = wheel.read(metadata).decode()
    for extra in ("wandb", "postgres", "dashboard", "tensorboard", "all"):
        assert f"Provides-Extra: {extra}" in text
    assert "Requires-Dist: wandb" in text and 'extra == "wandb"' in text


def test_conf_dir_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(resources.CONF_ENV, raising=False)
    assert resources.conf_dir() == ROOT / "conf"  # the checkout, from anywhere
    (tmp_path / "conf").mkdir()
    assert resources.conf_dir() == Path("conf")  # a user's own copy where hdril runs
    mine = tmp_path / "mine"
    mine.mkdir()
    assert resources.conf_dir(mine) == mine
    monkeypatch.setenv(resources.CONF_ENV, str(mine))
    assert resources.conf_dir() == mine
    with pytest.raises(HdrilError, match=r"--conf-dir .*no such directory"):
        resources.conf_dir(tmp_path / "none")


def test_spaces_name_configs_that_resolve_outside_the_checkout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hdril.sweep.space import load_space

    monkeypatch.chdir(tmp_path)
    space = load_space("sweeps/table_lift/multi.yaml")
    assert Path(space.base) == ROOT / "conf/table_lift/resint_multi.yaml"


@pytest.mark.slow
def test_reproduce_runs_from_an_installed_wheel_outside_the_checkout(tmp_path: Path) -> None:
    """pip install into a fresh venv (dependencies borrowed from this environment through a
    .pth file, hdril itself only from the wheel), then ``hdril reproduce`` in an empty folder."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout")
    wheel = build_wheel(tmp_path)
    venv = tmp_path / "venv"
    base_python = Path(sys.base_prefix) / "bin" / "python3"
    subprocess.run([str(base_python), "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    (Path(purelib) / "borrowed-dependencies.pth").write_text(
        "\n".join(site.getsitepackages()) + "\n"
    )
    subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
        check=True,
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env |= {"WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    where = subprocess.run(
        [str(python), "-c", "import hdril, hdril.resources as r; print(hdril.__file__);"
         "print(r.conf_dir())"],
        cwd=work, env=env, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert where[0].startswith(str(venv)) and "_shipped" in where[1]
    result = subprocess.run(
        [str(venv / "bin" / "hdril"), "reproduce", "--task", "table_lift", "--scale", "small",
         "--variants", "resint_multi", "--samples", "1", "--gifs", "0", "--quiet",
         "--fit-arg=--trainer.max_epochs=2"],
        cwd=work, env=env, capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    out = work / "runs/reproduce/table_lift-small"
    summary = json.loads((out / "comparison.json").read_text())
    labels = [
        json.loads((work / p / "evaluation.json").read_text())["label"]  # relative to work
        for p in summary["evaluations"]
    ]
    assert labels == ["expert", "HDR-IL", "ResInt Multi", "Average", "Nearest", "Ridge"]
    assert "| HDR-IL |" in (out / "comparison.md").read_text()
