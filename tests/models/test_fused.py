"""The fast training paths against the reference module path: losses, gradients, batching,
determinism, the decoder-input option and old checkpoints."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models import variants as V
from hdril.models.base import DynamicsModel
from hdril.models.fused import _gru_gates
from hdril.models.loading import load_checkpoint
from hdril.models.planner import Planner

SMALL = {"hidden_size": 24, "encoder_fc_layers": 3, "decoder_fc_layers": 3}
SINGLE = [V.GruGru, V.Res, V.Int, V.ResInt, V.ODE]
MULTI = [V.GruGruMulti, V.ResMulti, V.IntMulti, V.ResIntMulti]
REFERENCE = {
    "decoder_kernel": "modules",
    "compute_dtype": "float32",
    "batch_sub_models": False,
    "adam_impl": "default",
}
FUSED32 = {"decoder_kernel": "fused", "compute_dtype": "float32"}
BF16 = {"decoder_kernel": "fused", "compute_dtype": "bfloat16"}
# Stated tolerances of the new paths' loss against the reference on the same batch and weights:
# float32 differs by summation order only; bfloat16 matmuls (8 mantissa bits) by ~1e-3 relative.
FLOAT32_RTOL = 1e-5
BFLOAT16_RTOL = 2e-2


def _batch(path: Path, cls: type) -> tuple[DemoDataModule, dict[str, Any]]:
    windows = "primitive" if getattr(cls, "per_primitive", False) else "demo"
    dm = DemoDataModule(path, windows=windows, batch_size=4, val_fraction=0.25)
    dm.setup("fit")
    return dm, next(iter(dm.train_dataloader()))


def _model(cls: type, dm: DemoDataModule, seed: int = 0, **options: Any) -> L.LightningModule:
    torch.manual_seed(seed)
    if cls is Planner:
        options = {k.replace("decoder_kernel", "kernel"): v for k, v in options.items()}
        options.pop("batch_sub_models", None)
    return cls(data=dm.spec_dict, **SMALL, **options)


def _loss(model: L.LightningModule, batch: dict[str, Any], sample: bool = False) -> torch.Tensor:
    if isinstance(model, Planner):
        windows, progress, labels = model.boundary_samples(batch["states"])
        return model.loss(model(windows, progress), labels)
    return model.objective(batch, sample=sample)["loss"]


def _grads(model: L.LightningModule) -> dict[str, torch.Tensor | None]:
    return {n: None if p.grad is None else p.grad.clone() for n, p in model.named_parameters()}


@pytest.mark.parametrize("cls", [*SINGLE, *MULTI, Planner], ids=lambda c: c.__name__)
def test_new_paths_give_the_reference_loss_within_tolerance(
    table_lift_train: Path, cls: type
) -> None:
    dm, batch = _batch(table_lift_train, cls)
    reference = _loss(_model(cls, dm, **REFERENCE), batch)
    fused32 = _loss(_model(cls, dm, **FUSED32), batch)
    bf16 = _loss(_model(cls, dm, **BF16), batch)
    assert torch.isfinite(reference)
    torch.testing.assert_close(fused32, reference, rtol=FLOAT32_RTOL, atol=0)
    torch.testing.assert_close(bf16, reference, rtol=BFLOAT16_RTOL, atol=0)
    assert bf16.dtype == torch.float32


@pytest.mark.parametrize("cls", [*SINGLE, *MULTI, Planner], ids=lambda c: c.__name__)
def test_float32_fused_gradients_equal_the_reference(table_lift_train: Path, cls: type) -> None:
    dm, batch = _batch(table_lift_train, cls)
    models = [_model(cls, dm, **REFERENCE), _model(cls, dm, **FUSED32)]
    for model in models:
        _loss(model, batch).backward()
    reference, fused = (_grads(m) for m in models)
    for name, grad in reference.items():
        assert (grad is None) == (fused[name] is None), name
        if grad is not None:
            scale = grad.abs().max().clamp_min(1e-8)
            assert (fused[name] - grad).abs().max() / scale < 1e-4, name


@pytest.mark.parametrize("cls", [*SINGLE, *MULTI, Planner], ids=lambda c: c.__name__)
def test_gradients_reach_every_parameter_on_the_new_path(table_lift_train: Path, cls: type) -> None:
    dm, batch = _batch(table_lift_train, cls)
    model = _model(cls, dm)  # the class defaults: the new path
    _loss(model, batch, sample=True).backward()
    starved = [
        n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0
    ]
    assert not starved
    assert all(p.grad.dtype == torch.float32 for p in model.parameters())


@pytest.mark.parametrize("cls", MULTI, ids=lambda c: c.__name__)
@pytest.mark.parametrize("dtype", ["float32", "bfloat16"])
def test_batched_multi_step_equals_the_per_primitive_loop(
    synthetic_peg: Path, cls: type, dtype: str
) -> None:
    """13 sub-models; windows of uneven length (the first primitive's has no seed before it)."""
    for observed in (1, 2):
        dm = DemoDataModule(synthetic_peg, windows="primitive", batch_size=3, observed=observed)
        dm.setup("fit")
        batch = next(iter(dm.train_dataloader()))
        assert len({w.shape[1] for w in batch["windows"]}) == 2
        outs, grads = [], []
        for batched in (False, True):
            model = _model(
                cls, dm, decoder_kernel="fused", compute_dtype=dtype, batch_sub_models=batched
            )
            assert model.batches_sub_models() == batched
            torch.manual_seed(7)
            out = model.objective(batch, sample=True)
            out["loss"].backward()
            outs.append(out)
            grads.append(_grads(model))
        tol = 1e-5 if dtype == "float32" else 1e-2
        for key in outs[0]:
            torch.testing.assert_close(outs[1][key], outs[0][key], rtol=tol, atol=1e-7)
        for name, grad in grads[0].items():
            assert grad is not None and grads[1][name] is not None, name
            scale = grad.abs().max().clamp_min(1e-8)
            limit = 1e-4 if dtype == "float32" else 5e-2
            assert (grads[1][name] - grad).abs().max() / scale < limit, name


@pytest.mark.parametrize("cls", [V.GruGru, V.ODE, V.ResIntMulti, Planner], ids=lambda c: c.__name__)
def test_new_path_is_deterministic_under_a_fixed_seed(table_lift_train: Path, cls: type) -> None:
    dm, batch = _batch(table_lift_train, cls)
    runs = []
    for _ in range(2):
        model = _model(cls, dm, seed=3)
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        torch.manual_seed(11)
        losses = []
        for _ in range(2):
            optimiser.zero_grad()
            loss = _loss(model, batch, sample=True)
            loss.backward()
            optimiser.step()
            losses.append(loss.detach())
        runs.append((torch.stack(losses), [p.detach().clone() for p in model.parameters()]))
    assert torch.equal(runs[0][0], runs[1][0])
    assert all(torch.equal(a, b) for a, b in zip(runs[0][1], runs[1][1]))


@pytest.mark.parametrize("cls", [V.GruGru, V.ResIntMulti], ids=lambda c: c.__name__)
def test_decoder_input_gru_output(table_lift_train: Path, cls: type[DynamicsModel]) -> None:
    dm, batch = _batch(table_lift_train, cls)
    k = dm.spec.observed
    paper = _model(cls, dm, decoder_input="gru_output")
    today = _model(cls, dm)
    assert paper.nets[0].decoder.gru.input_size == SMALL["hidden_size"]
    assert today.nets[0].decoder.gru.input_size == dm.spec.num_features
    with torch.no_grad():
        pred = paper.rollout(batch["states"][:, :k])
        assert pred.shape == (4, dm.spec.num_ticks - k, dm.spec.num_features)
        assert not torch.allclose(pred, today.rollout(batch["states"][:, :k]))
    _loss(paper, batch, sample=True).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in paper.parameters())
    # the fused kernel and the modules compute the same function for this input too
    reference = _loss(_model(cls, dm, decoder_input="gru_output", **REFERENCE), batch)
    fused = _loss(_model(cls, dm, decoder_input="gru_output", **FUSED32), batch)
    torch.testing.assert_close(fused, reference, rtol=FLOAT32_RTOL, atol=0)


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (V.GruGru, {"decoder_kernel": "cuda"}, "decoder_kernel must be one of"),
        (V.GruGru, {"compute_dtype": "float16"}, "compute_dtype must be one of"),
        (V.GruGru, {"decoder_input": "state"}, "decoder_input must be one of"),
        (
            V.GruGru,
            {"decoder_kernel": "modules", "compute_dtype": "bfloat16"},
            "needs decoder_kernel: fused",
        ),
        (V.ODE, {"decoder_input": "gru_output"}, "GRU decoders only"),
        (Planner, {"kernel": "fast"}, "kernel must be one of"),
        (Planner, {"kernel": "modules", "compute_dtype": "bfloat16"}, "needs kernel: fused"),
        (V.GruGru, {"adam_impl": "sgd"}, "adam_impl must be one of"),
        (Planner, {"adam_impl": "foreach"}, "adam_impl must be one of"),
    ],
)
def test_bad_options_are_clear_errors(
    table_lift_train: Path, cls: type, kwargs: dict, message: str
) -> None:
    dm, _ = _batch(table_lift_train, cls)
    with pytest.raises(HdrilError, match=message):
        cls(data=dm.spec_dict, **SMALL, **kwargs)


