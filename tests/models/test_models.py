"""The dynamics LightningModules built by hand: shapes, gradients, overfitting, checkpoints."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models import variants as V
from hdril.models.base import DynamicsModel
from tests.models.checkpoints import save_bare_checkpoint

TINY = {"hidden_size": 12, "encoder_fc_layers": 2, "decoder_fc_layers": 2}
SINGLE = [V.GruGru, V.Res, V.Int, V.ResInt, V.ODE]
MULTI = [V.GruGruMulti, V.ResMulti, V.IntMulti, V.ResIntMulti]


def _data(path: Path, cls: type[DynamicsModel], **kwargs) -> DemoDataModule:
    windows = "primitive" if cls.per_primitive else "demo"
    dm = DemoDataModule(path, path, windows=windows, batch_size=3, val_fraction=0.25, **kwargs)
    dm.setup("fit")
    return dm


@pytest.mark.parametrize("cls", SINGLE + MULTI, ids=lambda c: c.__name__)
def test_shapes(table_lift_train: Path, cls: type[DynamicsModel]) -> None:
    L.seed_everything(0)
    dm = _data(table_lift_train, cls, observed=2)
    model = cls(data=dm.spec_dict, **TINY)
    batch = next(iter(dm.train_dataloader()))
    spec = dm.spec
    pred = model.rollout(batch["states"][:, :2])
    assert pred.shape == (3, spec.num_ticks - 2, spec.num_features)
    assert torch.isfinite(model.objective(batch, sample=True)["loss"])
    out = model.predict_step(batch, 0)
    assert out["states"].shape == batch["states"].shape
    assert torch.equal(out["states"][:, :2], batch["states"][:, :2])


def test_multi_on_peg_like_layout(synthetic_peg: Path) -> None:
    dm = _data(synthetic_peg, V.ResIntMulti)
    model = V.ResIntMulti(data=dm.spec_dict, **TINY)
    assert len(model.nets) == 13
    batch = next(iter(dm.train_dataloader()))
    assert model.rollout(batch["states"][:, :1]).shape == (3, 129, 28)


@pytest.mark.parametrize("cls", [V.ResInt, V.ResIntMulti, V.ODE], ids=lambda c: c.__name__)
def test_training_reaches_every_parameter_used_at_test(table_lift_train: Path, cls: type) -> None:
    L.seed_everything(0)
    dm = _data(table_lift_train, cls)
    model = cls(data=dm.spec_dict, **TINY)
    batch = next(iter(dm.train_dataloader()))
    model.rollout(batch["states"][:, :1]).sum().backward()
    used = {n for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    model.zero_grad(set_to_none=True)
    model.objective(batch, sample=True)["loss"].backward()
    trained = {
        n for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0
    }
    assert used, "rollout used no parameter?"
    assert used <= trained, f"used at test but never trained: {sorted(used - trained)}"
    assert any("next_state" in n for n in used)  # the free-running head is used ... and trained


def test_original_flaw_leaves_next_state_head_untrained(table_lift_train: Path) -> None:
    dm = _data(table_lift_train, V.GruGru)
    model = V.GruGru(data=dm.spec_dict, encoder_step_weight=0.0, **TINY)
    batch = next(iter(dm.train_dataloader()))
    model.objective(batch, sample=True)["loss"].backward()
    head = model.nets[0].encoder.next_state.weight
    assert head.grad is None or head.grad.abs().sum() == 0


def test_param_groups_have_their_learning_rates(table_lift_train: Path) -> None:
    dm = _data(table_lift_train, V.ResIntMulti)
    model = V.ResIntMulti(data=dm.spec_dict, encoder_lr=1e-5, decoder_lr=4e-5, **TINY)
    opt = model.configure_optimizers()
    groups = {g["name"]: g for g in opt.param_groups}
    assert groups["encoder"]["lr"] == 1e-5 and groups["decoder"]["lr"] == 4e-5
    n = sum(len(g["params"]) for g in opt.param_groups)
    assert n == len(list(model.parameters()))


def test_plateau_schedule_halves_both_learning_rates(table_lift_train: Path) -> None:
    dm = _data(table_lift_train, V.ResIntMulti)
    model = V.ResIntMulti(
        data=dm.spec_dict, lr_schedule="plateau", lr_patience=1, lr_factor=0.5, **TINY
    )
    config = model.configure_optimizers()
    assert config["lr_scheduler"]["monitor"] == "val/err_cm/all"
    optimizer, scheduler = config["optimizer"], config["lr_scheduler"]["scheduler"]
    before = [g["lr"] for g in optimizer.param_groups]
    for value in (5.0, 6.0, 6.0):  # one improvement, then two epochs without
        scheduler.step(value)
    assert [g["lr"] for g in optimizer.param_groups] == [lr * 0.5 for lr in before]


@pytest.mark.parametrize("as_std", [False, True])
def test_latent_starts_with_the_requested_spread(table_lift_train: Path, as_std: bool) -> None:
    dm = _data(table_lift_train, V.ResInt)
    torch.manual_seed(0)
    model = V.ResInt(data=dm.spec_dict, latent_init_std=0.1, log_variance_as_std=as_std, **TINY)
    net = model.nets[0]
    enc = net.encoder(torch.randn(5, 1, 21), None, 0)
    std = net.latent(enc.stats, sample=False).std
    assert std.mean().item() == pytest.approx(0.1, rel=0.25)


def _overfit(path: Path, cls: type[DynamicsModel], steps: int, lr: float) -> tuple[float, float]:
    L.seed_everything(0)
    windows = "primitive" if cls.per_primitive else "demo"
    dm = DemoDataModule(path, windows=windows, batch_size=2, val_fraction=0.0, max_demos=2)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    model = cls(
        data=dm.spec_dict,
        hidden_size=32,
        kl_weight=0.0,
        fc_activation="tanh",
        encoder_fc_layers=2,
        decoder_fc_layers=2,
    )
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        opt.zero_grad()
        recon = model.objective(batch, sample=False)["recon"]
        recon.backward()
        opt.step()
        losses.append(recon.item())
    return losses[0], min(losses[-10:])


def test_tiny_batch_can_be_overfit(synthetic_short: Path) -> None:
    first, last = _overfit(synthetic_short, V.ResIntMulti, steps=150, lr=1e-2)
    assert last < 0.01 * first and last < 5e-3, (first, last)


@pytest.mark.slow
def test_tiny_batch_of_real_demos_can_be_overfit(table_lift_train: Path) -> None:
    first, last = _overfit(table_lift_train, V.GruGru, steps=800, lr=1e-2)
    assert last < 0.02 * first, (first, last)


def test_variance_is_bounded_whatever_the_weights(table_lift_train: Path) -> None:
    dm = _data(table_lift_train, V.GruGru)
    for as_std in (False, True):
        model = V.GruGru(data=dm.spec_dict, log_variance_as_std=as_std, **TINY)
        with torch.no_grad():
            for p in model.parameters():
                p.mul_(1e4)  # what a diverging learning rate does
        out = model.objective(next(iter(dm.train_dataloader())), sample=True)
        assert torch.isfinite(out["kl"]), as_std


def test_checkpoint_reload_predicts_identically(table_lift_train: Path, tmp_path: Path) -> None:
    L.seed_everything(0)
    dm = _data(table_lift_train, V.ResIntMulti)
    model = V.ResIntMulti(data=dm.spec_dict, **TINY)
    trainer = L.Trainer(
        max_epochs=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    )
    trainer.fit(model, datamodule=dm)
    ckpt = tmp_path / "m.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = V.ResIntMulti.load_from_checkpoint(ckpt, weights_only=True)  # no pickled objects
    model.eval()
    loaded.eval()
    states = next(iter(dm.val_dataloader()))["states"]
    with torch.no_grad():
        assert torch.equal(model.rollout(states[:, :1]), loaded.rollout(states[:, :1]))
    assert torch.equal(loaded.norm_mean, torch.tensor(dm.spec.norm_mean).float())
    assert torch.equal(loaded.norm_std, torch.tensor(dm.spec.norm_std).float())
    assert loaded.spec == dm.spec


def test_ode_adaptive_solver_and_reload(table_lift_train: Path, tmp_path: Path) -> None:
    dm = _data(table_lift_train, V.ODE)
    model = V.ODE(data=dm.spec_dict, ode_solver="bosh3", ode_rtol=1e-2, ode_atol=1e-3, **TINY)
    states = next(iter(dm.train_dataloader()))["states"]
    ckpt = save_bare_checkpoint(model, tmp_path / "ode.ckpt")
    loaded = V.ODE.load_from_checkpoint(ckpt)
    assert loaded.hparams.ode_solver == "bosh3"
    with torch.no_grad():
        assert torch.equal(model.rollout(states[:, :1]), loaded.rollout(states[:, :1]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hidden_size": 0}, "hidden_size must be >= 1"),
        ({"kl_weight": -1.0}, "kl_weight must be >= 0"),
        ({"encoder_lr": 0.0}, "encoder_lr must be positive"),
        ({"fc_activation": "sigmoidish"}, "fc_activation must be one of"),
        ({"fc_init": "xavier"}, "fc_init must be one of"),
        ({"lr_schedule": "linear"}, "lr_schedule must be constant, plateau or cosine"),
        ({"lr_factor": 1.5}, "lr_factor must be in"),
        ({"latent_init_std": 0.0}, r"latent_init_std must lie in \(0.04979, 20.09\).* got 0.0"),
        ({"latent_init_std": 0.03}, r"latent_init_std must lie in \(0.04979, 20.09\)"),
        ({"latent_init_std": 25.0}, r"latent_init_std must lie in \(0.04979, 20.09\)"),
        (
            {"latent_init_std": 0.01, "logvar_bound": 8.0},
            r"latent_init_std must lie in \(0.01832, 54.6\), the spreads logvar_bound 8 allows",
        ),
        ({"latent_init_std": 0.0, "log_variance_as_std": True}, r"must lie in \(0, 20.09\)"),
        ({"output": "relative"}, "output must be 'absolute' or 'delta'"),
    ],
)
def test_bad_values_are_clear_errors(table_lift_train: Path, kwargs: dict, message: str) -> None:
    dm = _data(table_lift_train, V.GruGru)
    with pytest.raises(HdrilError, match=message):
        V.GruGru(data=dm.spec_dict, **kwargs)


def test_wrong_windows_is_a_clear_error(table_lift_train: Path) -> None:
    dm = _data(table_lift_train, V.GruGru)
    with pytest.raises(HdrilError, match=r"data\.windows: primitive"):
        V.ResIntMulti(data=dm.spec_dict, **TINY)
    with pytest.raises(HdrilError, match="'data'"):
        V.GruGru(**TINY)


@pytest.mark.parametrize(
    "options",
    [
        {"teacher_forcing": False},
        {"encoder_reads": "observed"},
        {
            "log_variance_as_std": True,
            "kl_weight": 0.0,
            "fc_activation": "none",
            "encoder_step_weight": 0.0,
        },
        {"gru_layers": 2, "sample_at_eval": True},
        {
            "gat_layers": 2,
            "gat_heads": 2,
            "gat_channels": 3,
            "gat_node_embedding": 4,
            "gat_skip": True,
        },
        {"gat_on_state": True, "gru_layers": 2},
        {"fc_init": "kaiming", "encoder_fc_layers": 6, "decoder_fc_layers": 7},
    ],
    ids=[
        "free_running_training",
        "encoder_reads_observed",
        "original_flaws",
        "deeper",
        "gat",
        "gat_on_state",
        "kaiming_init",
    ],
)
def test_options_train_and_predict(synthetic_short: Path, options: dict) -> None:
    L.seed_everything(0)
    dm = _data(synthetic_short, V.ResInt)
    model = V.ResInt(data=dm.spec_dict, **{**TINY, **options})
    batch = next(iter(dm.train_dataloader()))
    loss = model.objective(batch, sample=True)["loss"]
    loss.backward()
    assert torch.isfinite(loss)
    with torch.no_grad():
        pred = model.rollout(batch["states"][:, :1])
    assert pred.shape == (3, dm.spec.num_ticks - 1, dm.spec.num_features)
    assert torch.isfinite(pred).all()


def test_models_do_not_import_the_simulator() -> None:
    import subprocess
    import sys

    code = (
        "import sys, hdril.training, hdril.models.variants; "
        "bad = [m for m in sys.modules if m.startswith(('pybullet', 'hdril.sim'))]; "
        "assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


@pytest.mark.parametrize("cls", [V.GruGru, V.Res, V.ODE, V.GruGruMulti, V.ResMulti])
def test_graph_options_on_a_variant_without_graph_are_refused(
    table_lift_train: Path, cls: type[DynamicsModel]
) -> None:
    dm = _data(table_lift_train, cls)
    cls(data=dm.spec_dict, gat_layers=1, gat_heads=1, **TINY)  # the defaults load as before
    with pytest.raises(HdrilError, match=r"no graph attention, so gat_heads=2 would have no"):
        cls(data=dm.spec_dict, gat_heads=2, **TINY)


def test_every_class_has_its_catalogue_name() -> None:
    assert [cls.variant for cls in SINGLE] == ["gru_gru", "res", "int", "resint", "ode"]
    assert [cls.variant for cls in MULTI] == [
        "gru_gru_multi",
        "res_multi",
        "int_multi",
        "resint_multi",
    ]


def test_a_checkpoint_with_ignored_graph_options_still_loads(
    table_lift_train: Path, tmp_path: Path
) -> None:
    """Before graph options were refused, a GRU-GRU could be trained with gat_heads: 2 (ignored);
    its checkpoint loads as it was, with a warning."""
    dm = _data(table_lift_train, V.GruGru)
    model = V.GruGru(data=dm.spec_dict, **TINY)
    hparams = dict(model.hparams) | {"gat_heads": 2}
    ckpt = save_bare_checkpoint(model, tmp_path / "old.ckpt", hparams)
    with pytest.warns(UserWarning, match="gat_heads=2 would have no effect"):
        loaded = V.GruGru.load_from_checkpoint(ckpt, weights_only=True)
    assert loaded.hparams.gat_heads == 2
    with pytest.raises(HdrilError, match="gat_heads=2"):
        V.GruGru(data=dm.spec_dict, gat_heads=2, **TINY)  # a new model is still refused
