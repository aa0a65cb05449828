"""The HTML dashboard: tables with the best values marked, embedded media, the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from hdril.cli import main
from hdril.errors import HdrilError
from hdril.eval.results import load_runs
from hdril.report.dashboard import ReportOptions, write_report
from hdril.report.tables import comparison_tables
from tests.report.conftest import BuiltReport
from tests.report.fabricate import fabricate_eval_dir


def test_comparison_table_marks_the_best_and_skips_the_expert(study: Path) -> None:
    (table,) = comparison_tables(load_runs([study]))
    assert table.columns[-1] == "all" and table.columns[0] == "grasp"
    expert, gru, hdr = table.rows
    for j in range(len(table.columns)):
        cells = [gru.cells[j], hdr.cells[j]]
        best = min(cells, key=lambda c: c.mean)
        assert best.best and sum(c.best for c in cells) == 1
        assert not expert.cells[j].best  # 0.00 cm, but the expert is a reference row
    md = table.to_markdown()
    assert md.count("**") == 2 * len(table.columns)
    assert {r["run"] for r in table.to_records()} == {"Expert", "GRU-GRU", "HDR-IL"}


def test_columns_are_the_union_over_runs(tmp_path: Path) -> None:
    fabricate_eval_dir(tmp_path, "a", label="A", variant="int", primitives=("p", "q"), ticks=(4, 4))
    fabricate_eval_dir(tmp_path, "b", label="B", variant="res", primitives=("p", "r"), ticks=(4, 4))
    (table,) = comparison_tables(load_runs([tmp_path]))
    assert table.columns == ("p", "q", "r", "all")
    assert table.rows[0].cells[2] is None and table.rows[1].cells[1] is None


def test_dashboard_is_self_contained(model_report: BuiltReport) -> None:
    out, report = model_report.out, model_report.report
    assert model_report.written == {out / "index.html", out / "summary.json"}  # only in --out
    page = report.path.read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert "<script" not in page and "http://" not in page and "https://" not in page
    sources = re.findall(r'src="([^"]*)"', page)
    assert sources and all(s.startswith("data:image/") for s in sources)
    assert page.count('class="rollout"') == 3  # max_gifs=1 of the 2 of each run
    assert page.count("data:image/gif;base64,") == 3
    for anchor in ('id="errors-table-lift"', 'id="success-table"', 'id="provenance-table"'):
        assert anchor in page
    errors = page[page.index('id="errors-table-lift"') :].split("</table>")[0]
    assert errors.count('class="best"') == 7  # six primitives and "all", all HDR-IL's
    assert "appendix Table 2" in page  # the paper's reference numbers
    for name in ("errors_table_lift", "success", "curves_table_lift", "trajectory_hdr-il"):
        assert name in report.figures.items
    assert "confusion_hdr-il" in report.figures.items  # only HDR-IL has a planner
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["runs"]) == 3 and summary["runs"][2]["open_loop"]["successes"] == 2


def test_attention_of_the_real_model(model_report: BuiltReport) -> None:
    page = model_report.report.path.read_text()
    attention = page[page.index('id="attention"') : page.index('id="rollouts"')]
    assert "HDR-IL" in attention and 'class="figure attention"' in attention
    assert "4.76 %" in attention
    summary = json.loads((model_report.out / "summary.json").read_text())
    assert summary["attention"]["HDR-IL"]["primitive"] == "lift"
    assert summary["attention"]["HDR-IL"]["step"] == 2
    assert list(summary["attention"]) == ["HDR-IL"]  # the others have no checkpoint


def test_missing_files_become_notes(tmp_path: Path) -> None:
    d = fabricate_eval_dir(
        tmp_path / "s", "x", label="X", variant="int", checkpoint="gone.ckpt", projections=False
    )
    (d / "rollouts" / "1.gif").unlink()
    report = write_report(load_runs([d]), tmp_path / "out")
    notes = " ".join(report.notes)
    assert "gone.ckpt not found" in notes and "no projections.npz" in notes
    assert "1.gif not found" in notes
    assert 'id="notes"' in report.path.read_text()


def test_bad_options(study: Path, tmp_path: Path) -> None:
    runs = load_runs([study])
    (tmp_path / "file").write_text("")
    with pytest.raises(HdrilError, match="not a directory"):
        write_report(runs, tmp_path / "file")
    with pytest.raises(HdrilError, match="no test demo 9"):
        write_report(runs, tmp_path / "o", ReportOptions(trajectory_demo=9))
    assert not (tmp_path / "o").exists()


def test_cli_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = fabricate_eval_dir(tmp_path / "s", "gru", label="GRU-GRU", variant="gru_gru")
    out = tmp_path / "dash"
    assert main(["report", str(d), "--out", str(out), "--title", "Mine", "--no-attention"]) == 0
    printed = capsys.readouterr().out
    assert printed.strip().endswith(str(out / "index.html"))
    assert "<title>Mine</title>" in (out / "index.html").read_text()
    assert main(["report", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "hdril: error:" in capsys.readouterr().err
    data = json.loads((d / "evaluation.json").read_text())
    (d / "evaluation.json").write_text(json.dumps(data | {"schema": 7}))
    assert main(["report", str(d), "--out", str(out)]) == 2
    assert "schema 7 is not supported" in capsys.readouterr().err


def test_cli_attention_errors(
    model_report: BuiltReport, capsys: pytest.CaptureFixture[str]
) -> None:
    """Bad attention requests fail before anything is drawn or written."""
    out = model_report.out.parent / "never"
    args = ["report", str(model_report.study), "--out", str(out)]
    assert main([*args, "--attention-primitive", "fly"]) == 2
    assert "'fly' is not a primitive" in capsys.readouterr().err
    assert main([*args, "--attention-step", "99"]) == 2
    assert "step 99 is outside" in capsys.readouterr().err
    assert not out.exists()


def test_no_success_rate_is_bold_when_every_row_failed(tmp_path: Path) -> None:
    from hdril.report.dashboard import _success_html

    for name, variant in (("a", "gru_gru"), ("b", "res")):
        fabricate_eval_dir(tmp_path, name, label=name, variant=variant, successes=0, gifs=0)
    page = _success_html(load_runs([tmp_path]))
    assert "0.0 % (0/3)" in page and 'class="best"' not in page
    fabricate_eval_dir(tmp_path, "c", label="c", variant="int", successes=1, gifs=0)
    page = _success_html(load_runs([tmp_path]))
    assert page.count('class="best"') == 1


def test_summary_json_is_strict_even_with_unmeasured_errors(tmp_path: Path) -> None:
    """A primitive without ticks has no error: null in the files, never a bare NaN."""
    runs = tmp_path / "runs"
    path = fabricate_eval_dir(runs, "a", label="A", variant="int", gifs=0)
    data = json.loads((path / "evaluation.json").read_text())
    data["errors"]["mean_cm"][1] = None
    data["errors"]["std_cm"][1] = None
    (path / "evaluation.json").write_text(json.dumps(data))
    write_report(load_runs([runs]), tmp_path / "out", ReportOptions(attention=False))
    text = (tmp_path / "out" / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}"))


def _two_seeds_and_ridge(tmp_path: Path) -> Path:
    """HDR-IL of training seeds 0 and 1 (1 and 3 of 3 starts open loop) and Ridge, once."""
    from tests.report.fabricate import TABLE_LIFT_PRIMITIVES, write_train_run

    study = tmp_path / "study"
    for seed, successes in ((0, 1), (1, 3)):
        train = write_train_run(tmp_path / f"train{seed}", TABLE_LIFT_PRIMITIVES, seed=seed)
        fabricate_eval_dir(
            study, f"hdr_il-seed{seed}", label="HDR-IL", variant="resint_multi", seed=seed,
            successes=successes, gifs=0, train_run=str(train),
        )  # fmt: skip
    # Ridge: open loop starts 1 and 3 of 1, 3, 5 succeed; re-planned all three
    fabricate_eval_dir(study, "ridge", label="Ridge", variant="ridge", seed=5, gifs=0)
    return study


def test_runs_of_several_training_seeds_get_a_table_over_seeds(tmp_path: Path) -> None:
    runs = load_runs([_two_seeds_and_ridge(tmp_path)])
    report = write_report(runs, tmp_path / "out", ReportOptions(attention=False))
    page = report.path.read_text()
    assert 'id="seeds-table-lift"' in page
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    hdr, ridge = summary["over_seeds"]
    assert hdr["label"] == "HDR-IL" and hdr["seeds"] == [0, 1]
    assert hdr["success"]["open_loop"]["per_seed"] == pytest.approx([1 / 3, 1.0])
    grasp = [r.raw["errors"]["mean_cm"][0] for r in runs[:2]]
    assert hdr["errors_cm"]["grasp"]["mean"] == pytest.approx(sum(grasp) / 2)
    assert f"<td>{(100 * (1 / 3 + 1) / 2):.1f} ± {100 * (2 / 3) / 2**0.5:.1f}</td>" in page
    assert ridge["seeds"] == [None] and ridge["all_cm"]["sd"] is None
    # a single seed per row: no such table
    single = write_report(runs[2:], tmp_path / "one", ReportOptions(attention=False))
    assert 'id="seeds-' not in single.path.read_text()


def test_every_row_is_paired_with_hdr_il_start_by_start(tmp_path: Path) -> None:
    """HDR-IL of two training seeds against a baseline evaluated once: each seed's rollouts
    paired with the baseline's on the same starts, pooled, on the page and in summary.json."""
    study = _two_seeds_and_ridge(tmp_path)
    report = write_report(load_runs([study]), tmp_path / "out", ReportOptions(attention=False))
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    (paired,) = summary["paired"]
    assert paired["reference"] == "HDR-IL" and paired["task"] == "table_lift"
    (ridge,) = paired["rows"]
    assert ridge["row"] == "Ridge" and ridge["pairs"] == 2
    # seed 0: HDR-IL wins start 1 only, ridge also start 3; seed 1: HDR-IL wins all three
    open_loop = ridge["open_loop"]["pooled"]
    assert [open_loop[k] for k in ("both", "only_a", "only_b", "neither")] == [3, 1, 1, 1]
    replanned = ridge["replanned"]["pooled"]  # HDR-IL seed 0 re-plans starts 1 and 3 only
    assert [replanned[k] for k in ("both", "only_a", "only_b", "neither")] == [5, 0, 1, 0]
    page = report.path.read_text()
    assert 'id="paired-table-lift-hdr-il"' in page
    assert "<td>1 / 1</td><td>+0.0 [" in page and "<td>0 / 1</td><td>-16.7 [" in page
    other = write_report(
        load_runs([study]), tmp_path / "ridge-ref",
        ReportOptions(attention=False, paired_reference="nobody"),
    )  # fmt: skip
    assert 'id="paired-' not in other.path.read_text()


