"""``hdril evaluate``: the expert's upper bound, a trained HDR-IL, the table, the files, errors."""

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
from hdril.eval import results
from hdril.eval.evaluate import (
    EvaluationRequest,
    data_digest,
    default_label,
    error_table,
    evaluate,
)
from hdril.eval.stats import Rate, wilson_interval
from tests.conftest import fit_tiny

ROOT = Path(__file__).resolve().parents[2]


def test_wilson_interval_known_values() -> None:
    low, high = wilson_interval(5, 10)
    assert low == pytest.approx(0.2366, abs=1e-4) and high == pytest.approx(0.7634, abs=1e-4)
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson_interval(127, 127)
    assert high == 1.0 and low == pytest.approx(0.9706, abs=1e-4)
    assert Rate(3, 4).to_dict()["rate"] == 0.75


def test_error_table_by_hand(table_lift_train: Path) -> None:
    spec = DemoDataModule(table_lift_train).spec
    demos = np.zeros((2, 70, 21))
    projected = demos.copy()
    # right gripper 3 cm off in x, left 4 cm off in y -> 5 cm per tick, from tick 1 on
    projected[:, :, 0] += 0.03
    projected[:, :, 8] += 0.04
    projected[1, 10:, 0] += 0.03  # second start: 6 and 4 cm -> sqrt(52) cm after grasp
    groups = np.repeat(np.arange(6), spec.primitive_ticks)[None].repeat(2, axis=0)
    table = error_table(spec, projected, demos, groups, list(spec.primitive_names))
    assert table["mean_cm"][0] == pytest.approx(5.0)
    assert table["std_cm"][0] == pytest.approx(0.0, abs=1e-9)
    assert table["mean_cm"][1] == pytest.approx((5 + np.sqrt(52)) / 2)


@pytest.fixture(scope="module")
def trained(table_lift_train: Path, table_lift_test: Path, tmp_path_factory) -> dict[str, Path]:
    """A quickly trained ResInt Multi and planner (seconds): real checkpoints, poor models."""
    runs = tmp_path_factory.mktemp("runs")
    out = {}
    for name in ("resint_multi", "planner", "gru_gru"):
        out[name] = fit_tiny(name, table_lift_train, table_lift_test, runs, "table_lift", 3)
    return out


def test_expert_through_the_control_path_is_the_upper_bound(
    table_lift_test: Path, tmp_path: Path
) -> None:
    out = tmp_path / "expert"
    result = evaluate(EvaluationRequest(test_path=table_lift_test, out=out, command="test"))
    assert result["variant"] == "expert" and result["num_starts"] == 4
    assert result["success"]["open_loop"]["successes"] == 4
    assert result["success"]["replanned"] is None
    assert max(result["errors"]["mean_cm"]) == 0.0
    hands = result["errors_between_hands"]
    assert hands["names"] == result["errors"]["names"] and hands["group_by"] == "primitive"
    assert max(hands["mean_cm"]) == 0.0 and hands["all_mean_cm"] == 0.0
    assert json.loads((out / "evaluation.json").read_text()) == result
    arrays = DemoDataset(table_lift_test).load(("states", "sequence"))
    assert result["test_digest"] == data_digest(arrays.states, arrays.sequence)
    with np.load(out / "projections.npz") as npz:
        np.testing.assert_array_equal(npz["demo"], npz["mean"])
        assert npz["std"].shape == (4, 70, 21) and not npz["std"].any()


def test_the_data_digest_names_the_data_not_the_file() -> None:
    """Equal for equal demonstrations (whatever dtype holds them), different when one state or
    one primitive order differs: how data regenerated under the same path is told apart."""
    rng = np.random.default_rng(0)
    demos, sequence = rng.normal(size=(3, 5, 4)).astype(np.float32), np.array([0, 1, 0])
    digest = data_digest(demos, sequence)
    assert len(digest) == 16 and int(digest, 16) >= 0
    assert data_digest(demos.astype(np.float64), sequence.astype(np.int32)) == digest
    nudged = demos.copy()
    nudged[2, 4, 3] = np.nextafter(nudged[2, 4, 3], np.float32(np.inf))
    assert data_digest(nudged, sequence) != digest
    assert data_digest(demos, np.array([0, 1, 1])) != digest


