"""The planner's baseline: the nearest training start's primitive order, fitted and evaluated."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.cli import main as hdril
from hdril.data.datamodule import DemoDataModule
from hdril.data.reader import DemoDataset
from hdril.errors import HdrilError
from hdril.eval.projection import Projector
from hdril.models import baselines as B
from hdril.models.loading import load_checkpoint
from hdril.models.nearest_order import NearestOrder
from hdril.training import main as lightning

ROOT = Path(__file__).resolve().parents[2]


def test_answers_the_nearest_starts_order_at_every_boundary(two_orders: Path) -> None:
    spec = DemoDataModule(two_orders, val_fraction=0.0).spec_dict
    raw = DemoDataset(two_orders).load()
    chooser = NearestOrder(data=spec)
    with pytest.raises(HdrilError, match="not fitted yet"):
        chooser.predict_next(torch.as_tensor(raw.states[:1]), 1)
    chooser.fit_arrays(raw.states, raw.sequence)
    done = 4
    for k in range(len(raw.index)):
        start = torch.as_tensor(raw.states[k : k + 1, :1])  # a training start: its own order
        order = [*((0, 2, 3), (0, 1, 2, 3))[int(raw.sequence[k])], done]
        ends = np.cumsum([0, *[(4, 3, 4, 4)[p] for p in order[:-1]]])
        ends[0] = 1  # the first decision reads the observed start state
        answers = [int(chooser.predict_next(start, int(e)).argmax()) for e in ends]
        assert answers == order
    with pytest.raises(HdrilError, match="orders outside the 2 declared"):
        chooser.fit_arrays(raw.states, raw.sequence + 1)


def test_projection_with_it_runs_the_nearest_order(two_orders: Path) -> None:
    raw = DemoDataset(two_orders).load()
    multi = B.NearestDemoMulti(data=DemoDataModule(two_orders, windows="primitive").spec_dict)
    multi.fit_arrays(raw.states, raw.states[:0], raw.index, raw.sequence, raw.sequence[:0])
    chooser = NearestOrder(data=DemoDataModule(two_orders).spec_dict)
    chooser.fit_arrays(raw.states, raw.sequence)
    projector = Projector(multi, chooser)
    for k in (0, 1):
        out = projector.project(raw.states[k, :1], sequence=0)  # the true order is not read
        assert tuple(out.sequence) == ((0, 2, 3), (0, 1, 2, 3))[int(raw.sequence[k])]
        assert out.decisions == [*out.sequence, 4]
        np.testing.assert_allclose(out.executed, raw.states[k, : out.length], atol=1e-5)


def test_fitted_by_hdril_fit_and_evaluated_with_a_multi_model(
    turn_demos: Path, tmp_path: Path
) -> None:
    runs = tmp_path / "runs"
    checkpoints = {}
    for name in ("nearest_order", "ridge_multi"):
        args = ["fit", "-c", str(ROOT / f"conf/table_lift/{name}.yaml"), "--run_root", str(runs)]
        args += ["--data.train_path", str(turn_demos), "--data.test_path", str(turn_demos)]
        assert lightning([*args, "--data.val_fraction", "0.5"]) == 0
        run = runs / "table_lift_turn" / name / "seed0"
        checkpoints[name] = run / "checkpoints" / "best.ckpt"
    metrics = (runs / "table_lift_turn/nearest_order/seed0/metrics.csv").read_text()
    assert "val/accuracy" in metrics.splitlines()[0]
    loaded = load_checkpoint(checkpoints["nearest_order"])
    assert isinstance(loaded, NearestOrder) and len(loaded.orders) == 3  # the training half
    out = tmp_path / "eval"
    code = hdril(
        [
            "evaluate", "--ckpt", str(checkpoints["ridge_multi"]), "--planner",
            str(checkpoints["nearest_order"]), "--test", str(turn_demos), "--max-starts", "3",
            "--samples", "1", "--out", str(out), "--quiet", "--no-replan",
        ]
    )  # fmt: skip
    assert code == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert result["label"] == "Ridge Multi + nearest order"
    assert result["order_source"] == "nearest_order" and result["uses_planner"]
    assert 0.0 <= result["planner_accuracy"] <= 1.0
