"""The wide tasks through the whole pipeline with no special case: data with an extra entity,
the faithful task's configs, training, HDR-IL's re-planned rollouts under pushes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hdril.cli import main as hdril
from hdril.training import main as lightning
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
    # the hands' error is grouped as the paper's error is: by phase on peg-in-hole
    hands, errors = result["errors_between_hands"], result["errors"]
    assert (hands["group_by"], hands["names"]) == (errors["group_by"], errors["names"])
    # per tick |e_r - e_l| <= |e_r| + |e_l| <= sqrt(2) |(e_r, e_l)|, so for the means too
    assert 0 < hands["all_mean_cm"] <= np.sqrt(2) * errors["all_mean_cm"] + 1e-6
    with np.load(out / "projections.npz") as npz:
        assert npz["mean"].shape == (2, *shape)


def test_hdr_il_and_the_baselines_on_two_primitive_orders(tmp_path: Path) -> None:
    """table_lift_turn: the planner must choose whether to turn; the others run the true order."""
    task = "table_lift_turn"
    train = make_dataset(tmp_path / "train.h5", task, "train", 6)
    test = make_dataset(tmp_path / "test.h5", task, "test", 3)
    runs = tmp_path / "runs"
    checkpoints = {name: fit_tiny(name, train, test, runs, task, 2) for name in NAMES}
    told = ("--model.init_args.progress_input", "true")
    checkpoints["planner_progress"] = fit_tiny(
        "planner", train, test, runs, task, 2, extra=told, run_name="seed0-progress"
    )
    args = ["fit", "-c", str(ROOT / "conf/table_lift/ridge_multi.yaml"), "--run_root", str(runs)]
    args += ["--data.train_path", str(train), "--data.test_path", str(test)]
    assert lightning([*args, "--data.val_fraction", "0.5"]) == 0  # both orders validated
    checkpoints["ridge_multi"] = runs / task / "ridge_multi" / "seed0" / "checkpoints" / "best.ckpt"
    outcomes = {}
    for name, extra in (
        ("hdr_il", ["--ckpt", str(checkpoints["resint_multi"]), "--planner"]),
        (
            "hdr_il_declared",
            [
                "--planner-orders",
                "declared",
                "--ckpt",
                str(checkpoints["resint_multi"]),
                "--planner",
            ],
        ),
        ("hdr_il_progress", ["--ckpt", str(checkpoints["resint_multi"]), "--planner"]),
        ("gru_gru", ["--ckpt"]),
        ("ridge_multi", ["--ckpt"]),
    ):
        planner = "planner_progress" if name == "hdr_il_progress" else "planner"
        ckpt = checkpoints[planner if name.startswith("hdr_il") else name]
        out = tmp_path / name
        args = ["evaluate", "--task", task, *extra, str(ckpt), "--test", str(test)]
        assert hdril([*args, "--samples", "1", "--out", str(out), "--quiet"]) == 0
        outcomes[name] = json.loads((out / "evaluation.json").read_text())
    hdr_il, ridge = outcomes["hdr_il"], outcomes["ridge_multi"]
    assert hdr_il["order_source"] == "planner" and ridge["order_source"] == "true"
    assert [o["starts"] for o in ridge["primitive_orders"]] == [1, 2]
    assert hdr_il["success"]["replanned"]["trials"] == 3 and 0 <= hdr_il["planner_accuracy"] <= 1
    confusion = hdr_il["planner_confusion"]
    turn_row = confusion["matrix"][confusion["labels"].index("turn")]
    assert sum(turn_row) <= 2, "only the 2 turned starts have a true 'turn' boundary"
    assert sum(confusion["matrix"][0]) == 3, "every start's first decision is scored as grasp"
    for rollout in ridge["rollouts"]:  # without a planner the true order is what runs
        assert rollout["sequence"] == rollout["true_sequence"]
        assert rollout["replanned_sequence"] == rollout["true_sequence"]
    assert outcomes["gru_gru"]["success"]["replanned"] is None
    declared = outcomes["hdr_il_declared"]  # a 2-step planner, kept to the declared orders
    assert declared["label"] == "HDR-IL (declared orders)"
    assert declared["planner_orders"] == "declared" and hdr_il["planner_orders"] == "free"
    orders = [o["order"].split(" > ") for o in declared["primitive_orders"]]
    for rollout in declared["rollouts"]:
        assert rollout["sequence"] in orders and rollout["replanned_sequence"] in orders
    told = outcomes["hdr_il_progress"]  # its rows say the planner was told what ran
    assert told["label"] == "HDR-IL (planner told what ran)" and hdr_il["label"] == "HDR-IL"
    assert told["planner_run"].endswith("seed0-progress") and told["order_source"] == "planner"
    for result in outcomes.values():
        errors = result["errors_by_primitive"]
        assert errors["names"][1] == "turn" and np.isfinite(errors["mean_cm"]).all()


NAMES = ("resint_multi", "planner", "gru_gru")
ROOT = Path(__file__).resolve().parents[2]