def test_the_expert_on_several_primitive_orders_runs_each_demo_to_its_own_end(
    turn_demos: Path, tmp_path: Path
) -> None:
    out = tmp_path / "turn"
    result = evaluate(EvaluationRequest(test_path=turn_demos, out=out, command="test"))
    raw = DemoDataset(turn_demos).load()
    assert result["success"]["open_loop"]["successes"] == 6
    assert max(result["errors"]["mean_cm"]) == 0.0 and result["errors"]["all_mean_cm"] == 0.0
    turned = int((raw.sequence == 1).sum())
    assert result["primitive_orders"][1]["starts"] == turned and 0 < turned < 6
    for rollout, order in zip(result["rollouts"], raw.sequence):
        assert ("turn" in rollout["true_sequence"]) == (order == 1)
    with np.load(out / "projections.npz") as npz:
        np.testing.assert_array_equal(npz["true_primitive"], raw.primitive)
    projections = results.load_projections(out / "projections.npz")
    short = int(np.argmin(raw.sequence))
    assert projections.boundaries(short)[-1] == (58, 70, "retract"), "no padding run"


def test_hdr_il_evaluation_writes_everything(
    trained: dict[str, Path], table_lift_test: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "hdr_il"
    code = hdril(
        [
            "evaluate", "--task", "table_lift", "--ckpt", str(trained["resint_multi"]),
            "--planner", str(trained["planner"]), "--test", str(table_lift_test),
            "--samples", "3", "--gifs", "1", "--max-starts", "3", "--out", str(out),
        ]
    )  # fmt: skip
    assert code == 0
    result = json.loads((out / "evaluation.json").read_text())
    assert result["label"] == "HDR-IL" and result["uses_planner"]
    assert result["num_starts"] == 3 and len(result["rollouts"]) == 3
    open_loop = result["success"]["open_loop"]
    assert open_loop["successes"] == sum(r["success"] for r in result["rollouts"])
    replanned = result["success"]["replanned"]
    assert replanned["successes"] == sum(r["replanned_success"] for r in result["rollouts"])
    assert 0.0 <= result["planner_accuracy"] <= 1.0
    assert np.array(result["planner_confusion"]["matrix"]).shape == (7, 7)
    assert result["errors"]["names"] == ["grasp", "move", "lift", "extend", "place", "retract"]
    assert all(v > 0 for v in result["errors"]["mean_cm"])
    # the hands' offset error, recomputed from the written projections by hand
    with np.load(out / "projections.npz") as npz:
        d, m, names = npz["demo"], npz["mean"], list(npz["feature_names"])
    right = [names.index(f"right_gripper.{c}") for c in "xyz"]
    left = [names.index(f"left_gripper.{c}") for c in "xyz"]
    offset = (m[:, 1:, right] - m[:, 1:, left]) - (d[:, 1:, right] - d[:, 1:, left])
    by_hand = np.linalg.norm(offset.astype(np.float64), axis=-1).mean() * 100
    hands = result["errors_between_hands"]
    assert hands["all_mean_cm"] == pytest.approx(by_hand, rel=1e-5) and by_hand > 0
    assert results.load_run(out).hand_errors.all_mean_cm == hands["all_mean_cm"]
    gif = out / result["rollouts"][0]["gif"]
    assert gif.is_file() and gif.stat().st_size > 1000
    with np.load(out / "projections.npz") as npz:
        assert npz["mean"].shape == (3, 70, 21) and (npz["std"][:, 1:] > 0).any()
    table = (out / "evaluation.md").read_text()
    assert "| HDR-IL |" in table and "success (re-planned)" in table
    assert "Error between the hands per primitive" in table
    assert "HDR-IL" in capsys.readouterr().out
    # the same command again refuses to overwrite the finished evaluation
    with pytest.raises(HdrilError, match="already holds an evaluation"):
        evaluate(
            EvaluationRequest(test_path=table_lift_test, out=out, checkpoint=trained["gru_gru"])
        )


def test_same_seed_same_evaluation(
    trained: dict[str, Path], table_lift_test: Path, tmp_path: Path
) -> None:
    runs = []
    for k in range(2):
        request = EvaluationRequest(
            test_path=table_lift_test,
            out=tmp_path / str(k),
            checkpoint=trained["resint_multi"],
            samples=2,
            max_starts=2,
            replan=False,
        )
        evaluate(request)
        with np.load(tmp_path / str(k) / "projections.npz") as npz:
            runs.append(npz["mean"])
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--expert", "--ckpt", "x.ckpt"], "either --ckpt"),
        (["--ckpt", "missing.ckpt"], "no such checkpoint"),
        (["--expert"], "--expert needs --out"),
    ],
)
def test_bad_arguments_are_named(
    args: list[str], message: str, table_lift_test: Path, capsys
) -> None:
    assert hdril(["evaluate", "--test", str(table_lift_test), *args]) == 2
    assert message in capsys.readouterr().err


