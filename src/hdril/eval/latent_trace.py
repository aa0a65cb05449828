"""How a single model's latent comes to tell the starts apart, or fails to, over training.

``start_dependence`` reads a finished fit: a latent whose mean hardly differs between starts.
It cannot say when that happened or what caused it. This module re-trains a model from a
recipe in a plain loop and probes the latent every few steps, so that a cause can be tested by
changing one thing at a time (a recipe value, sampling the latent or not, a parameter scaled at
initialisation) and comparing traces of the same seed.

The loop is the fit's objective, not the fit: the model's own loss (``loss_of``), optimiser
groups and learning rates (``two_group_adam``, no learning-rate schedule: over a few hundred
steps the plateau scheduler, patient over whole epochs, would not act), gradient clipping by total
norm, and batches of whole demos drawn without replacement at every step from a seeded
generator instead of epochs. Its traces are comparable with each other, not with
``metrics.csv`` step for step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from hdril.data.reader import open_dataset
from hdril.errors import HdrilError
from hdril.models.base import DynamicsModel
from hdril.models.loading import load_checkpoint
from hdril.models.metrics import tick_error_cm
from hdril.models.net import DynamicsNet


@dataclass(frozen=True)
class LatentSignal:
    """The latent of a set of starts: ``between_sd``, the standard deviation of its mean over
    the starts (averaged over dimensions); ``std``, the mean posterior standard deviation;
    ``snr``, their ratio; ``mean_norm``, the mean Euclidean norm of the latent mean. Standard
    deviations over starts are the population's (no Bessel correction)."""

    between_sd: float
    std: float
    snr: float
    mean_norm: float


def latent_signal(mean: Tensor, std: Tensor) -> LatentSignal:
    """``LatentSignal`` of posterior means and standard deviations (N, latent), N >= 2 starts."""
    if mean.ndim != 2 or mean.shape != std.shape or mean.shape[0] < 2:
        raise HdrilError(
            f"latent means {tuple(mean.shape)} and deviations {tuple(std.shape)}: expected the "
            "same (starts, latent) shape with two or more starts"
        )
    between = float(mean.double().std(dim=0, correction=0).mean())
    spread = float(std.double().mean())
    return LatentSignal(between, spread, between / spread, float(mean.double().norm(dim=1).mean()))


def single_net(model: Any, source: str | Path) -> DynamicsNet:
    """The one dynamics net of a single (not per-primitive) model, or an error naming ``source``."""
    nets = getattr(model, "nets", None)
    if (
        not isinstance(model, DynamicsModel)
        or model.per_primitive
        or nets is None
        or len(nets) != 1
        or not isinstance(nets[0], DynamicsNet)
    ):
        raise HdrilError(
            f"{source}: not a single dynamics model (a per-primitive model, a planner or a "
            "closed-form baseline); the latent trace follows one whole-demo latent"
        )
    return nets[0]


def check_shape(model: DynamicsModel, states: Tensor, what: str) -> None:
    """Refuse demos of another length or state layout than the model was built for."""
    spec = model.spec
    if states.ndim != 3 or tuple(states.shape[1:]) != (spec.num_ticks, spec.num_features):
        raise HdrilError(
            f"{what} of shape {tuple(states.shape)}, but the model predicts demos of "
            f"{spec.num_ticks} ticks x {spec.num_features} features"
        )


def model_from_recipe(
    checkpoint: str | Path,
    overrides: Mapping[str, Any] | None = None,
    init_scale: Mapping[str, float] | None = None,
    seed: int = 0,
) -> DynamicsModel:
    """A freshly initialised model of ``checkpoint``'s class and hyperparameters (its recipe and
    data layout), ``overrides`` replacing some of them, each parameter named in ``init_scale``
    multiplied by its factor after initialisation; ``seed`` draws the initial weights (the
    global generator's state is restored afterwards)."""
    with torch.random.fork_rng(devices=[]):  # building a module draws from it, loading too
        trained = load_checkpoint(checkpoint)
        single_net(trained, checkpoint)
        hparams = dict(trained.hparams)
        for key, value in (overrides or {}).items():
            if key not in hparams or key == "data":
                raise HdrilError(f"{checkpoint}: the recipe has no option {key!r} to override")
            hparams[key] = value
        torch.manual_seed(seed)
        model = type(trained)(**hparams)
    params = dict(model.named_parameters())
    for name, factor in (init_scale or {}).items():
        if name not in params:
            raise HdrilError(f"{checkpoint}: the model has no parameter {name!r} to scale")
        with torch.no_grad():
            params[name].mul_(factor)
    return model


