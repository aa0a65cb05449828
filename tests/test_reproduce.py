"""``hdril reproduce``: which runs it plans, and (slow tier) the whole small-scale pipeline."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hdril.cli import main as hdril
from hdril.errors import HdrilError
from hdril.models.catalog import TABLE_2
from hdril.reproduce import ReproduceRequest, Reproduction, available_variants

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def test_every_table_2_variant_has_a_table_lift_config() -> None:
    assert available_variants(CONF, "table_lift", None) == list(TABLE_2)
    assert available_variants(CONF, "peg_in_hole", None) == ["gru_gru", "resint", "resint_multi"]


def test_unknown_variants_and_scales_are_named(tmp_path: Path) -> None:
    with pytest.raises(HdrilError, match=r"no config .*transformer"):
        available_variants(CONF, "table_lift", ("gru_gru", "transformer"))
    with pytest.raises(HdrilError, match="HDR-IL needs the resint_multi"):
        available_variants(CONF, "table_lift", ("gru_gru",))
    with pytest.raises(HdrilError, match="--scale must be one of"):
        Reproduction(ReproduceRequest("table_lift", "huge", tmp_path, conf_dir=CONF))


def test_plan_of_a_paper_scale_run(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, budgets={"gru_gru": "00:00:01:00"}
    )
    run = Reproduction(request, say=lambda _: None)
    args = run.fit_args("resint_multi")
    assert args[:4] == [
        "-c",
        str(CONF / "table_lift/resint_multi.yaml"),
        "-c",
        str(CONF / "scale/paper.yaml"),
    ]
    assert args[args.index("--trainer.max_time") + 1] == "00:00:30:00"
    planner = run.fit_args("planner")
    assert str(CONF / "scale/paper_planner.yaml") in planner
    gru = run.fit_args("gru_gru")
    assert gru[gru.index("--trainer.max_time") + 1] == "00:00:01:00"  # the override
    rows = dict(run.evaluations())
    assert list(rows)[:2] == ["expert", "hdr_il"] and set(TABLE_2) <= set(rows)
    assert "--planner" in rows["hdr_il"] and "--planner" not in rows["resint_multi"]
    assert run.train_path == tmp_path / "data/table_lift/train.h5"


def test_recorded_command_line_makes_the_same_request(tmp_path: Path, monkeypatch) -> None:
    """comparison.md's ``hdril reproduce`` line, run again, asks for exactly the same run."""
    import shlex

    import hdril.reproduce as reproduce

    request = ReproduceRequest(
        "table_lift", "paper", tmp_path / "out", data_dir=tmp_path / "d", seed=3, workers=1,
        jobs=1, variants=("resint_multi", "gru_gru"), samples=4, gifs=0,
        extra_fit_args=("--trainer.max_epochs=2",),
        budgets={"gru_gru": "00:00:30:00", "planner": "00:00:05:00"},
    )  # fmt: skip
    seen: list[ReproduceRequest] = []
    monkeypatch.setattr(reproduce.Reproduction, "run", lambda self: seen.append(self.request))
    assert hdril(shlex.split(request.command_line())[1:]) == 0
    assert seen == [request]


@pytest.mark.slow
def test_small_scale_end_to_end_and_resume(tmp_path: Path, capsys) -> None:
    out = tmp_path / "repro"
    args = [
        "reproduce", "--task", "table_lift", "--scale", "small", "--out", str(out),
        "--variants", "gru_gru", "resint_multi", "--samples", "2", "--gifs", "1",
    ]  # fmt: skip
    assert hdril(args) == 0
    summary = json.loads((out / "comparison.json").read_text())
    labels = []
    for folder in summary["evaluations"]:
        result = json.loads((Path(folder) / "evaluation.json").read_text())
        labels.append(result["label"])
        assert result["num_starts"] == 10
        assert result["rollouts"][0]["gif"]
    assert labels == ["expert", "HDR-IL", "GRU-GRU", "ResInt Multi"]
    table = (out / "comparison.md").read_text()
    for label in labels:
        assert f"| {label} |" in table
    assert "hdril fit -c" in table and "hdril evaluate" in table
    expert = json.loads((out / "eval/expert/evaluation.json").read_text())
    assert expert["success"]["open_loop"]["successes"] == 10
    capsys.readouterr()
    # the same command again trains and evaluates nothing
    assert hdril(args) == 0
    said = capsys.readouterr().out
    assert said.count("already trained") == 3 and "evaluate:" not in said
