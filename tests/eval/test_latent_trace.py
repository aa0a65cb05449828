"""Latent trace: the signal's formulas, a recipe's fresh model, and the traced training loop."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.errors import HdrilError
from hdril.eval.latent_trace import (
    latent_signal,
    load_demos,
    model_from_recipe,
    probe,
    trace_training,
)
from tests.conftest import fit_tiny

ROOT = Path(__file__).resolve().parents[2]


def test_the_latent_signal_follows_its_closed_form() -> None:
    # two dimensions; over the four starts the means' population s.d. is 1 and 2
    mean = torch.tensor([[1.0, 2.0], [-1.0, -2.0], [1.0, 2.0], [-1.0, -2.0]])
    std = torch.full((4, 2), 0.5)
    signal = latent_signal(mean, std)
    assert signal.between_sd == pytest.approx(1.5)
    assert signal.std == pytest.approx(0.5)
    assert signal.snr == pytest.approx(3.0)
    assert signal.mean_norm == pytest.approx(5**0.5)
    constant = latent_signal(torch.ones(3, 2), torch.ones(3, 2))
    assert constant.between_sd == 0.0 and constant.snr == 0.0


@pytest.mark.parametrize(
    ("mean", "std"),
    [
        (torch.zeros(1, 2), torch.ones(1, 2)),
        (torch.zeros(3, 2), torch.ones(3, 3)),
        (torch.zeros(3), torch.ones(3)),
    ],
)
def test_a_latent_of_the_wrong_shape_is_refused(mean: torch.Tensor, std: torch.Tensor) -> None:
    with pytest.raises(HdrilError, match=r"same \(starts, latent\) shape with two or more"):
        latent_signal(mean, std)


@pytest.fixture(scope="module")
def recipe(table_lift_train: Path, table_lift_test: Path, tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    return fit_tiny("gru_gru", table_lift_train, table_lift_test, runs, "table_lift", 1)


def test_a_recipe_gives_a_fresh_seeded_model_with_its_overrides(recipe: Path) -> None:
    before = torch.random.get_rng_state()
    a = model_from_recipe(recipe, seed=3)
    assert torch.equal(torch.random.get_rng_state(), before)  # the global generator untouched
    b = model_from_recipe(recipe, seed=3)
    c = model_from_recipe(recipe, seed=4)
    trained = torch.load(recipe, map_location="cpu", weights_only=True)["state_dict"]
    name = "nets.0.decoder.gru.weight_hh_l0"
    pa, pb, pc = (dict(m.named_parameters())[name] for m in (a, b, c))
    assert torch.equal(pa, pb) and not torch.equal(pa, pc)
    assert not torch.equal(pa, trained[name])  # initialised, not the trained weights
    assert a.hparams.hidden_size == 16  # the recipe's value
    assert model_from_recipe(recipe, {"kl_weight": 0.25}).hparams.kl_weight == 0.25
    halved = model_from_recipe(recipe, init_scale={name: 0.5}, seed=3)
    assert torch.allclose(dict(halved.named_parameters())[name], 0.5 * pa)
    with pytest.raises(HdrilError, match=r"no option 'no_such_option'"):
        model_from_recipe(recipe, {"no_such_option": 1})
    with pytest.raises(HdrilError, match=r"no parameter 'nets.0.nothing'"):
        model_from_recipe(recipe, init_scale={"nets.0.nothing": 2.0})


def test_per_primitive_models_and_baselines_are_refused(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    multi = fit_tiny("gru_gru_multi", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    with pytest.raises(HdrilError, match=r"not a single dynamics model"):
        model_from_recipe(multi)


def test_the_trace_probes_on_schedule_trains_and_repeats_from_its_seed(
    recipe: Path, table_lift_train: Path, table_lift_test: Path
) -> None:
    (train, _), (test, labels) = load_demos(table_lift_train), load_demos(table_lift_test)
    model = model_from_recipe(recipe, seed=0)
    start = {n: p.detach().clone() for n, p in model.named_parameters()}
    first = probe(model, test, labels)
    records = trace_training(
        model, train, test, steps=7, every=3, batch_size=4, seed=1, probe_primitive=labels
    )
    assert [r["step"] for r in records] == [0, 3, 6, 7]
    assert np.isnan(records[0]["loss"]) and all(np.isfinite(r["loss"]) for r in records[1:])
    assert records[0] == {"step": 0, "loss": records[0]["loss"]} | first
    primitives = ("grasp", "move", "lift", "extend", "place", "retract")
    assert set(records[1]) == {"step", "loss", "err_cm", "between_sd", "std", "snr",
                               "mean_norm"} | {f"err_cm/{p}" for p in primitives}  # fmt: skip
    ticks = labels[:, model.spec.observed :]
    share = torch.stack([(ticks == p).sum() for p in range(6)]).double() / ticks.numel()
    by_primitive = torch.tensor([records[1][f"err_cm/{p}"] for p in primitives]).double()
    assert float((share * by_primitive).sum()) == pytest.approx(records[1]["err_cm"], rel=1e-5)
    moved = [n for n, p in model.named_parameters() if not torch.equal(p, start[n])]
    assert moved == list(start)  # every parameter trained (the latent's sampling included)
    again = trace_training(
        model_from_recipe(recipe, seed=0), train, test, 7, 3, 4, seed=1, probe_primitive=labels
    )
    assert json.dumps(again) == json.dumps(records)  # the same seed, the same trace
    other = trace_training(model_from_recipe(recipe, seed=0), train, test, 7, 3, 4, seed=2)
    assert other[-1]["loss"] != records[-1]["loss"]  # other batches and noise
    mean_only = trace_training(
        model_from_recipe(recipe, seed=0), train, test, 7, 3, 4, sample=False, seed=1
    )
    assert mean_only[1]["loss"] != records[1]["loss"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"steps": 0}, r"steps \(0\)"), ({"every": 0}, r"every \(0\)"),
     ({"batch_size": 10_000}, r"batch size \(10000\)"), ({"clip": 0.0}, r"clipping norm")],
)  # fmt: skip
def test_bad_trace_arguments_are_named(
    recipe: Path, table_lift_test: Path, kwargs: dict, message: str
) -> None:
    test, _ = load_demos(table_lift_test)
    options = {"steps": 2, "every": 1, "batch_size": 2} | kwargs
    with pytest.raises(HdrilError, match=message):
        trace_training(model_from_recipe(recipe), test, test, **options)


def test_demos_of_another_task_are_refused(
    recipe: Path, table_lift_test: Path, synthetic_peg: Path
) -> None:
    test, _ = load_demos(table_lift_test)
    peg, _ = load_demos(synthetic_peg)
    model = model_from_recipe(recipe)
    with pytest.raises(HdrilError, match=r"probe demos of shape \(\d+, 130, 28\).* 70 ticks x 21"):
        probe(model, peg)
    with pytest.raises(HdrilError, match=r"training demos of shape \(\d+, 130, 28\)"):
        trace_training(model, peg, test, steps=1, batch_size=2)


def test_a_diverging_trace_stops_with_the_step(recipe: Path, table_lift_test: Path) -> None:
    test, _ = load_demos(table_lift_test)
    model = model_from_recipe(recipe)
    with torch.no_grad():
        model.norm_std.fill_(float("nan"))  # every normalised window is NaN
    with pytest.raises(HdrilError, match=r"the loss is nan at step 1"):
        trace_training(model, test, test, steps=2, every=1, batch_size=2)


def test_the_docs_script_writes_its_trace(
    recipe: Path, table_lift_train: Path, table_lift_test: Path, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = tmp_path / "trace.json"
    argv = ["latent_trace.py", str(table_lift_train), str(table_lift_test), str(recipe),
            "--steps", "2", "--every", "1", "--batch-size", "4", "--set", "kl_weight=0.5",
            "--no-sample", "--out", str(out)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    threads = torch.get_num_threads()
    try:
        runpy.run_path(str(ROOT / "docs/results/latent_trace.py"), run_name="__main__")
    finally:
        torch.set_num_threads(threads)
    record = json.loads(out.read_text())
    assert [r["step"] for r in record["records"]] == [0, 1, 2]
    assert record["set"] == {"kl_weight": 0.5} and record["sample"] is False
    assert capsys.readouterr().out.count("step ") == 3
    table = tmp_path / "table.md"
    comparison = tmp_path / "comparison.json"
    baseline = {
        "errors_cm": {"grasp": {"mean": 17.8}, "move": {"mean": 12.1}},
        "all_cm": {"mean": 5.4},
    }
    rows_of = [{"row": b, "label": b.title()} | baseline for b in ("average", "nearest", "ridge")]
    comparison.write_text(json.dumps({"over_seeds": rows_of}))
    monkeypatch.setattr(sys, "argv", ["t", f"a={out}", "--at", "0", "2", "--out", str(table),
                                      "--baselines", str(comparison)])  # fmt: skip
    runpy.run_path(str(ROOT / "docs/results/latent_trace_table.py"), run_name="__main__")
    text = table.read_text()
    assert "| Ridge (closed form) | — | — | 17.80 | 12.10 | 5.40 |" in text
    assert "Training seed of each trace (initialisation, batches, latent noise): a 0." in text
    rows = [line for line in text.splitlines() if line.startswith("| a |")]
    assert len(rows) == 2 and "kl_weight=0.5; latent mean, no sampling | 2 |" in rows[1]
    last = record["records"][-1]
    assert f"| {last['err_cm/grasp']:.2f} | {last['err_cm/move']:.2f} |" in rows[1]
    monkeypatch.setattr(sys, "argv", ["t", f"a={out}", "--at", "5"])
    with pytest.raises(SystemExit, match=r"a: no probe at step\(s\) \[5\]"):
        runpy.run_path(str(ROOT / "docs/results/latent_trace_table.py"), run_name="__main__")
    monkeypatch.setattr(sys, "argv", [*argv[:4], "--steps", "1", "--scale", "a.weight=half"])
    with pytest.raises(SystemExit, match=r"--scale 'a.weight=half': 'half' is not a valid value"):
        runpy.run_path(str(ROOT / "docs/results/latent_trace.py"), run_name="__main__")
    monkeypatch.setattr(sys, "argv", [*argv[:4], "--steps", "1", "--set", "kl_weight"])
    with pytest.raises(SystemExit, match=r"--set 'kl_weight': expected NAME=VALUE"):
        runpy.run_path(str(ROOT / "docs/results/latent_trace.py"), run_name="__main__")


def test_the_table_counts_the_latent_as_escaped_only_when_it_stays_so() -> None:
    escape_step = runpy.run_path(str(ROOT / "docs/results/latent_trace_table.py"))["escape_step"]
    trace = [{"step": s, "snr": r} for s, r in [(0, 0.05), (25, 0.7), (50, 0.1), (75, 0.4)]]
    assert escape_step(trace) == "75"  # the early excursion at step 25 does not count
    assert escape_step(trace[:3]) == "never"
    assert escape_step([{"step": 0, "snr": 0.3}]) == "0"
