"""Tick sensitivity: the error split, speeds and gains against known formulas, and a real fit."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from hdril.data.reader import open_dataset
from hdril.errors import HdrilError
from hdril.eval.start_dependence import common_ticks
from hdril.eval.tick_sensitivity import (
    Decoding,
    error_split,
    field_rates,
    latent_gain,
    tick_sensitivity,
    tick_speed,
    weight_gain,
)
from hdril.models.loading import load_checkpoint
from hdril.training import main as lightning
from tests.conftest import fit_tiny, make_dataset


def test_the_split_sums_to_the_mean_squared_error() -> None:
    rng = np.random.default_rng(0)
    pred, target = rng.normal(size=(7, 5, 3)), rng.normal(size=(7, 5, 3))
    bias, start = error_split(pred, target)
    mse = ((pred - target) ** 2).sum(axis=-1).mean()
    assert bias**2 + start**2 == pytest.approx(mse)
    assert min(bias, start) > 0


def test_an_offset_is_all_bias_and_a_centred_error_all_start() -> None:
    rng = np.random.default_rng(1)
    target = rng.normal(size=(4, 6, 3))
    offset = np.array([3.0, 0.0, 4.0])
    assert error_split(target + offset, target) == pytest.approx((5.0, 0.0), abs=1e-12)
    noise = rng.normal(size=target.shape)
    noise -= noise.mean(axis=0)
    bias, start = error_split(target + noise, target)
    assert bias == pytest.approx(0.0, abs=1e-12)
    assert start == pytest.approx(float(np.sqrt((noise**2).sum(axis=-1).mean())))
    with pytest.raises(HdrilError, match=r"two or more starts"):
        error_split(target[:1], target[:1])
    with pytest.raises(HdrilError, match=r"the same"):
        error_split(target[:, :5], target)


def test_a_uniform_motion_has_its_speed_from_the_tick_before() -> None:
    before = np.zeros((2, 3))
    step = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])  # speeds 5 and 2: mean 3.5
    positions = before[:, None] + step[:, None] * np.arange(1, 5)[None, :, None]
    assert tick_speed(positions, before) == pytest.approx(np.full(4, 3.5))


def test_the_latent_gain_of_a_scaled_identity_is_the_scale() -> None:
    z = torch.randn(5, 4, generator=torch.Generator().manual_seed(0))

    def decode(latent: torch.Tensor) -> torch.Tensor:  # 3 ticks: 1x, 2x, 7x the latent
        return latent[:, None, :] * torch.tensor([1.0, 2.0, 7.0])[None, :, None]

    gain = latent_gain(decode, z, 1e-3, 4, torch.Generator().manual_seed(1))
    assert gain.numpy() == pytest.approx([1.0, 2.0, 7.0], rel=1e-4)


def test_the_weight_gain_of_a_linear_map_follows_its_norm_and_leaves_it_unchanged() -> None:
    """One weight w, no bias: a relative step eps moves w z by eps |w| |z|."""
    linear = nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        linear.weight.fill_(-2.0)
    z = torch.tensor([[3.0], [-1.0]])

    def decode(latent: torch.Tensor) -> torch.Tensor:
        return linear(latent)[:, None, :]

    gain = weight_gain(decode, linear, z, 1e-2, 3, torch.Generator().manual_seed(0))
    assert gain.numpy() == pytest.approx([2.0 * (3.0 + 1.0) / 2], rel=1e-5)
    assert linear.weight.item() == -2.0


def test_field_rates_are_the_fields_magnitudes_at_each_ticks_states() -> None:
    class Tanh(nn.Module):
        def forward(self, t: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
            return torch.tanh(h)

    states = torch.zeros(2, 3, 4)  # tick 1 at rest, tick 2 saturated, tick 3 half of each
    states[:, 1] = 10.0
    states[:, 2, :2], states[:, 2, 2:] = 10.0, -0.5
    rate, saturated = field_rates(Tanh(), states)
    expected = [0.0, np.tanh(10.0), (np.tanh(10.0) + np.tanh(0.5)) / 2]
    np.testing.assert_allclose(rate, expected, rtol=1e-6)
    np.testing.assert_array_equal(saturated, [0.0, 1.0, 0.5])

    class Clock(nn.Module):  # a field that reads the time is given each state's own tick
        def forward(self, t: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
            return torch.zeros_like(h) - t / 10

    np.testing.assert_allclose(field_rates(Clock(), states)[0], [0.1, 0.2, 0.3], rtol=1e-6)


def test_a_trained_single_model_is_measured_and_bad_requests_refused(
    table_lift_train: Path,
    table_lift_test: Path,
    synthetic_peg: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    single = fit_tiny("gru_gru", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    out = tick_sensitivity(table_lift_test, single, directions=2)
    primitives = ("grasp", "move", "lift", "extend", "place", "retract")
    kinds = ("bias_cm", "start_cm", "latent_gain", "weight_gain", "hidden_spread")
    assert {f"{kind}/{p}" for kind in kinds for p in primitives} <= set(out)
    assert {k for k in out if k.startswith("speed_ratio/")} <= {
        f"speed_ratio/{p}" for p in primitives
    }
    assert all(np.isfinite(v) and v >= 0 for v in out.values())
    assert any(v > 0 for k, v in out.items() if k.startswith("weight_gain/"))
    assert out["hidden_spread/grasp"] == pytest.approx(1.0)  # relative to the first primitive
    assert tick_sensitivity(table_lift_test, single, directions=2) == out  # deterministic
    other = tick_sensitivity(table_lift_test, single, directions=2, seed=1)
    assert other["latent_gain/grasp"] != out["latent_gain/grasp"]  # the directions' seed
    assert other["bias_cm/grasp"] == out["bias_cm/grasp"]  # the prediction is not drawn
    assert tick_sensitivity(table_lift_test, single, directions=2, limit=3) != out
    with pytest.raises(HdrilError, match=r"epsilon \(0.0\) must be positive"):
        tick_sensitivity(table_lift_test, single, epsilon=0.0)
    with pytest.raises(HdrilError, match=r"demo limit \(1\) >= 2"):
        tick_sensitivity(table_lift_test, single, limit=1)
    with pytest.raises(HdrilError, match=r"demos of shape \(\d+, 130, 28\).* 70 ticks x 21"):
        tick_sensitivity(synthetic_peg, single)
    one = make_dataset(tmp_path / "one.h5", "table_lift", "test", 1)
    with pytest.raises(HdrilError, match=r"1 demo\(s\); the split needs two or more"):
        tick_sensitivity(one, single)

    multi = fit_tiny("gru_gru_multi", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    with pytest.raises(HdrilError, match=r"not a single dynamics model"):
        tick_sensitivity(table_lift_test, multi)

    stem = tmp_path / "ticks"
    script = Path(__file__).resolve().parents[2] / "docs/results/start_dependence.py"
    argv = ["s", str(table_lift_test), f"a={single}", "--ticks", "--limit", "3", "--out", str(stem)]
    monkeypatch.setattr(sys, "argv", argv)
    runpy.run_path(str(script), run_name="__main__")
    record = json.loads(stem.with_suffix(".json").read_text())
    assert record["rows"]["a"] == pytest.approx(tick_sensitivity(table_lift_test, single, limit=3))
    assert record["limit"] == 3 and record["epsilon"] == 1e-3
    assert stem.with_suffix(".md").read_text().startswith("Tick sensitivity of each")
    monkeypatch.setattr(sys, "argv", [*argv[:3], "--limit", "3"])
    with pytest.raises(SystemExit, match=r"--limit and --epsilon apply to --ticks only"):
        runpy.run_path(str(script), run_name="__main__")
    monkeypatch.setattr(sys, "argv", [*argv[:3], f"b={multi}", "--ticks"])
    with pytest.raises(SystemExit, match=r"error: .*not a single dynamics model"):
        runpy.run_path(str(script), run_name="__main__")


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        ("gru_gru", ()),
        ("gru_gru", ("--model.init_args.decoder_input", "gru_output")),
        ("ode", ()),
    ],
    ids=["gru-fc-output", "gru-output", "ode"],
)
def test_the_read_out_input_is_what_the_read_out_turns_into_the_prediction(
    name: str, extra: tuple[str, ...], table_lift_train: Path, table_lift_test: Path,
    tmp_path: Path,
) -> None:  # fmt: skip
    """The configured ``fc_output`` GRU's read-out runs inside every step (one tick per call),
    a ``gru_output`` GRU's and an ODE's once over the whole sequence: either way the states
    collected are those the read-out maps onto the decoder's output."""
    ckpt = fit_tiny(name, table_lift_train, table_lift_test, tmp_path, "table_lift", 1, extra)
    model = load_checkpoint(ckpt).eval()
    net = model.nets[0]
    states = torch.as_tensor(open_dataset(table_lift_test).load(("states",)).states)
    decode = Decoding(model, net, states.float())
    z = torch.randn(
        states.shape[0], model.hparams.hidden_size, generator=torch.Generator().manual_seed(0)
    )
    with torch.no_grad():
        positions, hidden = decode.with_readout_input(z)
        torch.testing.assert_close(positions, decode(z))
        assert hidden.shape[:2] == (states.shape[0], decode.steps)
        torch.testing.assert_close(net.decoder.fc(hidden), net.decoder(z, decode.steps))
    out = tick_sensitivity(table_lift_test, ckpt, directions=1)
    assert len([k for k in out if k.startswith("weight_gain/")]) == 6
    assert all(np.isfinite(v) and v >= 0 for v in out.values())
    fields = {k: v for k, v in out.items() if k.startswith("field_")}
    if name == "ode":  # the rates of the ODE's own field at the states its read-out read
        assert len(fields) == 12 and all(v <= 1.0 for v in fields.values())
        k = model.spec.observed
        with torch.no_grad():
            mean = model.run_net(
                net, model.normalize(states[:, :k].float()), None, decode.steps,
                teacher_forcing=False, sample=False,
            ).mean  # fmt: skip
            rate, _ = field_rates(net.decoder.field, decode.with_readout_input(mean.float())[1])
        primitive = open_dataset(table_lift_test).load(("primitive",)).primitive[:, k:]
        ticks = common_ticks(primitive, tuple(model.spec.primitive_names))["retract"]
        assert fields["field_rate/retract"] == pytest.approx(float(rate[ticks].mean()), rel=1e-5)
    else:
        assert not fields  # a GRU decoder has no field


