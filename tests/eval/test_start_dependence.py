"""Start dependence: the variance-explained and spread formulas, and a real checkpoint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdril.errors import HdrilError
from hdril.eval.start_dependence import (
    common_ticks,
    spread,
    start_dependence,
    variation_explained,
)
from hdril.training import main as lightning
from tests.conftest import fit_tiny, make_dataset

NAMES = ("reach", "carry")


def demos(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Targets (6 starts, 10 ticks, 3 dims) and labels: reach on ticks 0-3, carry on 4-9."""
    rng = np.random.default_rng(seed)
    target = rng.normal(size=(6, 10, 3))
    primitive = np.repeat(np.array([[0] * 4 + [1] * 6]), 6, axis=0)
    return target, primitive


def test_the_test_demos_mean_explains_nothing_and_does_not_spread() -> None:
    target, primitive = demos()
    mean = np.broadcast_to(target.mean(axis=0), target.shape)
    out = variation_explained(mean, target, primitive, NAMES)
    for name in NAMES:
        assert out[f"r2/{name}"] == pytest.approx(0.0, abs=1e-12)
        assert out[f"spread/{name}"] == pytest.approx(0.0, abs=1e-12)


def test_a_perfect_prediction_explains_everything_with_the_demonstrated_spread() -> None:
    target, primitive = demos()
    out = variation_explained(target.copy(), target, primitive, NAMES)
    assert out == pytest.approx({"r2/reach": 1.0, "spread/reach": 1.0, "r2/carry": 1.0,
                                 "spread/carry": 1.0})  # fmt: skip


@pytest.mark.parametrize("scale", [0.0, 0.5, 2.0, -1.0])
def test_a_scaled_deviation_follows_the_closed_form(scale: float) -> None:
    """pred = mean + a (target - mean): R^2 = 1 - (1 - a)^2, spread = |a|."""
    target, primitive = demos(1)
    mean = target.mean(axis=0)
    pred = mean + scale * (target - mean)
    out = variation_explained(pred, target, primitive, NAMES)
    for name in NAMES:
        assert out[f"r2/{name}"] == pytest.approx(1 - (1 - scale) ** 2)
        assert out[f"spread/{name}"] == pytest.approx(abs(scale))


def test_an_offset_costs_r2_but_not_spread() -> None:
    target, primitive = demos(2)
    out = variation_explained(target + 1.0, target, primitive, NAMES)
    ticks = slice(0, 4)
    sse_mean = ((target[:, ticks] - target[:, ticks].mean(axis=0)) ** 2).sum()
    assert out["r2/reach"] == pytest.approx(1 - target[:, ticks].size / sse_mean)
    assert out["spread/reach"] == pytest.approx(1.0)
    assert spread(target + 1.0, target) == pytest.approx(1.0)


def test_primitives_without_a_shared_tick_or_variation_are_left_out() -> None:
    target, primitive = demos()
    primitive[0, 4:] = 0  # one demo never runs carry: no tick where every demo does
    target[:, :4] = 0.0  # reach identical for every start: nothing to explain
    assert variation_explained(target, target, primitive, NAMES) == {}


def test_common_ticks_are_those_every_demo_spends_in_the_primitive() -> None:
    primitive = np.array([[0, 0, 1, 1, 2], [0, 1, 1, 1, 1]])
    ticks = common_ticks(primitive, ("reach", "carry", "drop", "never"))
    assert set(ticks) == {"reach", "carry"}
    assert ticks["reach"].tolist() == [0]
    assert ticks["carry"].tolist() == [2, 3]


def test_mismatched_shapes_are_named() -> None:
    target, primitive = demos()
    with pytest.raises(HdrilError, match=r"do not match"):
        variation_explained(target[:, :9], target, primitive, NAMES)


def test_a_trained_single_model_is_measured_and_a_multi_model_refused(
    table_lift_train: Path, table_lift_test: Path, synthetic_peg: Path, tmp_path: Path
) -> None:
    single = fit_tiny("gru_gru", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    out = start_dependence(table_lift_test, single)
    primitives = ("grasp", "move", "lift", "extend", "place", "retract")
    assert set(out) == {f"{kind}/{p}" for kind in ("r2", "spread") for p in primitives} | {
        "latent_snr", "latent_std", "decoder_spread"
    }  # fmt: skip
    assert all(np.isfinite(v) for v in out.values())
    assert all(out[f"r2/{p}"] <= 1.0 for p in primitives)
    assert min(out["latent_snr"], out["latent_std"], out["decoder_spread"]) >= 0.0
    assert start_dependence(table_lift_test, single) == out  # deterministic
    assert start_dependence(table_lift_test, single, seed=1) != out  # the decoder's latents
    with pytest.raises(HdrilError, match=r"130 ticks x 28 features, but .* 70 x 21"):
        start_dependence(synthetic_peg, single)
    one = make_dataset(tmp_path / "one.h5", "table_lift", "test", 1)
    with pytest.raises(HdrilError, match=r"1 demo\(s\); variation between starts needs two"):
        start_dependence(one, single)

    conf = Path(__file__).resolve().parents[2] / "conf/table_lift/ridge.yaml"
    assert lightning(["fit", "-c", str(conf), "--run_root", str(tmp_path / "b"),
                      "--data.train_path", str(table_lift_train),
                      "--data.test_path", str(table_lift_test)]) == 0  # fmt: skip
    ridge = tmp_path / "b" / "table_lift" / "ridge" / "seed0" / "checkpoints" / "best.ckpt"
    baseline = start_dependence(table_lift_test, ridge)
    assert set(baseline) == {f"{kind}/{p}" for kind in ("r2", "spread") for p in primitives}
    assert all(np.isfinite(v) and v <= 1.0 for k, v in baseline.items() if k.startswith("r2/"))

    multi = fit_tiny("gru_gru_multi", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    with pytest.raises(HdrilError, match=r"not a single dynamics model"):
        start_dependence(table_lift_test, multi)