def _hands(mean: list[float]) -> dict:
    return {"group_by": "primitive", "names": ["grasp", "move"], "mean_cm": mean,
            "std_cm": [0.1, 0.1], "all_mean_cm": sum(mean) / 2, "all_std_cm": 0.1}  # fmt: skip


def test_the_error_between_the_hands_is_tabled_where_it_was_measured(tmp_path: Path) -> None:
    study = tmp_path / "study"
    kinds = (("a", "gru_gru", [0.5, 2.0]), ("b", "res", [1.0, 1.0]), ("c", "int", None))
    for name, variant, hands in kinds:
        extra = {} if hands is None else {"errors_between_hands": _hands(hands)}
        fabricate_eval_dir(study, name, label=name, variant=variant, gifs=0, overrides=extra)
    runs = load_runs([study])
    (table,) = comparison_tables(runs, "between_hands")
    assert table.kind == "between_hands" and table.columns == ("grasp", "move", "all")
    a, b, c = table.rows
    assert a.cells[0].best and not b.cells[0].best  # grasp: 0.5 < 1.0
    assert b.cells[1].best and not a.cells[1].best  # move: 1.0 < 2.0
    assert a.cells[2].mean == pytest.approx(1.25) and c.cells == (None, None, None)
    page = write_report(runs, tmp_path / "out", ReportOptions(attention=False)).path.read_text()
    assert 'id="hand-errors-table-lift"' in page and "relative to the other" in page
    # no evaluation measured it: no table and no section
    assert comparison_tables(runs[2:], "between_hands") == []
    page = write_report(runs[2:], tmp_path / "none", ReportOptions(attention=False))
    assert 'id="hand-errors' not in page.path.read_text()