def test_wrong_kinds_of_checkpoint_are_named(
    trained: dict[str, Path], table_lift_test: Path, tmp_path: Path
) -> None:
    with pytest.raises(HdrilError, match="not a dynamics model"):
        evaluate(EvaluationRequest(table_lift_test, tmp_path / "a", checkpoint=trained["planner"]))
    with pytest.raises(HdrilError, match="needs a Multi model"):
        evaluate(
            EvaluationRequest(
                table_lift_test,
                tmp_path / "b",
                checkpoint=trained["gru_gru"],
                planner=trained["planner"],
            )
        )
    with pytest.raises(HdrilError, match="peg_in_hole"):
        evaluate(EvaluationRequest(table_lift_test, tmp_path / "c", task="peg_in_hole"))
    without_planner = EvaluationRequest(
        table_lift_test, tmp_path / "d", checkpoint=trained["gru_gru"], planner_orders="declared"
    )
    with pytest.raises(HdrilError, match="constrains a planner: pass --planner"):
        without_planner.check()
    with pytest.raises(HdrilError, match="--planner-orders must be one of"):
        EvaluationRequest(table_lift_test, tmp_path / "e", planner_orders="any").check()  # type: ignore[arg-type]
    assert not (tmp_path / "a").exists()  # nothing written for a refused evaluation


def test_nan_checkpoint_weights_are_reported(
    trained: dict[str, Path], table_lift_test: Path, tmp_path: Path
) -> None:
    ckpt = torch.load(trained["gru_gru"], weights_only=True)
    key = next(k for k in ckpt["state_dict"] if k.endswith("weight"))
    ckpt["state_dict"][key] = torch.full_like(ckpt["state_dict"][key], float("nan"))
    broken = tmp_path / "broken.ckpt"
    torch.save(ckpt, broken)
    with pytest.raises(HdrilError, match="NaN"):
        evaluate(EvaluationRequest(table_lift_test, tmp_path / "nan", checkpoint=broken))


def test_default_labels_come_from_the_catalogue() -> None:
    def model(variant: str) -> object:  # a stand-in: only its class's variant is read
        return type("Model", (), {"variant": variant})()

    planner = model("planner")
    assert default_label(None, None) == "expert"
    assert default_label(model("gru_gru_multi"), None) == "GRU-GRU Multi"  # type: ignore[arg-type]
    assert default_label(model("resint_multi"), planner) == "HDR-IL"  # type: ignore[arg-type]
    assert default_label(model("res_multi"), planner) == "Res Multi + planner"  # type: ignore[arg-type]
    assert default_label(model("mine"), None) == "mine"  # type: ignore[arg-type]


def test_progress_is_reported_per_stage_and_nan_test_data_is_refused(
    table_lift_test: Path, tmp_path: Path
) -> None:
    import h5py

    from hdril.data.reader import DemoDataset
    from hdril.errors import DatasetError

    seen: list[tuple[str, int, int]] = []
    request = EvaluationRequest(table_lift_test, tmp_path / "ev", max_starts=2)
    evaluate(request, progress=lambda stage, done, total: seen.append((stage, done, total)))
    assert seen == [("open loop", 1, 2), ("open loop", 2, 2)]
    bad = tmp_path / "nan.h5"
    bad.write_bytes(table_lift_test.read_bytes())
    with h5py.File(bad, "r+") as f:
        f["demos/parameters"][0, 1] = float("nan")
    index = int(DemoDataset(bad).load().index[0])
    with pytest.raises(DatasetError, match=rf"non-finite parameters in demos \[{index}\]"):
        evaluate(EvaluationRequest(bad, tmp_path / "ev2"))
    assert not (tmp_path / "ev2").exists()


