"""The ``hdril`` command end to end on tiny data: generate, info, render, plot, replay."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from hdril.cli import main
from hdril.data.replay import render_demo
from hdril.sim.render import Camera


def hdril(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hdril.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_generate_reports_and_info_summarises(tmp_path: Path) -> None:
    out = tmp_path / "d.h5"
    result = hdril(
        "generate",
        "--task",
        "table_lift",
        "--split",
        "test",
        "--demos",
        "2",
        "--workers",
        "1",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    assert "wrote 2 demos" in result.stdout and "expert success" in result.stdout
    again = hdril(
        "generate", "--task", "table_lift", "--split", "test", "--demos", "2", "--out", str(out)
    )
    assert "already complete" in again.stdout
    info = hdril("dataset", "info", str(out))
    assert info.returncode == 0
    for fragment in ("table_lift / test", "2 of 2", "70 x 21", "grasp:10", "start_dy"):
        assert fragment in info.stdout, info.stdout
    assert "argv[0]" not in info.stdout + result.stdout, "PyBullet banner leaked"


def test_render_writes_a_gif_with_one_frame_per_tick(tmp_path: Path, table_lift_test) -> None:
    out = render_demo(table_lift_test, 1, tmp_path / "demo.gif", camera=Camera(width=64, height=48))
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (70, 48, 64)
    assert frames[0].std() > 5 and np.abs(frames[0].astype(int) - frames[40]).mean() > 0.5


def test_plot_and_replay_commands(tmp_path: Path, table_lift_test: Path, capsys) -> None:
    png = tmp_path / "plot.png"
    assert main(["plot", "--dataset", str(table_lift_test), "--demo", "0", "--out", str(png)]) == 0
    image = iio.imread(png)
    assert image.ndim == 3 and image.shape[0] > 400
    assert main(["dataset", "replay", str(table_lift_test), "--demo", "2"]) == 0
    assert "identical" in capsys.readouterr().out
    assert (
        main(
            [
                "render",
                "--dataset",
                str(table_lift_test),
                "--demo",
                "9",
                "--out",
                str(tmp_path / "x.gif"),
            ]
        )
        == 2
    )
    assert "no demo 9" in capsys.readouterr().err