def test_repeated_executions_get_their_own_table_where_measured(tmp_path: Path) -> None:
    study = tmp_path / "study"
    entry = {"executions": 4, "jitter_m": 1e-6, "starts": 3, "successes": 9, "unsettled": 2}
    fabricate_eval_dir(
        study, "a", label="A", variant="gru_gru", gifs=0,
        overrides={"repeated": {"open_loop": entry, "replanned": None}},
    )  # fmt: skip
    fabricate_eval_dir(study, "b", label="B", variant="res", gifs=0)
    runs = load_runs([study])
    page = write_report(runs, tmp_path / "out", ReportOptions(attention=False)).path.read_text()
    assert 'id="repeated-table"' in page
    assert "<th>A</th><td>4 × 3</td><td>75 % [" in page and "2 unsettled" in page
    assert "<th>B</th><td>" not in page.split('id="repeated-table"')[1].split("</table>")[0]
    page = write_report(runs[1:], tmp_path / "none", ReportOptions(attention=False))
    assert 'id="repeated-table"' not in page.path.read_text()


def test_orders_run_get_a_table_for_the_rows_that_choose_them(tmp_path: Path) -> None:
    study = tmp_path / "study"
    true, looped = ["grasp", "move"], ["grasp", "grasp", "move"]
    rollouts = [
        {"index": k, "success": False, "true_sequence": true, "sequence": true,
         "replanned_sequence": looped if k else true}
        for k in range(3)
    ]  # fmt: skip
    fabricate_eval_dir(
        study, "a", label="A", variant="hdr_il", uses_planner=True, gifs=0,
        overrides={"rollouts": rollouts},
    )  # fmt: skip
    fabricate_eval_dir(
        study, "b", label="B", variant="res", gifs=0, overrides={"rollouts": rollouts}
    )
    runs = load_runs([study])
    page = write_report(runs, tmp_path / "out", ReportOptions(attention=False)).path.read_text()
    table = page.split('id="orders-table"')[1].split("</table>")[0]
    assert "<th>A</th><td>3 of 3</td><td>1 of 3</td><td>2.7 (2.0)</td>" in table
    assert "move → grasp at 2 (2 starts)" in table
    assert "<th>B</th>" not in table  # its order was given, not chosen
    page = write_report(runs[1:], tmp_path / "none", ReportOptions(attention=False))
    assert 'id="orders-table"' not in page.path.read_text()