@pytest.mark.parametrize("cls", [V.ResIntMulti, Planner], ids=lambda c: c.__name__)
def test_checkpoints_without_the_options_load_on_the_reference_path(
    table_lift_train: Path, tmp_path: Path, cls: type
) -> None:
    dm, batch = _batch(table_lift_train, cls)
    model = _model(cls, dm, **REFERENCE)
    trainer = L.Trainer(
        max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False
    )
    trainer.fit(model, datamodule=dm)
    ckpt = tmp_path / "old.ckpt"
    trainer.save_checkpoint(ckpt)
    legacy = torch.load(ckpt, weights_only=True)
    for key in ("decoder_kernel", "kernel", "compute_dtype", "batch_sub_models", "adam_impl"):
        legacy["hyper_parameters"].pop(key, None)
    torch.save(legacy, ckpt)
    loaded = load_checkpoint(ckpt)
    assert loaded.hparams.compute_dtype == "float32"
    assert loaded.hparams.adam_impl == "default"
    assert loaded.hparams.get("decoder_kernel", loaded.hparams.get("kernel")) == "modules"
    model.eval()
    with torch.no_grad():
        assert torch.equal(_loss(model, batch), _loss(loaded, batch))


def test_fused_path_keeps_tensors_on_the_input_device(table_lift_train: Path) -> None:
    """No hard-coded device or CPU-only dtype: the fused path runs on the meta device."""
    dm, batch = _batch(table_lift_train, V.GruGruMulti)
    model = _model(V.GruGruMulti, dm).to("meta")
    meta = {
        "states": batch["states"].to("meta"),
        "windows": [w.to("meta") for w in batch["windows"]],
    }
    loss = model.objective(meta, sample=True)["loss"]
    assert loss.device.type == "meta" and loss.dtype == torch.float32
    loss.backward()
    assert all(p.grad is not None and p.grad.device.type == "meta" for p in model.parameters())


