"""Whether a single model's prediction still depends on the start, and where the start is lost.

A model on the average-trajectory plateau predicts nearly one trajectory for every start; its
error per primitive alone cannot say whether the encoder stopped telling the starts apart
(posterior collapse) or the decoder stopped listening to the latent. These numbers, on the
held-out demos of a test file, separate the two:

- ``r2/<primitive>``: 1 - SSE(prediction) / SSE(the test demos' own mean trajectory), over the
  gripper positions at that primitive's ticks: the share of the variation between starts that
  the prediction explains (a start-independent trajectory scores at most 0, a perfect one 1);
- ``spread/<primitive>``: the root of the predictions' squared deviation from their own mean over
  starts, over the demonstrations' (0: one trajectory for every start; above 1: the prediction
  varies more than the demonstrations do);
- ``latent_snr``: the between-start standard deviation of the latent mean, averaged over its
  dimensions, over ``latent_std``, the mean posterior standard deviation: whether the latent
  still tells the starts apart;
- ``decoder_spread``: the decoder alone, fed latents drawn from N(0, I) (seeded), the spread of
  its outputs over all predicted ticks: whether it can still turn different latents into
  different trajectories.

Predictions use the latent's mean, not the samples ``hdril evaluate`` draws. The closed-form
whole-demo baselines (average trajectory, nearest demo, ridge) get the first two, so that a
model's numbers can be read against theirs; they have no latent.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from hdril.data.reader import open_dataset
from hdril.errors import HdrilError
from hdril.eval.latent_trace import latent_signal
from hdril.models.loading import load_checkpoint
from hdril.models.net import DynamicsNet


def common_ticks(primitive: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Per primitive name, the ticks (indices) at which every demo (row of ``primitive``, (N, T)
    labels) runs it; names without such a tick are left out."""
    out: dict[str, np.ndarray] = {}
    for p, name in enumerate(names):
        ticks = np.flatnonzero((primitive == p).all(axis=0))
        if ticks.size:
            out[name] = ticks
    return out


def variation_explained(
    pred: np.ndarray, target: np.ndarray, primitive: np.ndarray, names: Sequence[str]
) -> dict[str, float]:
    """``r2/<name>`` and ``spread/<name>`` of predictions ``pred`` against ``target`` (both
    (N, T, D), N starts) at the ticks where every demo runs primitive ``p`` (``primitive``,
    (N, T)); primitives with no such tick, or no variation between starts there, are left out."""
    if pred.shape != target.shape or primitive.shape != target.shape[:2]:
        raise HdrilError(
            f"predictions {pred.shape}, targets {target.shape} and primitive labels "
            f"{primitive.shape} do not match"
        )
    out: dict[str, float] = {}
    for name, ticks in common_ticks(primitive, names).items():
        t, y = target[:, ticks], pred[:, ticks]
        demonstrated = float(((t - t.mean(axis=0)) ** 2).sum())
        if demonstrated == 0.0:
            continue
        out[f"r2/{name}"] = 1.0 - float(((y - t) ** 2).sum()) / demonstrated
        out[f"spread/{name}"] = spread(y, t)
    return out


def spread(pred: np.ndarray, target: np.ndarray) -> float:
    """RMS deviation of ``pred`` from its mean over axis 0, over the same of ``target``."""
    deviation = float(((pred - pred.mean(axis=0)) ** 2).sum())
    return float(np.sqrt(deviation / float(((target - target.mean(axis=0)) ** 2).sum())))


def start_dependence(test: str | Path, checkpoint: str | Path, seed: int = 0) -> dict[str, float]:
    """Every number of the module docstring for one single-model or whole-demo baseline
    checkpoint on ``test`` (a baseline has no latent numbers); ``seed`` draws the decoder's
    latents."""
    model = load_checkpoint(checkpoint).eval()
    if getattr(model, "per_primitive", True) or not hasattr(model, "nets"):
        raise HdrilError(
            f"{checkpoint}: not a single dynamics model or whole-demo baseline (a per-primitive "
            "model or a planner); start dependence is measured on one whole-demo predictor"
        )
    demos = open_dataset(test).load(("states", "primitive"))
    spec = model.spec
    if len(demos) < 2:
        raise HdrilError(
            f"{test}: {len(demos)} demo(s); variation between starts needs two or more"
        )
    if demos.states.shape[1:] != (spec.num_ticks, spec.num_features):
        raise HdrilError(
            f"{test}: demos of {demos.states.shape[1]} ticks x {demos.states.shape[2]} "
            f"features, but {checkpoint} was trained on {spec.num_ticks} x {spec.num_features}"
        )
    states = torch.as_tensor(demos.states, dtype=torch.float32)
    k = spec.observed
    steps = spec.num_ticks - k
    net = model.nets[0]
    positions = model.position_indices
    target = demos.states[:, k:][..., positions]
    primitive = demos.primitive[:, k:]
    if not isinstance(net, DynamicsNet):  # a closed-form baseline: no latent to inspect
        pred = model.rollout(states[:, :k]).numpy()[..., positions]
        return variation_explained(pred, target, primitive, spec.primitive_names)
    with torch.no_grad():
        out = model.run_net(
            net, model.normalize(states[:, :k]), None, steps, teacher_forcing=False, sample=False
        )
        pred = model.denormalize(out.pred).numpy()
        z = torch.randn(out.mean.shape, generator=torch.Generator().manual_seed(seed))
        free = net.decoder(z, steps)
        if net.output == "delta":  # offsets from each start's last observed state
            free = free + model.normalize(states[:, k - 1 : k])
        free = model.denormalize(free).numpy()
    result = variation_explained(pred[..., positions], target, primitive, spec.primitive_names)
    signal = latent_signal(out.mean.float(), out.std.float())
    result["latent_snr"] = signal.snr
    result["latent_std"] = signal.std
    result["decoder_spread"] = spread(free[..., positions], target)
    return result