def test_pushed_evaluations_record_each_push_and_say_so_in_the_label(
    tmp_path: Path, table_lift_test: Path
) -> None:
    from tests.conftest import make_dataset

    wide = make_dataset(tmp_path / "wide.h5", "table_lift_wide", "test", 3)
    out = tmp_path / "pushed"
    result = evaluate(EvaluationRequest(test_path=wide, out=out, pushes=4, command="test"))
    again = evaluate(EvaluationRequest(test_path=wide, out=tmp_path / "again", pushes=4))
    assert result["label"] == "expert (pushed)"
    assert result["pushes"]["seed"] == 4 and result["pushes"]["rule"]["entity"] == "platform"
    pushes = [r["push"] for r in result["rollouts"]]
    assert pushes == [r["push"] for r in again["rollouts"]]
    assert len({(p["tick"], p["dx"]) for p in pushes}) == 3
    from hdril.eval.results import load_run

    assert load_run(out).push_seed == 4
    plain = evaluate(EvaluationRequest(test_path=wide, out=tmp_path / "plain"))
    assert plain["pushes"] is None and "push" not in plain["rollouts"][0]
    assert load_run(tmp_path / "plain").push_seed is None
    with pytest.raises(HdrilError, match="declares no pushes"):
        evaluate(EvaluationRequest(test_path=table_lift_test, out=tmp_path / "x", pushes=0))
    with pytest.raises(HdrilError, match="--pushes must be"):
        evaluate(EvaluationRequest(test_path=wide, out=tmp_path / "y", pushes=-1))


def test_repeated_executions_record_each_start_s_outcomes_and_their_mean(
    trained: dict[str, Path], table_lift_test: Path, tmp_path: Path, monkeypatch
) -> None:
    """``--executions 3``: the first execution is the single one, the others are jittered with
    their own seeds (open loop and re-planned), and the summary is their mean."""
    from hdril.control import parallel
    from hdril.eval import closed_loop

    seen_open, seen_replanned = [], []
    rollout, replan_rollout = parallel._rollout, closed_loop.replan_rollout

    def spy_rollout(executor, job, push=None, jitter=None):
        seen_open.append(None if jitter is None else jitter.seed)
        return rollout(executor, job, push, jitter)

    def spy_replan(executor, projector, job):
        seen_replanned.append(None if job.jitter is None else job.jitter.seed)
        return replan_rollout(executor, projector, job)

    monkeypatch.setattr(parallel, "_rollout", spy_rollout)
    monkeypatch.setattr(closed_loop, "replan_rollout", spy_replan)
    ckpt, planner = trained["resint_multi"], trained["planner"]
    common = dict(test_path=table_lift_test, checkpoint=ckpt, planner=planner, samples=2)
    once = evaluate(EvaluationRequest(out=tmp_path / "once", max_starts=2, **common))
    assert once["repeated"] is None and "executions" not in once["rollouts"][0]
    assert seen_open == [None, None] and seen_replanned == [None, None]
    seen_open.clear(), seen_replanned.clear()
    out = tmp_path / "thrice"
    result = evaluate(EvaluationRequest(out=out, max_starts=2, executions=3, **common))
    # 2 starts as predicted, then 2 x 2 jittered, each with a seed of its own
    assert (
        seen_open[:2] == [None, None] and len(set(seen_open[2:])) == 4 and None not in seen_open[2:]
    )
    assert seen_replanned[:2] == [None, None] and len(set(seen_replanned[2:])) == 4
    for single, repeated in zip(once["rollouts"], result["rollouts"]):
        assert len(repeated["executions"]) == len(repeated["replanned_executions"]) == 3
        assert repeated["executions"][0] == single["success"] == repeated["success"]
        assert repeated["replanned_executions"][0] == single["replanned_success"]
    for mode, key in (("open_loop", "executions"), ("replanned", "replanned_executions")):
        summary = result["repeated"][mode]
        outcomes = [r[key] for r in result["rollouts"]]
        assert summary["successes"] == sum(map(sum, outcomes))
        assert summary["executions"] == 3 and summary["starts"] == 2
        assert summary["unsettled"] == sum(len(set(o)) > 1 for o in outcomes)
        assert summary["jitter_m"] == 1e-6
    run = results.load_run(out)
    assert run.repeated_open_loop.successes == result["repeated"]["open_loop"]["successes"]
    assert run.rollouts[0].executions == tuple(result["rollouts"][0]["executions"])
    assert results.load_run(tmp_path / "once").repeated_open_loop is None
    assert "Success over repeated executions" in (out / "evaluation.md").read_text()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"executions": 0}, "--executions must be between 1 and 1000"),
        ({"jitter_m": 0.0}, r"--jitter must be a number of metres in \(0, 0.001\]"),
        ({"jitter_m": float("nan")}, "--jitter must be"),
        ({"jitter_m": 0.01}, "a disturbance is a push"),
    ],
)
def test_bad_repeated_execution_settings_are_named(
    changes: dict, message: str, table_lift_test: Path, tmp_path: Path
) -> None:
    request = EvaluationRequest(test_path=table_lift_test, out=tmp_path / "x", **changes)
    with pytest.raises(HdrilError, match=message):
        evaluate(request)
    assert not (tmp_path / "x").exists()