def test_the_average_trajectory_errs_by_the_demos_own_spread_and_has_no_decoder(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    """One trajectory for every start: its start-dependent error is the test demos' own
    deviation from their mean, and it has no latent, weights or decoder states to measure."""
    conf = Path(__file__).resolve().parents[2] / "conf/table_lift/average.yaml"
    assert lightning(["fit", "-c", str(conf), "--run_root", str(tmp_path),
                      "--data.train_path", str(table_lift_train),
                      "--data.test_path", str(table_lift_test)]) == 0  # fmt: skip
    ckpt = tmp_path / "table_lift" / "average" / "seed0" / "checkpoints" / "best.ckpt"
    out = tick_sensitivity(table_lift_test, ckpt)
    demos = open_dataset(table_lift_test).load(("states", "primitive"))
    model = load_checkpoint(ckpt)
    k = model.spec.observed
    target = demos.states[:, k:][..., list(model.position_indices)] * 100.0
    ticks = common_ticks(demos.primitive[:, k:], tuple(model.spec.primitive_names))["grasp"]
    deviation = target[:, ticks] - target[:, ticks].mean(axis=0)
    assert out["start_cm/grasp"] == pytest.approx(
        float(np.sqrt((deviation**2).sum(axis=-1).mean())), rel=1e-5
    )
    assert {k.partition("/")[0] for k in out} == {"bias_cm", "start_cm", "speed_ratio"}