@pytest.mark.parametrize(
    "cls", [V.GruGru, V.ResInt, V.ODE, V.ResIntMulti], ids=lambda c: c.__name__
)
def test_free_running_rollout_and_training_match_the_reference(
    table_lift_train: Path, cls: type
) -> None:
    """The free-running encoder (rollout; ``teacher_forcing: false`` in training) too."""
    dm, batch = _batch(table_lift_train, cls)
    observed = batch["states"][:, : dm.spec.observed]
    models = [_model(cls, dm, teacher_forcing=False, **o) for o in (REFERENCE, FUSED32, BF16)]
    with torch.no_grad():
        reference, fused32, bf16 = (m.rollout(observed) for m in models)
    torch.testing.assert_close(fused32, reference, rtol=1e-4, atol=1e-5)
    scale = reference.abs().max()
    assert (bf16 - reference).abs().max() / scale < 5e-2
    losses = [_loss(m, batch) for m in models[:2]]
    torch.testing.assert_close(losses[1], losses[0], rtol=FLOAT32_RTOL, atol=0)


@pytest.mark.parametrize(
    "solver",
    [
        {"ode_solver": "rk4", "ode_step_size": 0.3},  # grid points between ticks: interpolation
        {"ode_solver": "euler", "ode_step_size": 1.0},
        {"ode_solver": "midpoint", "ode_step_size": 0.5},
        {"ode_solver": "bosh3", "ode_rtol": 1e-2, "ode_atol": 1e-3},  # adaptive: torchdiffeq
    ],
    ids=lambda s: s["ode_solver"],
)
def test_fused_ode_solvers_match_torchdiffeq(table_lift_train: Path, solver: dict) -> None:
    dm, batch = _batch(table_lift_train, V.ODE)
    reference = _loss(_model(V.ODE, dm, **solver, **REFERENCE), batch)
    fused = _loss(_model(V.ODE, dm, **solver, **FUSED32), batch)
    torch.testing.assert_close(fused, reference, rtol=FLOAT32_RTOL, atol=0)


