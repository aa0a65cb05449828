"""Dataset summaries and plots on data whose demos run different primitive orders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdril.cli import main
from hdril.data.reader import DemoDataset
from hdril.report.dataset import describe, overlay_figure, primitive_statistics
from hdril.report.plots import demo_figure


def test_summary_names_both_orders(turn_demos: Path) -> None:
    rows = dict(describe(DemoDataset(turn_demos).meta))
    assert rows["primitive orders"] == (
        "grasp > move > lift > extend > place > retract; "
        "grasp > turn > move > lift > extend > place > retract"
    )


def test_statistics_follow_each_demo_s_own_order(turn_demos: Path) -> None:
    dataset = DemoDataset(turn_demos)
    arrays = dataset.load()
    stats = {s.name: s for s in primitive_statistics(dataset.meta, arrays)}
    assert list(stats) == list(dataset.meta.primitive_names)
    # the turn is in place: the table's centre barely moves, while move drags it
    assert stats["turn"].displacement_mean_cm["table"] < 3.0
    assert stats["move"].displacement_mean_cm["table"] > 3.0
    turned = np.flatnonzero(arrays.sequence == 1)
    k = int(turned[0])
    start, end = 9, 21  # the tick before the turn, and its last tick
    table = slice(14, 17)
    assert np.linalg.norm(arrays.states[k, end, table] - arrays.states[k, start, table]) < 0.03


def test_figures_mark_the_order_the_demo_ran(turn_demos: Path) -> None:
    dataset = DemoDataset(turn_demos)
    arrays = dataset.load()
    k = int(np.flatnonzero(arrays.sequence == 1)[0])
    fig = demo_figure(dataset.meta, arrays.states[k, :82], primitive=arrays.primitive[k])
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert labels[:3] == ["grasp", "turn", "move"]
    straight = int(np.flatnonzero(arrays.sequence == 0)[0])
    end = dataset.meta.sequence_ticks(0)
    fig = demo_figure(
        dataset.meta, arrays.states[straight, :end], primitive=arrays.primitive[straight, :end]
    )
    assert [t.get_text() for t in fig.axes[0].texts][:2] == ["grasp", "move"]
    overlay = overlay_figure(dataset.meta, arrays, ["table.x"])
    common = int(np.bincount(arrays.sequence).argmax())
    boundaries = len(dataset.meta.primitive_sequences[common]) - 1  # of the commoner order
    assert len(overlay.axes[0].lines) == len(arrays) + boundaries


def test_info_counts_demos_per_order(
    turn_demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["dataset", "info", str(turn_demos)]) == 0
    out = capsys.readouterr().out
    counts = np.bincount(DemoDataset(turn_demos).load(("sequence",)).sequence, minlength=2)
    assert "primitive orders" in out
    assert f"({counts[0]} demos)" in out and f"({counts[1]} demos)" in out
    png = tmp_path / "turned.png"
    assert main(["plot", "--dataset", str(turn_demos), "--demo", "0", "--out", str(png)]) == 0
    assert png.stat().st_size > 0
