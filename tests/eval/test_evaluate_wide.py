"""The wide tasks through the whole pipeline with no special case: data with an extra entity,
the faithful task's configs, training, HDR-IL's re-planned rollouts under pushes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hdril.cli import main as hdril
from tests.conftest import fit_tiny, make_dataset


@pytest.mark.parametrize(
    ("task", "shape", "pushed"),
    [("table_lift_wide", (70, 28), "platform"), ("peg_in_hole_wide", (130, 35), "table1")],
)
def test_hdr_il_trains_on_a_wide_task_and_is_evaluated_under_pushes(
    tmp_path: Path, task: str, shape: tuple[int, int], pushed: str
) -> None:
    train = make_dataset(tmp_path / "train.h5", task, "train", 6)
    test = make_dataset(tmp_path / "test.h5", task, "test", 2)
    runs = tmp_path / "runs"
    checkpoints = {}
    for name in ("resint_multi", "planner"):
        checkpoints[name] = fit_tiny(name, train, test, runs, task, 2)
        assert checkpoints[name].is_file()
    out = tmp_path / "eval"
    code = hdril(
        [
            "evaluate", "--task", task, "--ckpt", str(checkpoints["resint_multi"]),
            "--planner", str(checkpoints["planner"]), "--test", str(test), "--samples", "2",
            "--pushes", "7", "--out", str(out), "--quiet",
        ]
    )  # fmt: skip
    assert code == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert result["label"] == "HDR-IL (pushed)" and result["task"] == task
    assert result["success"]["replanned"]["trials"] == 2
    assert all(r["push"]["entity"] == pushed for r in result["rollouts"])
    with np.load(out / "projections.npz") as npz:
        assert npz["mean"].shape == (2, *shape)