def _gate_inputs(dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    hidden = 5
    gates_in = torch.randn(2, 3, 3 * hidden, generator=g, dtype=dtype)
    gates_hidden = torch.randn(2, 3, 3 * hidden, generator=g, dtype=dtype)
    h = torch.randn(2, 3, hidden, generator=g, dtype=dtype)
    return tuple(t.requires_grad_() for t in (gates_in, gates_hidden, h))


def _gates_by_formula(gates_in: torch.Tensor, gates_hidden: torch.Tensor, h: torch.Tensor):
    i_r, i_z, i_n = gates_in.chunk(3, dim=-1)
    h_r, h_z, h_n = gates_hidden.chunk(3, dim=-1)
    r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
    n = torch.tanh(i_n + r * h_n)
    return (1 - z) * n + z * h


def test_gru_gates_hand_written_backward_is_the_gradient() -> None:
    """The gate node's forward is PyTorch's GRU formula and its backward passes gradcheck."""
    inputs = _gate_inputs(torch.float64)
    torch.testing.assert_close(_gru_gates(*inputs), _gates_by_formula(*inputs), rtol=1e-12, atol=0)
    assert torch.autograd.gradcheck(_gru_gates, inputs)
    cell = torch.nn.GRUCell(4, 5, dtype=torch.float64)
    x, h = torch.randn(3, 4, dtype=torch.float64), torch.randn(3, 5, dtype=torch.float64)
    gates_in = x @ cell.weight_ih.T + cell.bias_ih
    gates_hidden = h @ cell.weight_hh.T + cell.bias_hh
    torch.testing.assert_close(_gru_gates(gates_in, gates_hidden, h), cell(x, h))


def test_gru_gates_run_in_float32_and_return_gradients_in_each_inputs_dtype() -> None:
    gates_in, gates_hidden, h = _gate_inputs(torch.float32)
    low_in = gates_in.detach().bfloat16().requires_grad_()
    low_hidden = gates_hidden.detach().bfloat16().requires_grad_()
    out = _gru_gates(low_in, low_hidden, h)
    assert out.dtype == torch.float32
    out.sum().backward()
    assert low_in.grad.dtype == low_hidden.grad.dtype == torch.bfloat16
    assert h.grad.dtype == torch.float32
    exact = _gates_by_formula(low_in.detach().float(), low_hidden.detach().float(), h.detach())
    torch.testing.assert_close(out, exact, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("cls", [V.GruGruMulti, Planner], ids=lambda c: c.__name__)
def test_fused_adam_takes_the_default_adams_step(table_lift_train: Path, cls: type) -> None:
    """``adam_impl: fused`` is an implementation, not another optimiser: one step from the same
    weights and gradients lands on the same parameters up to float32 rounding."""
    dm, batch = _batch(table_lift_train, cls)
    stepped = {}
    for impl in ("default", "fused"):
        model = _model(cls, dm, adam_impl=impl)
        optimizer = model.configure_optimizers()
        optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
        assert optimizer.defaults["fused"] is (True if impl == "fused" else None)
        _loss(model, batch).backward()
        optimizer.step()
        stepped[impl] = {n: p.detach().clone() for n, p in model.named_parameters()}
    assert stepped["default"].keys() == stepped["fused"].keys()
    for name, value in stepped["default"].items():
        torch.testing.assert_close(stepped["fused"][name], value, rtol=1e-5, atol=1e-7, msg=name)


def test_auto_dtype_is_bfloat16_only_where_the_hardware_multiplies_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from hdril.models import fused

    cpu = torch.device("cpu")
    native = fused.native_bfloat16(cpu)
    assert fused.torch_dtype("auto", cpu) == (torch.bfloat16 if native else torch.float32)
    assert not fused.native_bfloat16(torch.device("meta"))
    for has, dtype in ((True, torch.bfloat16), (False, torch.float32)):
        monkeypatch.setattr(fused, "native_bfloat16", lambda device, has=has: has)
        assert fused.torch_dtype("auto") == dtype
        # explicit choices are kept whatever the hardware
        assert fused.torch_dtype("bfloat16") == torch.bfloat16
        assert fused.torch_dtype("float32") == torch.float32


@pytest.mark.parametrize("cls", [V.GruGru, V.ResIntMulti, Planner], ids=lambda c: c.__name__)
@pytest.mark.parametrize("has", [True, False], ids=["native", "emulated"])
def test_auto_dtype_model_computes_what_its_resolved_dtype_does(
    table_lift_train: Path, monkeypatch: pytest.MonkeyPatch, cls: type, has: bool
) -> None:
    from hdril.models import fused

    monkeypatch.setattr(fused, "native_bfloat16", lambda device: has)
    dm, batch = _batch(table_lift_train, cls)
    losses = {}
    for dtype in ("auto", "float32", "bfloat16"):
        model = _model(cls, dm, decoder_kernel="fused", compute_dtype=dtype).eval()
        with torch.no_grad():
            losses[dtype] = _loss(model, batch)
    assert torch.equal(losses["auto"], losses["bfloat16" if has else "float32"])
    assert not torch.equal(losses["float32"], losses["bfloat16"])  # the dtype reached the matmuls
    # the module path runs float32 whatever auto would pick
    modules = _model(cls, dm, decoder_kernel="modules", compute_dtype="auto").eval()
    reference = _model(cls, dm, **REFERENCE).eval()
    with torch.no_grad():
        assert torch.equal(_loss(modules, batch), _loss(reference, batch))
