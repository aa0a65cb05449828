"""Closed-form baselines: each fit against its formula, checkpoints, configs and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models import baselines as B
from hdril.models.loading import load_checkpoint
from hdril.models.metrics import tick_error_cm
from hdril.training import main as lightning

ROOT = Path(__file__).resolve().parents[2]
BASELINE_CONFIGS = sorted(
    p
    for p in (ROOT / "conf/table_lift").glob("*.yaml")
    if p.stem.removesuffix("_multi") in B.BASELINES
)
QUIET = ["--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false"]


def _spec(path: Path, windows: str = "demo") -> dict:
    return DemoDataModule(path, windows=windows).spec_dict  # type: ignore[arg-type]


def _random_demos(n: int, spec: dict, seed: int) -> np.ndarray:
    t, f = sum(spec["primitive_ticks"]), len(spec["feature_names"])
    return np.random.default_rng(seed).normal(0.0, 0.05, (n, t, f))


# -- average ---------------------------------------------------------------------------------------
def test_average_predicts_the_training_mean_for_every_start(synthetic_short: Path) -> None:
    spec = _spec(synthetic_short)
    train, val = _random_demos(6, spec, 0), _random_demos(2, spec, 1)
    model = B.AverageTrajectory(data=spec).eval()
    model.fit_arrays(train, val)
    test = _random_demos(3, spec, 2)
    pred = model.rollout(torch.as_tensor(test[:, :1], dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(pred, np.broadcast_to(train[:, 1:].mean(0), pred.shape), atol=1e-6)
    multi = B.AverageTrajectoryMulti(data=_spec(synthetic_short, "primitive")).eval()
    multi.fit_arrays(train, val)
    pred = multi.rollout(torch.as_tensor(test[:, :1], dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(pred, np.broadcast_to(train[:, 1:].mean(0), pred.shape), atol=1e-6)


# -- nearest neighbour -----------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [B.NearestDemo, B.NearestDemoMulti])
def test_nearest_on_a_training_start_replays_that_demo(cls: type, synthetic_short: Path) -> None:
    spec = _spec(synthetic_short, "primitive" if cls.per_primitive else "demo")
    train = _random_demos(8, spec, 0)
    model = cls(data=spec).eval()
    model.fit_arrays(train, train[:0], train_index=np.arange(100, 108))
    pred = model.rollout(torch.as_tensor(train[:, :1], dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(pred, train[:, 1:], atol=1e-6)
    assert model.nets[0].demo_index.tolist() == list(range(100, 108))


def test_nearest_measures_distance_in_normalised_units() -> None:
    # one feature in metres varies by 0.01, another by 1.0: raw L2 would be decided by the second
    seeds = np.array([[[0.0, 0.0]], [[1.0, 1.0]]])
    assert B.nearest_rows(seeds, np.array([[[0.9, 0.2]]])).tolist() == [1]
    assert B.nearest_rows(seeds, np.array([[[0.2, 0.1]]])).tolist() == [0]


# -- ridge -----------------------------------------------------------------------------------------
def test_ridge_without_regularisation_matches_lstsq() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(40, 6)), rng.normal(size=(40, 5))
    (solution,) = B.ridge_path(x, y, [0.0])
    design = np.hstack([x, np.ones((40, 1))])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    np.testing.assert_allclose(solution.weight, coef[:-1], atol=1e-10)
    np.testing.assert_allclose(solution.bias, coef[-1], atol=1e-10)


def test_ridge_matches_the_normal_equations_with_an_unpenalised_bias() -> None:
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(30, 4)), rng.normal(size=(30, 3))
    lam = 2.5
    (solution,) = B.ridge_path(x, y, [lam])
    xc, yc = x - x.mean(0), y - y.mean(0)
    weight = np.linalg.solve(xc.T @ xc + lam * np.eye(4), xc.T @ yc)
    np.testing.assert_allclose(solution.weight, weight, atol=1e-10)
    np.testing.assert_allclose(solution.bias, y.mean(0) - x.mean(0) @ weight, atol=1e-10)
    # a constant feature gets no weight instead of a singular solve
    (flat,) = B.ridge_path(np.hstack([x, np.ones((30, 1))]), y, [0.0])
    assert np.all(flat.weight[-1] == 0.0)


def test_ridge_module_with_zero_lambda_is_least_squares_in_normalised_units(
    synthetic_short: Path,
) -> None:
    spec = _spec(synthetic_short)
    train, test = _random_demos(60, spec, 5), _random_demos(4, spec, 6)
    model = B.RidgeTrajectory(data=spec, lambdas=[0.0]).eval()
    model.fit_arrays(train, train[:0])
    norm = lambda a: (a - np.array(spec["norm_mean"])) / np.array(spec["norm_std"])  # noqa: E731
    x, y = norm(train)[:, 0], norm(train)[:, 1:].reshape(60, -1)
    coef, *_ = np.linalg.lstsq(np.hstack([x, np.ones((60, 1))]), y, rcond=None)
    want = (np.hstack([norm(test)[:, 0], np.ones((4, 1))]) @ coef).reshape(4, -1, x.shape[1])
    want = want * np.array(spec["norm_std"]) + np.array(spec["norm_mean"])
    pred = model.rollout(torch.as_tensor(test[:, :1], dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(pred, want, atol=2e-5)


def test_ridge_chooses_lambda_on_validation_and_records_the_grid(synthetic_short: Path) -> None:
    spec = _spec(synthetic_short)
    rng = np.random.default_rng(7)
    # the trajectory is a noisy linear function of the start: little regularisation wins
    starts = rng.normal(0, 0.05, (40, 1, 21))
    demos = starts + 0.5 * starts * np.linspace(0, 1, 12)[None, :, None]
    demos += rng.normal(0, 1e-4, demos.shape)
    grid = [1e4, 1e-3, 1e2]
    model = B.RidgeTrajectory(data=spec, lambdas=grid)
    model.fit_arrays(demos[:30], demos[30:])
    report = model.fit_report()["all"]
    assert report["lambdas"] == grid and report["chosen_lambda"] == 1e-3
    errors = report["val_err_cm"]
    assert len(errors) == 3 and errors[1] == min(errors)
    # each recorded error is what that lambda's fit scores on the validation demos
    one = B.RidgeTrajectory(data=spec, lambdas=[1e4]).eval()
    one.fit_arrays(demos[:30], demos[30:31])
    val = torch.as_tensor(demos[30:], dtype=torch.float32)
    direct = tick_error_cm(one.rollout(val[:, :1]), val[:, 1:], one.position_indices).mean()
    assert errors[0] == pytest.approx(float(direct), rel=1e-4)


def test_ridge_multi_chooses_per_primitive(synthetic_short: Path) -> None:
    spec = _spec(synthetic_short, "primitive")
    model = B.RidgeTrajectoryMulti(data=spec, lambdas=[0.0, 1.0])
    model.fit_arrays(_random_demos(30, spec, 0), _random_demos(5, spec, 1))
    assert list(model.fit_report()) == list(spec["primitive_names"])
    assert [net.steps for net in model.nets] == [3, 4, 4]


# -- Lightning: fit, checkpoints, every config -----------------------------------------------------
@pytest.mark.parametrize("config", BASELINE_CONFIGS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_baseline_config_fits_and_loads(
    config: Path, table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    args = [
        "fit", "-c", str(config), *QUIET, "--run_root", str(tmp_path),
        "--data.train_path", str(table_lift_train), "--data.test_path", str(table_lift_test),
    ]  # fmt: skip
    assert lightning(args) == 0
    run = tmp_path / "table_lift" / config.stem / "seed0"
    model = load_checkpoint(run / "checkpoints" / "best.ckpt")
    assert isinstance(model, B.TrajectoryBaseline)
    assert model.variant == config.stem
    assert all(bool(net.fitted) for net in model.nets)
    # the same fit as by hand, from the same training split
    dm = DemoDataModule(table_lift_train, windows=model.spec.windows)
    dm.setup("fit")
    by_hand = type(model)(data=dm.spec_dict)
    by_hand.fit_arrays(dm.train_set.states.double().numpy(), dm.val_set.states.double().numpy())
    observed = dm.val_set.states[:, :1]
    torch.testing.assert_close(model.rollout(observed), by_hand.eval().rollout(observed))
    assert (run / "metrics.csv").read_text().count("val/err_cm/all") == 1


def test_peg_in_hole_baseline_configs_differ_only_in_task() -> None:
    assert len(BASELINE_CONFIGS) == 2 * len(B.BASELINES)
    for config in BASELINE_CONFIGS:
        peg = ROOT / "conf/peg_in_hole" / config.name
        assert peg.read_text() == config.read_text().replace("table_lift", "peg_in_hole")


def test_average_config_writes_the_closed_form_test_error(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    config = ROOT / "conf/table_lift/average.yaml"
    common = [
        "-c", str(config), *QUIET, "--run_root", str(tmp_path),
        "--data.train_path", str(table_lift_train), "--data.test_path", str(table_lift_test),
    ]  # fmt: skip
    assert lightning(["fit", *common]) == 0
    assert lightning(["test", *common, "--ckpt_path", "best"]) == 0
    metrics = (tmp_path / "table_lift/average/seed0/test/metrics.csv").read_text().splitlines()
    row = dict(zip(metrics[0].split(","), metrics[1].split(",")))
    dm = DemoDataModule(table_lift_train, table_lift_test)
    dm.setup("fit")
    dm.setup("test")
    mean = dm.train_set.states.double().mean(0)[1:]
    test = dm.test_set.states.double()[:, 1:]
    want = tick_error_cm(mean.expand_as(test), test, dm.spec.position_indices()).mean()
    assert float(row["test/err_cm/all"]) == pytest.approx(float(want), abs=1e-3)


# -- bad input -------------------------------------------------------------------------------------
def test_bad_input_is_named(synthetic_short: Path) -> None:
    spec = _spec(synthetic_short)
    with pytest.raises(HdrilError, match=r"set data\.windows: primitive"):
        B.NearestDemoMulti(data=spec)
    with pytest.raises(HdrilError, match="'data'"):
        B.AverageTrajectory()
    with pytest.raises(HdrilError, match="lambdas must be finite and >= 0"):
        B.RidgeTrajectory(data=spec, lambdas=[-1.0])
    with pytest.raises(HdrilError, match="at least one value"):
        B.RidgeTrajectory(data=spec, lambdas=[])
    model = B.RidgeTrajectory(data=spec)
    with pytest.raises(HdrilError, match="not fitted yet"):
        model.rollout(torch.zeros(1, 1, 21))
    demos = _random_demos(4, spec, 0)
    with pytest.raises(HdrilError, match="needs validation demos"):
        model.fit_arrays(demos, demos[:0])
    broken = demos.copy()
    broken[0, 3, 2] = np.nan
    with pytest.raises(HdrilError, match="training demos hold NaN"):
        B.AverageTrajectory(data=spec).fit_arrays(broken, demos[:1])
    with pytest.raises(HdrilError, match=r"must be \(n, 12, 21\)"):
        B.AverageTrajectory(data=spec).fit_arrays(demos[:, :5], demos[:1])


def test_peg_in_hole_layout_fits_per_primitive(synthetic_peg: Path) -> None:
    spec = _spec(synthetic_peg, "primitive")
    train, val = _random_demos(40, spec, 0), _random_demos(4, spec, 1)
    model = B.RidgeTrajectoryMulti(data=spec).eval()
    model.fit_arrays(train, val)
    assert len(model.nets) == 13 and len(model.fit_report()) == 13
    pred = model.rollout(torch.as_tensor(val[:, :1], dtype=torch.float32))
    assert pred.shape == (4, 129, 28) and torch.isfinite(pred).all()