def probe(
    model: DynamicsModel, states: Tensor, primitive: Tensor | None = None
) -> dict[str, float]:
    """The latent signal of ``states``' starts (raw demos (N, T, F)) and the free-running
    gripper error of the predictions from the latent mean, in cm: ``err_cm`` over all predicted
    ticks and, given the demos' primitive labels ``primitive`` (N, T), ``err_cm/<primitive>``
    over each primitive's ticks."""
    net = single_net(model, type(model).__name__)
    check_shape(model, states, "probe demos")
    k = model.spec.observed
    was_training = model.training
    model.eval()
    with torch.no_grad():
        out = model.run_net(
            net,
            model.normalize(states[:, :k]),
            None,
            states.shape[1] - k,
            teacher_forcing=False,
            sample=False,
        )
        pred = model.denormalize(out.pred.float())
        errors = tick_error_cm(pred, states[:, k:], model.position_indices)
    model.train(was_training)
    result = {"err_cm": float(errors.mean())}
    if primitive is not None:
        labels = primitive[:, k:]
        for p, name in enumerate(model.spec.primitive_names):
            if bool((labels == p).any()):
                result[f"err_cm/{name}"] = float(errors[labels == p].mean())
    return result | asdict(latent_signal(out.mean.float(), out.std.float()))


def trace_training(
    model: DynamicsModel,
    train: Tensor,
    probe_states: Tensor,
    steps: int,
    every: int = 25,
    batch_size: int = 16,
    sample: bool = True,
    clip: float | None = 1.0,
    seed: int = 0,
    probe_primitive: Tensor | None = None,
) -> list[dict[str, float]]:
    """Train ``model`` for ``steps`` steps on raw demos ``train`` (N, T, F) as the module
    docstring says, probing the latent of ``probe_states`` before the first step and after every
    ``every``-th (with per-primitive errors given ``probe_primitive``, the probe demos' labels);
    ``sample`` False trains on the latent mean (no sampling noise); ``seed`` draws
    the batches and the latent's noise. Each record: ``step``, ``loss`` (of that step's batch,
    NaN before the first) and ``probe``'s numbers."""
    net = single_net(model, type(model).__name__)
    if steps < 1 or every < 1 or not 1 <= batch_size <= train.shape[0]:
        raise HdrilError(
            f"latent trace: steps ({steps}) and every ({every}) must be >= 1 and the batch size "
            f"({batch_size}) between 1 and the {train.shape[0]} training demos"
        )
    check_shape(model, train, "training demos")
    if clip is not None and clip <= 0:
        raise HdrilError(f"latent trace: the clipping norm must be positive, got {clip}")
    optimizer = model.two_group_adam(*model.param_groups())
    rng = np.random.default_rng(seed)
    noise = torch.Generator().manual_seed(seed)
    k = model.spec.observed
    model.train()
    records = [{"step": 0, "loss": float("nan")} | probe(model, probe_states, probe_primitive)]
    for step in range(1, steps + 1):
        batch = torch.as_tensor(rng.choice(train.shape[0], batch_size, replace=False))
        window = model.normalize(train[batch])
        out = model.run_net(
            net,
            window[:, :k],
            window[:, k:],
            window.shape[1] - k,
            teacher_forcing=model.hparams.teacher_forcing,
            sample=sample,
            generator=noise,
        )
        loss = model.loss_of(out, window)["loss"]
        if not torch.isfinite(loss):
            raise HdrilError(f"latent trace: the loss is {float(loss.detach())} at step {step}")
        optimizer.zero_grad()
        loss.backward()
        if clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        optimizer.step()
        if step % every == 0 or step == steps:
            records.append(
                {"step": step, "loss": float(loss.detach())}
                | probe(model, probe_states, probe_primitive)
            )
    return records


def load_demos(path: str | Path) -> tuple[Tensor, Tensor]:
    """The raw states (N, T, F) of a demo file and their primitive labels (N, T)."""
    demos = open_dataset(path).load(("states", "primitive"))
    states = torch.as_tensor(np.asarray(demos.states), dtype=torch.float32)
    return states, torch.as_tensor(np.asarray(demos.primitive), dtype=torch.long)