def test_failed_executions_are_tabled_by_kind(tmp_path: Path) -> None:
    study = tmp_path / "study"
    reasons = ["leg 0 at height 0.01", "leg 2 at height 0.03", "table tilted 9.5 deg"]
    fabricate_eval_dir(
        study, "a", label="A", variant="gru_gru", gifs=0,
        overrides={"rollouts": [
            {"index": k, "success": False, "reason": why} for k, why in enumerate(reasons)
        ]},
    )  # fmt: skip
    fabricate_eval_dir(
        study, "b", label="B", variant="ridge", gifs=0,
        overrides={"rollouts": [{"index": k, "success": True, "reason": ""} for k in range(3)]},
    )  # fmt: skip
    runs = load_runs([study])
    report = write_report(runs, tmp_path / "out", ReportOptions(attention=False))
    page = report.path.read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    failed = {r["name"]: r["failures"] for r in summary["runs"]}
    assert failed["A"] == {
        "open_loop": {
            "executions": 3,
            "failures": 3,
            "kinds": {"leg # at height #": 2, "table tilted # deg": 1},
        }
    }
    assert failed["B"]["open_loop"]["kinds"] == {}
    table = page.split('id="failures-table"')[1].split("</table>")[0]
    assert "<th>leg # at height #</th><th>table tilted # deg</th><th>other</th>" in table
    assert "<th>A</th><td>3 of 3</td><td>2</td><td>1</td><td>0</td>" in table
    assert "<th>B</th><td>0 of 3</td><td>0</td><td>0</td><td>0</td>" in table
    page = write_report(runs[1:], tmp_path / "none", ReportOptions(attention=False))
    assert 'id="failures-table"' not in page.path.read_text()
