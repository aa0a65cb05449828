"""Failure kinds: the reasons' numbers masked, names kept, kinds counted per row and mode."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from hdril.eval.failures import NO_REASON, FailureKinds, failure_kind, ranked_kinds
from hdril.eval.results import failure_kinds, failure_markdown, load_run, markdown_report
from tests.report.fabricate import fabricate_eval_dir


@pytest.mark.parametrize(
    ("reason", "kind"),
    [
        ("table2 leg 0 only -0.000 m above the floor", "table2 leg # only # m above the floor"),
        (
            "peg not in the dock (depth 0.010, off-axis x 0.008 z -0.001)",
            "peg not in the dock (depth #, off-axis x # z #)",
        ),
        ("table1 tilted 178.5 deg", "table1 tilted # deg"),
        ("leg 3 off the platform at (0.123, -0.456)", "leg # off the platform at (#, #)"),
        ("t2_lower ran 1e-3 s  late", "t2_lower ran # s late"),
        ("", NO_REASON),
    ],
)
def test_numbers_are_masked_and_names_kept(reason: str, kind: str) -> None:
    assert failure_kind(reason) == kind


def test_kinds_count_only_failures() -> None:
    tally = FailureKinds.of(
        [
            (True, "lifted"),
            (False, "table1 tilted 9.1 deg"),
            (False, "table1 tilted 15.0 deg"),
            (False, "table2 leg 1 only 0.001 m above the floor"),
        ]
    )
    assert tally is not None and (tally.executions, tally.failures) == (4, 3)
    assert tally.kinds == Counter(
        {"table1 tilted # deg": 2, "table2 leg # only # m above the floor": 1}
    )
    assert FailureKinds.of([]) is None


def test_ranking_pools_the_rows_and_breaks_ties_by_name() -> None:
    a = FailureKinds(3, 3, Counter({"b": 2, "c": 1}))
    b = FailureKinds(3, 2, Counter({"a": 1, "c": 1}))
    assert ranked_kinds([a, b], limit=3) == ["b", "c", "a"]
    assert ranked_kinds([a, b], limit=1) == ["b"]


def _with_reasons(d: Path, outcomes: list[tuple[bool, str, bool | None, str | None]]) -> None:
    data = json.loads((d / "evaluation.json").read_text())
    for rollout, (ok, why, re_ok, re_why) in zip(data["rollouts"], outcomes, strict=True):
        rollout.update(success=ok, reason=why, replanned_success=re_ok, replanned_reason=re_why)
    (d / "evaluation.json").write_text(json.dumps(data))


def test_the_table_has_a_row_per_mode_and_the_rest_under_other(tmp_path: Path) -> None:
    planned = fabricate_eval_dir(tmp_path, "p", label="HDR-IL", variant="hdr_il", uses_planner=True)
    _with_reasons(
        planned,
        [
            (False, "table1 tilted 9.0 deg", False, "peg not in the dock (depth 0.1)"),
            (False, "table1 tilted 12.0 deg", True, "done"),
            (True, "done", False, "peg not in the dock (depth -0.2)"),
        ],
    )
    given = fabricate_eval_dir(tmp_path, "g", label="Ridge", variant="ridge")
    _with_reasons(
        given,
        [(False, "odd 1", None, None), (True, "done", None, None), (True, "done", None, None)],
    )
    hdr_il, ridge = load_run(planned), load_run(given)
    assert hdr_il.rollouts[0].replanned_reason == "peg not in the dock (depth 0.1)"
    assert ridge.rollouts[0].replanned_reason is None
    closed = failure_kinds(hdr_il, replanned=True)
    assert closed is not None and closed.kinds == Counter({"peg not in the dock (depth #)": 2})
    assert failure_kinds(ridge, replanned=True) is None
    table = failure_markdown([hdr_il, ridge], limit=2)
    lines = table.splitlines()
    assert lines[0] == (
        "| model | failed | `peg not in the dock (depth #)` | `table1 tilted # deg` | other |"
    )
    assert "| HDR-IL | 2 of 3 | 0 | 2 | 0 |" in lines
    assert "| HDR-IL, re-planned | 2 of 3 | 2 | 0 | 0 |" in lines
    assert "| Ridge | 1 of 3 | 0 | 0 | 1 |" in lines
    assert not any(line.startswith("| Ridge, re-planned") for line in lines)
    assert "Why executions failed" in markdown_report([hdr_il, ridge])


def test_no_table_where_nothing_failed(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "r", label="Ridge", variant="ridge")
    _with_reasons(d, [(True, "done", None, None)] * 3)
    assert failure_markdown([load_run(d)]) == ""


def test_the_peg_miss_script_counts_the_stages_reached(tmp_path: Path, monkeypatch, capsys) -> None:
    import runpy
    import sys

    d = fabricate_eval_dir(tmp_path, "r", label="ResInt", variant="resint")
    data = json.loads((d / "evaluation.json").read_text())
    template = data["rollouts"][0]
    reasons = [
        (True, "tables lifted together with the peg in the dock"),
        (False, "peg not in the dock (depth 0.010, off-axis x 0.008 z -0.001)"),  # in the slot
        (False, "peg not in the dock (depth 0.030, off-axis x -0.020 z 0.002)"),  # beside it
        (False, "peg not in the dock (depth -0.010, off-axis x 0.030 z 0.000)"),
        (False, "table2 leg 0 only -0.000 m above the floor"),
    ]
    data["rollouts"] = [
        {**template, "index": k, "success": ok, "reason": why}
        for k, (ok, why) in enumerate(reasons)
    ]
    (d / "evaluation.json").write_text(json.dumps(data))
    script = Path(__file__).resolve().parents[2] / "docs/results/peg_misses.py"
    out = tmp_path / "misses.json"
    monkeypatch.setattr(sys, "argv", [str(script), str(d), "--json", str(out)])
    runpy.run_path(str(script), run_name="__main__")
    (row,) = json.loads(out.read_text())
    assert (row["starts"], row["successes"], row["tables_level"], row["peg_misses"]) == (5, 1, 4, 3)
    assert row["median_abs_x_cm"] == 2.0 and row["median_depth_cm"] == 1.0
    assert row["misses_inside_slot_width"] == 1
    assert "| r | 1 of 5 | 4 | 3 | 2.0 | 1.0 | 1 |" in capsys.readouterr().out

    data["rollouts"][1]["reason"] = "peg not in the dock (depth 1 cm)"
    (d / "evaluation.json").write_text(json.dumps(data))
    with pytest.raises(SystemExit, match="a peg miss of a form this script does not read"):
        runpy.run_path(str(script), run_name="__main__")
