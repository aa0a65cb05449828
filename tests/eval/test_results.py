"""Loading evaluation directories: the contract's fields, resolved paths, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hdril.errors import HdrilError
from hdril.eval.results import (
    SCHEMA,
    comparison_table,
    display_names,
    find_eval_dirs,
    gif_name,
    load_projections,
    load_run,
    load_runs,
    markdown_report,
    order_agreement,
    order_cells,
    order_markdown,
    parse_run,
    wilson_interval,
    write_evaluation,
)
from hdril.eval.stats import Rate, RepeatedRate
from hdril.report.tables import comparison_tables, format_rate
from tests.report.fabricate import fabricate_eval_dir, write_train_run


def test_load_a_study_folder(study: Path) -> None:
    runs = load_runs([study])
    assert [r.label for r in runs] == ["Expert", "GRU-GRU", "HDR-IL"]  # sorted folder names
    expert, _gru, hdr = runs
    assert {r.study for r in runs} == {"study"}
    assert hdr.uses_planner and hdr.planner_confusion is not None
    assert hdr.planner_confusion.matrix.shape == (7, 7)
    assert hdr.errors is not None and hdr.errors.names[0] == "grasp"
    assert hdr.open_loop is not None and hdr.open_loop.trials == 3
    assert hdr.projections is not None and hdr.projections.demo.shape == (3, 70, 21)
    assert [b[2] for b in hdr.projections.boundaries()][:2] == ["grasp", "move"]
    gifs = [r.gif for r in hdr.rollouts if r.gif is not None]
    assert len(gifs) == 2 and all(g.is_file() and g.parent == hdr.path / "rollouts" for g in gifs)
    assert hdr.curves is not None and len(hdr.curves.get("train/loss").value) == 8
    assert len(hdr.curves.get("val/err_cm/all").value) == 4  # NaN rows dropped per column
    assert hdr.train_seed == 2 and hdr.seed_tag == "seed2"
    assert expert.curves is None and expert.is_reference and expert.seed_tag == "seed0"


def test_one_dir_and_duplicates(study: Path) -> None:
    found = find_eval_dirs([study / "hdr_il", study, study / "hdr_il"])
    assert [d.name for d, _ in found] == ["hdr_il", "expert", "gru_gru"]
    assert load_run(study / "gru_gru", study="mine").study == "mine"


def test_eval_folder_takes_the_parents_name(tmp_path: Path) -> None:
    fabricate_eval_dir(tmp_path / "demo" / "eval", "gru_gru", label="GRU-GRU", variant="gru_gru")
    (run,) = load_runs([tmp_path / "demo" / "eval"])
    assert run.study == "demo"
    (run,) = load_runs([tmp_path / "demo"])  # the reproduce layout: <out>/eval/<name>
    assert run.study == "demo"


def test_comparison_json_lists_the_evaluations(tmp_path: Path) -> None:
    out = tmp_path / "reproduce"
    for name in ("b", "a"):
        fabricate_eval_dir(out / "eval", name, label=name.upper(), variant="gru_gru")
    listed = [str(out / "eval" / "b"), "elsewhere/eval/a"]  # the second moved with the folder
    summary = {"task": "table_lift", "scale": "small", "evaluations": listed}
    (out / "comparison.json").write_text(json.dumps(summary))
    runs = load_runs([out])
    assert [r.label for r in runs] == ["B", "A"]
    assert runs[0].study == "table_lift-small"  # named as reproduce names its default folder
    assert load_runs([out / "eval" / "a"])[0].study == "table_lift-small"


def test_paths_outside_are_taken_as_given(tmp_path: Path) -> None:
    train = write_train_run(tmp_path / "train", ["grasp"], seed=7)
    d = fabricate_eval_dir(
        tmp_path / "s", "x", label="X", variant="int", train_run=str(train), checkpoint="no.ckpt"
    )
    run = load_run(d)
    assert run.train_run == train and run.train_seed == 7
    assert run.checkpoint == d / "no.ckpt"  # relative, not found anywhere: inside the dir


def test_comparison_table_format() -> None:
    def result(label: str, rate: int) -> dict:
        return {
            "schema": SCHEMA,
            "task": "table_lift",
            "variant": "gru_gru",
            "label": label,
            "errors": {
                "group_by": "primitive",
                "names": ["a", "b"],
                "mean_cm": [1.234, float("nan")],
                "std_cm": [0.5, float("nan")],
                "all_mean_cm": 1.0,
                "all_std_cm": 0.1,
            },
            "success": {"open_loop": Rate(rate, 10).to_dict(), "replanned": None},
            "planner_accuracy": None,
        }

    runs = [parse_run(result("X", 5), Path("x")), parse_run(result("Y", 10), Path("y"))]
    lines = comparison_table(runs).splitlines()
    assert lines[0].startswith("| model | a | b | all | success (open loop)")
    assert lines[2] == "| X | 1.23 ± 0.50 | — | 1.00 ± 0.10 | 50 % [24, 76] (5/10) | — | — |"
    assert "100 % [72, 100] (10/10)" in lines[3]


def test_wilson_interval() -> None:
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and 0.2 < high < 0.35
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and 0.65 < low < 0.8
    low, high = wilson_interval(5, 10)
    assert low == pytest.approx(1 - high)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_repeated_rate_is_the_mean_of_each_start_s_fraction_with_a_conservative_interval() -> None:
    outcomes = [
        [True, True, True],
        [True, False, True],
        [False, False, False],
        [False, True, False],
    ]
    rate = RepeatedRate.from_outcomes(outcomes, 1e-6)
    assert (rate.executions, rate.starts, rate.successes, rate.unsettled) == (3, 4, 6, 2)
    assert rate.rate == pytest.approx(0.5)
    # Wilson's interval at the number of starts, on the mean fraction: 2 of 4 here
    assert rate.ci95 == pytest.approx(wilson_interval(2, 4))
    # one execution each is the plain Wilson interval of the outcomes
    single = RepeatedRate.from_outcomes([[o[0]] for o in outcomes], 1e-6)
    assert single.ci95 == wilson_interval(2, 4) and single.unsettled == 0
    assert RepeatedRate.from_outcomes([[True] * 3] * 4, 1e-6).ci95 == wilson_interval(4, 4)
    with pytest.raises(ValueError, match="the same number of executions"):
        RepeatedRate.from_outcomes([[True], [True, False]], 1e-6)
    assert rate.to_dict()["ci95"] == list(rate.ci95)


def test_missing_ci_and_nan_errors(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru", projections=False)
    data = json.loads((d / "evaluation.json").read_text())
    del data["success"]["open_loop"]["ci95"]
    data["errors"]["mean_cm"][1] = math.nan
    (d / "evaluation.json").write_text(json.dumps(data))  # json writes NaN, as evaluate does
    run = load_run(d)
    assert run.open_loop is not None and run.open_loop.ci95 == wilson_interval(2, 3)
    assert run.projections is None
    (table,) = comparison_tables([run])
    assert table.rows[0].cells[1] is None and table.rows[0].cells[0] is not None
    assert format_rate(run.open_loop).startswith("66.7 % (2/3)")


def test_display_names_disambiguate(tmp_path: Path) -> None:
    runs = []
    for k, name in enumerate(("a", "b", "c")):
        train = write_train_run(tmp_path / f"t{k}", ["grasp"], seed=k)
        d = fabricate_eval_dir(
            tmp_path / "s", name, label="Int", variant="int", train_run=str(train)
        )
        runs.append(load_run(d))
    runs.append(load_run(fabricate_eval_dir(tmp_path / "s", "d", label="GRU", variant="gru_gru")))
    assert display_names(runs) == ["Int (seed0)", "Int (seed1)", "Int (seed2)", "GRU"]


# -- bad input ----------------------------------------------------------------------------------
def _edit(d: Path, **changes: object) -> None:
    data = json.loads((d / "evaluation.json").read_text())
    data.update(changes)
    (d / "evaluation.json").write_text(json.dumps(data))


def test_bad_directories(tmp_path: Path) -> None:
    with pytest.raises(HdrilError, match="no such run or folder"):
        load_runs([tmp_path / "absent"])
    with pytest.raises(HdrilError, match=r"no evaluation\.json in it or in its subfolders"):
        load_runs([tmp_path])
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(HdrilError, match="not a directory"):
        load_runs([tmp_path / "f.txt"])
    with pytest.raises(HdrilError, match=r"no evaluation\.json"):
        load_run(tmp_path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"schema": 2}, "schema 2 is not supported"),
        ({"schema": None}, "schema None is not supported"),
        ({"task": None, "variant": None}, None),
        ({"errors": {"names": ["a"], "mean_cm": [1, 2], "std_cm": [1]}}, "differ in length"),
        (
            {"errors": {"names": ["a"], "mean_cm": [1], "std_cm": [1]}},
            "missing field 'all_mean_cm'",
        ),
        ({"success": {"open_loop": {"successes": 5, "trials": 3}}}, "5 successes of 3 trials"),
        ({"rollouts": [{"success": True}]}, r"rollouts\[0\]: missing field 'index'"),
        ({"planner_confusion": {"labels": ["a"], "matrix": [[1, 2]]}}, "expected 1 x same"),
        ({"num_starts": "many"}, "'num_starts' must be a number"),
        ({"checkpoint": 3}, "'checkpoint' must be a path string"),
        ({"repeated": [1]}, "'repeated' must be an object or null"),
        (
            {"repeated": {"open_loop": {"executions": 3, "jitter_m": 1e-6, "starts": 2,
                                        "successes": 7, "unsettled": 0}}},
            r"repeated\.open_loop: 7 successes of 3 executions of 2 starts is impossible",
        ),
        (
            {"repeated": {"open_loop": {"executions": 3, "starts": 2, "successes": 1}}},
            r"repeated\.open_loop: missing field 'unsettled'",
        ),
        (
            {"rollouts": [{"index": 0, "success": True, "executions": [True, 1]}]},
            r"rollouts\[0\]: 'executions' must be a non-empty list of true/false outcomes",
        ),
    ],
)  # fmt: skip
def test_bad_evaluation_json(tmp_path: Path, change: dict, message: str | None) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru", projections=False)
    data = json.loads((d / "evaluation.json").read_text())
    if message is None:  # required fields removed
        for key in change:
            del data[key]
        (d / "evaluation.json").write_text(json.dumps(data))
        message = "missing field 'task'"
    else:
        _edit(d, **change)
    with pytest.raises(HdrilError, match=message) as info:
        load_run(d)
    assert "evaluation.json" in str(info.value)


def test_not_json(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru", projections=False)
    (d / "evaluation.json").write_text("{not json")
    with pytest.raises(HdrilError, match="not valid JSON"):
        load_run(d)
    (d / "evaluation.json").write_text("[1, 2]")
    with pytest.raises(HdrilError, match="expected a JSON object"):
        load_run(d)


def test_bad_projections(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru")
    good = load_projections(d / "projections.npz")
    (d / "projections.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(HdrilError, match=r"projections\.npz: not a readable \.npz"):
        load_run(d)
    arrays = {
        "index": good.index,
        "demo": good.demo,
        "mean": good.mean[:, :5],
        "std": good.std,
        "primitive": good.primitive,
        "true_primitive": good.true_primitive,
        "feature_names": np.asarray(good.feature_names),
        "primitive_names": np.asarray(good.primitive_names),
    }
    np.savez(d / "projections.npz", **arrays)
    with pytest.raises(HdrilError, match=r"'mean' has shape \(3, 5, 21\), expected \(3, 70, 21\)"):
        load_run(d)
    del arrays["std"]
    np.savez(d / "projections.npz", **arrays)
    with pytest.raises(HdrilError, match="missing array"):
        load_run(d)
    with pytest.raises(HdrilError, match="no such projections file"):
        load_projections(tmp_path / "none.npz")


def test_writer_and_reader_round_trip(tmp_path: Path) -> None:
    """What write_evaluation writes, load_run reads back: the same record, arrays and table."""
    d = fabricate_eval_dir(tmp_path / "made", "x", label="X", variant="res", gifs=0)
    record = json.loads((d / "evaluation.json").read_text())
    projections = load_projections(d / "projections.npz")
    frames = {int(projections.index[0]): [np.zeros((4, 6, 3), np.uint8)] * 2}
    record["rollouts"][0]["gif"] = gif_name(int(projections.index[0]))
    out = tmp_path / "written"
    write_evaluation(out, record, projections, frames)
    run = load_run(out)
    assert run.raw == record and run.label == "X" and run.variant == "res"
    assert run.rollouts[0].gif == out / "rollouts" / f"{int(projections.index[0])}.gif"
    assert run.rollouts[0].gif.is_file()
    assert run.projections is not None
    for key in ("index", "demo", "mean", "std", "primitive", "true_primitive"):
        np.testing.assert_array_equal(getattr(run.projections, key), getattr(projections, key))
    assert run.projections.feature_names == projections.feature_names
    assert (out / "evaluation.md").read_text() == markdown_report([run])
    assert "| X |" in (out / "evaluation.md").read_text()
    with pytest.raises(HdrilError, match="schema 1"):
        write_evaluation(tmp_path / "bad", record | {"schema": 2}, projections)
    assert not (tmp_path / "bad").exists()  # nothing written for a bad record


def _with_orders(d: Path, orders: list[tuple[list[str], list[str] | None]]) -> None:
    """Give the fabricated rollouts a true order and the orders run (re-planned: the second)."""
    data = json.loads((d / "evaluation.json").read_text())
    for rollout, (true, replanned) in zip(data["rollouts"], orders, strict=True):
        rollout["true_sequence"] = true
        rollout["sequence"] = true
        if replanned is not None:
            rollout["replanned_sequence"] = replanned
    (d / "evaluation.json").write_text(json.dumps(data))


def test_orders_run_are_read_and_summarised_for_rows_that_choose_them(tmp_path: Path) -> None:
    true = ["grasp", "move", "lift"]
    looped = ["grasp", "lift", "move", "lift"]
    planned = fabricate_eval_dir(tmp_path, "p", label="HDR-IL", variant="hdr_il", uses_planner=True)
    _with_orders(planned, [(true, true), (true, looped), (true, looped)])
    given = fabricate_eval_dir(tmp_path, "g", label="ResInt Multi", variant="resint_multi")
    _with_orders(given, [(true, true)] * 3)
    hdr_il, multi = load_run(planned), load_run(given)
    assert hdr_il.rollouts[1].replanned_sequence == tuple(looped)
    assert hdr_il.rollouts[1].true_sequence == tuple(true)
    closed = order_agreement(hdr_il, replanned=True)
    assert closed is not None and (closed.kept, closed.starts) == (1, 3)
    assert order_cells(hdr_il) == ["3 of 3", "1 of 3", "3.7 (3.0)", "move → lift at 2 (2 starts)"]
    assert order_cells(multi) is None  # the order was given: nothing chose it
    table = order_markdown([hdr_il, multi])
    assert "| HDR-IL | 3 of 3 | 1 of 3 |" in table and "ResInt Multi" not in table
    assert "Primitive orders run" in markdown_report([hdr_il, multi])


def test_older_records_without_orders_show_none(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "p", label="HDR-IL", variant="hdr_il", uses_planner=True)
    run = load_run(d)
    assert run.rollouts[0].sequence is None and order_agreement(run, replanned=False) is None
    assert order_cells(run) is None and order_markdown([run]) == ""


def test_a_malformed_order_is_named(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru", projections=False)
    _edit(d, rollouts=[{"index": 0, "success": True, "replanned_sequence": ["grasp", 3]}])
    with pytest.raises(HdrilError, match=r"'replanned_sequence' must be a list of primitive"):
        load_run(d)


def test_the_test_digest_is_read_back_and_a_malformed_one_is_named(tmp_path: Path) -> None:
    d = fabricate_eval_dir(tmp_path, "x", label="X", variant="gru_gru", projections=False)
    assert load_run(d).test_digest is None  # an older record
    _edit(d, test_digest="f64f5830a6071d6a")
    assert load_run(d).test_digest == "f64f5830a6071d6a"
    _edit(d, test_digest=12)
    with pytest.raises(HdrilError, match="'test_digest' must be null or a non-empty string"):
        load_run(d)
