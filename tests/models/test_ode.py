"""The ODE decoder's vector field: the paper's time-invariant one and the time-reading option,
on the reference and fused paths."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.models import variants as V
from hdril.models.ode import FIELD_BOUND, TIME_SCALE, ODEDecoder, VectorField, with_time
from tests.models.checkpoints import save_bare_checkpoint

SMALL = {"hidden_size": 24, "encoder_fc_layers": 3, "decoder_fc_layers": 3}
REFERENCE = {"decoder_kernel": "modules", "compute_dtype": "float32", "adam_impl": "default"}
FUSED32 = {"decoder_kernel": "fused", "compute_dtype": "float32"}


def _batch(path: Path) -> tuple[DemoDataModule, dict]:
    dm = DemoDataModule(path, windows="demo", batch_size=4, val_fraction=0.25)
    dm.setup("fit")
    return dm, next(iter(dm.train_dataloader()))


def _ode(dm: DemoDataModule, **options) -> V.ODE:
    torch.manual_seed(0)
    return V.ODE(data=dm.spec_dict, **SMALL, **options)


def test_with_time_appends_the_scaled_tick() -> None:
    h = torch.randn(5, 3)
    x = with_time(torch.tensor(50.0), h)
    assert x.shape == (5, 4)
    assert torch.equal(x[:, :3], h)
    assert torch.allclose(x[:, 3], torch.full((5,), 50.0 / TIME_SCALE))
    assert torch.equal(with_time(50.0, h), x)  # a solver's float time reads the same


def test_the_papers_field_ignores_time_and_the_option_reads_it() -> None:
    torch.manual_seed(0)
    h = torch.randn(6, 8)
    invariant, timed = VectorField(8, 2), VectorField(8, 2, time=True)
    assert torch.equal(invariant(torch.tensor(1.0), h), invariant(torch.tensor(60.0), h))
    early, late = timed(torch.tensor(1.0), h), timed(torch.tensor(60.0), h)
    assert not torch.allclose(early, late)
    assert early.abs().max() <= FIELD_BOUND and late.abs().max() <= FIELD_BOUND
    # only the first layer widens, by the one time input
    assert timed.net[0][0].in_features == 9 and invariant.net[0][0].in_features == 8


def test_the_default_decoder_has_the_papers_field() -> None:
    decoder = ODEDecoder(num_features=4, hidden=8, fc_layers=2, activation="relu")
    assert not decoder.field.time


@pytest.mark.parametrize("solver", ["rk4", "euler", "bosh3"])
def test_a_timed_field_gives_the_reference_loss_and_gradients_on_the_fused_path(
    table_lift_train: Path, solver: str
) -> None:
    dm, batch = _batch(table_lift_train)
    options = {"ode_field_time": True, "ode_solver": solver}
    models = [_ode(dm, **REFERENCE, **options), _ode(dm, **FUSED32, **options)]
    losses = [m.objective(batch, sample=False)["loss"] for m in models]
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-5, atol=0)
    for loss in losses:
        loss.backward()
    for (name, ref), (_, fused) in zip(
        models[0].named_parameters(), models[1].named_parameters(), strict=True
    ):
        assert ref.grad is not None and fused.grad is not None, name
        scale = ref.grad.abs().max().clamp_min(1e-8)
        assert (fused.grad - ref.grad).abs().max() / scale < 1e-4, name


def test_a_timed_field_trains_its_time_input_and_every_parameter(table_lift_train: Path) -> None:
    dm, batch = _batch(table_lift_train)
    model = _ode(dm, ode_field_time=True)  # the class defaults: the fused path
    model.objective(batch, sample=True)["loss"].backward()
    starved = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert not starved
    first = model.nets[0].decoder.field.net[0][0].weight
    assert first.grad[:, -1].abs().sum() > 0  # the time column


def test_a_timed_field_changes_the_prediction_and_reloads(
    table_lift_train: Path, tmp_path: Path
) -> None:
    dm, batch = _batch(table_lift_train)
    states = batch["states"][:, :1]
    model = _ode(dm, ode_field_time=True)
    ckpt = save_bare_checkpoint(model, tmp_path / "ode.ckpt")
    loaded = V.ODE.load_from_checkpoint(ckpt)
    assert loaded.hparams.ode_field_time
    with torch.no_grad():
        pred = model.rollout(states)
        assert torch.equal(pred, loaded.rollout(states))
        # the same weights with the time input held at zero predict otherwise
        field = model.nets[0].decoder.field
        field.net[0][0].weight[:, -1] = 0.0
        assert not torch.allclose(model.rollout(states), pred)


def test_a_checkpoint_from_before_the_option_loads_time_invariant(
    table_lift_train: Path, tmp_path: Path
) -> None:
    dm, batch = _batch(table_lift_train)
    model = _ode(dm)
    hparams = dict(model.hparams)
    hparams.pop("ode_field_time")
    ckpt = save_bare_checkpoint(model, tmp_path / "old.ckpt", hparams)
    loaded = V.ODE.load_from_checkpoint(ckpt)
    assert not loaded.nets[0].decoder.field.time
    with torch.no_grad():
        states = batch["states"][:, :1]
        assert torch.equal(model.rollout(states), loaded.rollout(states))
