"""Aggregation over training seeds: the numbers, the per-seed values, and what cannot be mixed."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hdril.errors import HdrilError
from hdril.eval.seeds import SeedResult, aggregate, seed_table


def _result(errors: list[float], successes: int, replanned: int | None = None, **kw: Any) -> dict:
    trials = 10
    rate = lambda s: {"successes": s, "trials": trials, "rate": s / trials}  # noqa: E731
    return {
        "task": "table_lift",
        "label": kw.get("label", "ResInt Multi"),
        "variant": "resint_multi",
        "num_starts": trials,
        "test_path": kw.get("test_path", "test.h5"),
        "errors": {
            "group_by": "primitive",
            "names": ["grasp", "move"],
            "mean_cm": errors,
            "std_cm": [9.0, 9.0],  # the spread over ticks: never part of the seed s.d.
            "all_mean_cm": float(np.mean(errors)),
            "all_std_cm": 9.0,
        },
        "success": {
            "open_loop": rate(successes),
            "replanned": None if replanned is None else rate(replanned),
        },
        "planner_accuracy": kw.get("accuracy"),
    }


def test_mean_and_sample_sd_over_seeds_with_the_per_seed_values() -> None:
    rows = aggregate(
        [
            SeedResult("resint_multi", 0, _result([1.0, 4.0], 6, 9), "eval/a-seed0"),
            SeedResult("resint_multi", 1, _result([2.0, 4.0], 8, 10), "eval/a-seed1"),
            SeedResult("resint_multi", 2, _result([3.0, 7.0], 7, 8), "eval/a-seed2"),
            SeedResult("ridge", None, _result([0.5, 0.5], 10, label="Ridge"), "eval/ridge"),
        ]
    )
    assert [r["row"] for r in rows] == ["resint_multi", "ridge"]
    multi, ridge = rows
    assert multi["seeds"] == [0, 1, 2] and multi["num_seeds"] == 3
    grasp = multi["errors_cm"]["grasp"]
    assert grasp["mean"] == pytest.approx(2.0) and grasp["sd"] == pytest.approx(1.0)
    assert grasp["per_seed"] == [1.0, 2.0, 3.0]
    move = multi["errors_cm"]["move"]
    assert move["mean"] == pytest.approx(5.0) and move["sd"] == pytest.approx(np.sqrt(3.0))
    assert multi["all_cm"]["per_seed"] == [2.5, 3.0, 5.0]
    open_loop = multi["success"]["open_loop"]
    assert open_loop["mean"] == pytest.approx(0.7) and open_loop["sd"] == pytest.approx(0.1)
    assert open_loop["successes"] == [6, 8, 7] and open_loop["trials"] == [10, 10, 10]
    assert multi["success"]["replanned"]["per_seed"] == [0.9, 1.0, 0.8]
    assert multi["planner_accuracy"] is None
    assert multi["evaluations"] == ["eval/a-seed0", "eval/a-seed1", "eval/a-seed2"]
    # one evaluation: a value, no spread
    assert ridge["seeds"] == [None] and ridge["errors_cm"]["grasp"]["sd"] is None
    assert ridge["success"]["replanned"] is None


def test_seed_table_prints_mean_and_sd() -> None:
    rows = aggregate(
        [
            SeedResult("hdr_il", 0, _result([1.0, 4.0], 6, accuracy=0.9, label="HDR-IL")),
            SeedResult("hdr_il", 1, _result([2.0, 4.0], 8, accuracy=1.0, label="HDR-IL")),
            SeedResult("average", None, _result([18.0, 12.0], 0, label="Average")),
        ]
    )
    table = seed_table(rows).splitlines()
    assert table[0].startswith("| model | seeds | grasp | move | all |")
    assert table[2] == (
        "| HDR-IL | 0, 1 | 1.50 ± 0.71 | 4.00 ± 0.00 | 2.75 ± 0.35 | 70.0 ± 14.1 | — | 95.0 ± 7.1 |"
    )
    assert table[3] == "| Average | — | 18.00 | 12.00 | 15.00 | 0.0 | — | — |"


def test_results_that_cannot_be_combined_are_named() -> None:
    with pytest.raises(HdrilError, match="differ in test_path"):
        aggregate(
            [
                SeedResult("gru_gru", 0, _result([1.0, 1.0], 5)),
                SeedResult("gru_gru", 1, _result([1.0, 1.0], 5, test_path="other.h5")),
            ]
        )
    with pytest.raises(HdrilError, match=r"seed\(s\) evaluated twice"):
        aggregate(
            [
                SeedResult("gru_gru", 0, _result([1.0, 1.0], 5)),
                SeedResult("gru_gru", 0, _result([2.0, 1.0], 5)),
            ]
        )


def test_unmeasured_values_are_left_out_of_the_mean() -> None:
    rows = aggregate(
        [
            SeedResult("x", 0, _result([float("nan"), 1.0], 5)),
            SeedResult("x", 1, _result([2.0, 3.0], 5)),
        ]
    )
    grasp = rows[0]["errors_cm"]["grasp"]
    assert grasp["mean"] == 2.0 and grasp["sd"] is None
    assert grasp["per_seed"] == [None, 2.0]


def test_the_error_between_the_hands_over_seeds_only_when_every_seed_measured_it() -> None:
    def hands(value: float) -> dict:
        return {"errors_between_hands": {"names": ["grasp", "move"], "all_mean_cm": value}}

    both = [
        SeedResult("hdr_il", 0, _result([1.0, 4.0], 6, label="HDR-IL") | hands(0.5)),
        SeedResult("hdr_il", 1, _result([2.0, 4.0], 8, label="HDR-IL") | hands(1.5)),
    ]
    (row,) = aggregate(both)
    assert row["between_hands_cm"]["mean"] == pytest.approx(1.0)
    assert row["between_hands_cm"]["sd"] == pytest.approx(np.sqrt(0.5))
    older = SeedResult("ridge", None, _result([0.5, 0.5], 10, label="Ridge"))
    mixed = [both[0], SeedResult("hdr_il", 1, _result([2.0, 4.0], 8, label="HDR-IL"))]
    rows = aggregate([*both, older])
    assert rows[1]["between_hands_cm"] is None
    assert aggregate(mixed)[0]["between_hands_cm"] is None  # not a mean over one seed of two
    table = seed_table(rows).splitlines()
    assert "| all | between hands (all) |" in table[0]
    hdr_il = "| HDR-IL | 0, 1 | 1.50 ± 0.71 | 4.00 ± 0.00 | 2.75 ± 0.35 | 1.00 ± 0.71 |"
    assert table[2].startswith(hdr_il)
    assert table[3].startswith("| Ridge | — | 0.50 | 0.50 | 0.50 | — |")
    assert "between hands" not in seed_table(aggregate([older]))


def test_repeated_success_over_seeds_only_when_every_seed_ran_as_many_executions() -> None:
    def repeated(rate: float, executions: int = 4, unsettled: int = 2) -> dict:
        entry = {"executions": executions, "rate": rate, "unsettled": unsettled}
        return {"repeated": {"open_loop": entry, "replanned": None}}

    both = [
        SeedResult("hdr_il", 0, _result([1.0, 4.0], 6, label="HDR-IL") | repeated(0.5)),
        SeedResult("hdr_il", 1, _result([2.0, 4.0], 8, label="HDR-IL") | repeated(0.7, 4, 1)),
    ]
    (row,) = aggregate(both)
    assert row["repeated"]["open_loop"]["mean"] == pytest.approx(0.6)
    assert row["repeated"]["open_loop"]["sd"] == pytest.approx(np.sqrt(0.02))
    assert row["repeated"]["open_loop"]["unsettled"] == [2, 1]
    assert row["repeated"]["replanned"] is None
    other_count = [both[0], SeedResult("hdr_il", 1, _result([2.0, 4.0], 8) | repeated(0.7, 3))]
    assert aggregate(other_count)[0]["repeated"]["open_loop"] is None
    unmeasured = [both[0], SeedResult("hdr_il", 1, _result([2.0, 4.0], 8))]
    assert aggregate(unmeasured)[0]["repeated"]["open_loop"] is None
    table = seed_table([row]).splitlines()
    assert (
        "| re-planned % | open loop, repeated % | re-planned, repeated % | planner % |" in table[0]
    )
    assert table[2].endswith("| 70.0 ± 14.1 | — | 60.0 ± 14.1 | — | — |")
    assert "repeated" not in seed_table(aggregate(unmeasured))
