"""``hdril.eval.hands``: the error of one hand relative to the other, its table and its record."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.eval.hands import (
    grouped_table,
    hand_error_table,
    hand_offset_error_cm,
    hand_position_indices,
)

FEATURES = ("right_gripper.x", "right_gripper.y", "right_gripper.z", "box.x",
            "left_gripper.x", "left_gripper.y", "left_gripper.z")  # fmt: skip
GRIPPERS = ("right_gripper", "left_gripper")


def test_the_two_hands_positions_are_found_by_name() -> None:
    assert hand_position_indices(FEATURES, GRIPPERS) == ([0, 1, 2], [4, 5, 6])
    assert hand_position_indices(FEATURES, ("left_gripper", "right_gripper")) == (
        [4, 5, 6],
        [0, 1, 2],
    )
    assert hand_position_indices(FEATURES, ("right_gripper",)) is None  # one hand
    assert hand_position_indices(FEATURES[:6], GRIPPERS) is None  # left z missing


def test_a_shift_both_hands_share_costs_nothing_and_one_hands_costs_its_length() -> None:
    rng = np.random.default_rng(0)
    demos = rng.normal(size=(3, 5, 7))
    shared = demos.copy()
    shared[..., [0, 1, 2]] += [0.01, -0.02, 0.03]
    shared[..., [4, 5, 6]] += [0.01, -0.02, 0.03]
    shared[..., 3] += 0.5  # the box is no hand
    np.testing.assert_allclose(hand_offset_error_cm(shared, demos, [0, 1, 2], [4, 5, 6]), 0.0,
                               atol=1e-9)  # fmt: skip
    apart = demos.copy()
    apart[..., [4, 5]] += [0.03, 0.04]  # the left hand 5 cm off
    np.testing.assert_allclose(hand_offset_error_cm(apart, demos, [0, 1, 2], [4, 5, 6]), 5.0)
    # both hands moved in opposite directions by 1 cm along x: 2 cm apart
    opposite = demos.copy()
    opposite[..., 0] += 0.01
    opposite[..., 4] -= 0.01
    np.testing.assert_allclose(hand_offset_error_cm(opposite, demos, [0, 1, 2], [4, 5, 6]), 2.0)


def test_the_grouped_table_skips_padding_and_leaves_an_unseen_group_nan() -> None:
    errors = np.array([[1.0, 3.0, 2.0, 9.0]])
    groups = np.array([[0, 0, 1, -1]])  # the last tick is a shorter order's padding
    table = grouped_table(errors, groups, ["a", "b", "c"])
    assert table["mean_cm"][:2] == [2.0, 2.0] and table["std_cm"][:2] == [1.0, 0.0]
    assert math.isnan(table["mean_cm"][2]) and math.isnan(table["std_cm"][2])
    assert table["all_mean_cm"] == pytest.approx(2.0)
    assert table["all_std_cm"] == pytest.approx(np.std([1.0, 3.0, 2.0]))
    with pytest.raises(ValueError, match="differ in shape"):
        grouped_table(errors, groups[:, :3], ["a"])


def test_the_record_entry_leaves_out_the_observed_ticks() -> None:
    demos = np.zeros((2, 4, 7))
    predicted = demos.copy()
    predicted[:, 0, 4] = 1.0  # the observed tick: never an error
    predicted[:, 1:, 4] = 0.02  # the left hand 2 cm off from then on
    predicted[1, 3, 5] = 0.02 * math.sqrt(3)  # second start's last tick: 4 cm
    groups = np.array([[0, 0, 1, 1], [0, 0, 1, 1]])
    spec = _spec(GRIPPERS)
    table = hand_error_table(spec, predicted, demos, groups, "phase")
    assert table is not None and table["group_by"] == "phase" and table["names"] == ["p", "q"]
    assert table["mean_cm"] == pytest.approx([2.0, 2.5])
    assert table["all_mean_cm"] == pytest.approx(14.0 / 6)
    by_primitive = hand_error_table(spec, predicted, demos, groups, "primitive")
    assert by_primitive is not None and by_primitive["names"] == ["a", "b"]
    assert hand_error_table(_spec(("right_gripper",)), predicted, demos, groups, "phase") is None


def _spec(grippers: tuple[str, ...]) -> DataSpec:
    return DataSpec(
        task="t", feature_names=FEATURES, entity_names=("right_gripper", "box", "left_gripper"),
        primitive_names=("a", "b"), primitive_ticks=(2, 2), phase_names=("p", "q"),
        primitive_phases=(0, 1), gripper_entities=grippers,
    )  # fmt: skip


def _record(**extra: object) -> dict:
    errors = {"group_by": "primitive", "names": ["a"], "mean_cm": [1.0], "std_cm": [0.5],
              "all_mean_cm": 1.0, "all_std_cm": 0.5}  # fmt: skip
    return {"schema": results.SCHEMA, "task": "table_lift", "variant": "resint_multi",
            "label": "ResInt Multi", "errors": errors, **extra}  # fmt: skip


def test_records_read_back_with_and_without_the_hand_error(tmp_path: Path) -> None:
    hands = {"group_by": "primitive", "names": ["a"], "mean_cm": [0.25], "std_cm": [0.1],
             "all_mean_cm": 0.25, "all_std_cm": 0.1}  # fmt: skip
    run = results.parse_run(_record(errors_between_hands=hands), tmp_path)
    assert run.hand_errors is not None and run.hand_errors.as_dict()["a"] == (0.25, 0.1)
    report = results.markdown_report([run])
    assert "Error between the hands per primitive" in report and "| 0.25 ± 0.10 |" in report
    older = results.parse_run(_record(), tmp_path)  # written before the error was measured
    assert older.hand_errors is None
    assert "Error between the hands" not in results.markdown_report([older])
    assert "Error between the hands" in results.markdown_report([older, run])
    with pytest.raises(HdrilError, match="'errors_between_hands' must be an object or null"):
        results.parse_run(_record(errors_between_hands=[1.0]), tmp_path)
    (tmp_path / results.EVALUATION_FILE).write_text(json.dumps(_record(errors_between_hands={})))
    with pytest.raises(HdrilError, match="errors_between_hands: missing field 'names'"):
        results.load_run(tmp_path)
