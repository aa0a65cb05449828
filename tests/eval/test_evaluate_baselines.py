"""Closed-form baselines through ``hdril evaluate``: the same errors as their formulas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdril.data.datamodule import DemoDataModule
from hdril.data.reader import DemoDataset
from hdril.eval.evaluate import EvaluationRequest, evaluate
from hdril.training import main as lightning

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def fitted(table_lift_train: Path, table_lift_test: Path, tmp_path_factory) -> dict[str, Path]:
    runs = tmp_path_factory.mktemp("baselines")
    out = {}
    for name in ("average", "nearest_multi", "ridge"):
        args = [
            "fit", "-c", str(ROOT / f"conf/table_lift/{name}.yaml"), "--run_root", str(runs),
            "--data.train_path", str(table_lift_train), "--data.test_path", str(table_lift_test),
        ]  # fmt: skip
        assert lightning(args) == 0
        out[name] = runs / "table_lift" / name / "seed0" / "checkpoints" / "best.ckpt"
    return out


def test_average_trajectory_error_is_the_closed_form_value(
    fitted: dict[str, Path], table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    request = EvaluationRequest(
        table_lift_test, tmp_path / "average", checkpoint=fitted["average"], command="test"
    )
    result = evaluate(request)
    assert result["label"] == "Average" and result["variant"] == "average"
    assert result["success"]["replanned"] is None and result["baseline_fit"] == {}
    # by hand: the mean of the training split's demos, against every test demo, per primitive
    dm = DemoDataModule(table_lift_train)
    train = DemoDataset(table_lift_train).load().states[dm.split[0]].astype(np.float64)
    test = DemoDataset(table_lift_test).load()
    mean = train.mean(axis=0)
    names = list(DemoDataset(table_lift_test).meta.feature_names)
    grippers = [names.index(f"{side}_gripper.{c}") for side in ("right", "left") for c in "xyz"]
    diff = test.states[:, 1:, grippers] - mean[None, 1:, grippers]
    per_tick = 100.0 * np.sqrt((diff**2).sum(axis=-1))
    primitive = test.primitive[:, 1:]
    want = [per_tick[primitive == p].mean() for p in range(6)]
    np.testing.assert_allclose(result["errors"]["mean_cm"], want, atol=1e-3)
    assert result["errors"]["all_mean_cm"] == pytest.approx(per_tick.mean(), abs=1e-3)


def test_ridge_records_its_choice_and_multi_baselines_replan(
    fitted: dict[str, Path], table_lift_test: Path, tmp_path: Path
) -> None:
    ridge = evaluate(
        EvaluationRequest(
            table_lift_test, tmp_path / "r", checkpoint=fitted["ridge"], max_starts=1, command="t"
        )
    )
    fit = ridge["baseline_fit"]["all"]
    assert fit["chosen_lambda"] in fit["lambdas"] and len(fit["val_err_cm"]) == len(fit["lambdas"])
    nearest = evaluate(
        EvaluationRequest(
            table_lift_test,
            tmp_path / "n",
            checkpoint=fitted["nearest_multi"],
            max_starts=2,
            command="t",
        )
    )
    assert nearest["label"] == "Nearest Multi"
    assert nearest["success"]["replanned"]["trials"] == 2
    assert nearest["rollouts"][0]["replanned_sequence"] == [
        "grasp", "move", "lift", "extend", "place", "retract",
    ]  # fmt: skip
