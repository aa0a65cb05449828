"""Where along the demo a single model's error comes from, and how easily each tick is moved.

``start_dependence`` can find that a prediction varies between starts more than the
demonstrations do late in the demo, where they barely vary. It cannot say whether that is the
late ticks amplifying the latent's small differences between starts, or a late prediction that
is simply wrong on average and shifted about by whatever a training step last did. Per
primitive, at the ticks every demo spends in it, on the gripper positions (both grippers' xyz
in one norm, cm):

- ``bias_cm/<primitive>``: the root mean square distance between the mean prediction over the
  starts and the demonstrations' mean, the error every start shares;
- ``start_cm/<primitive>``: the root mean square of what is left, the error that differs from
  start to start; ``bias_cm² + start_cm²`` is the primitive's mean squared error;
- ``speed_ratio/<primitive>``: the prediction's mean speed (cm per tick, from the tick before;
  the first predicted tick from the last observed state) over the demonstrations', both
  averaged over the starts: below 1, the prediction lags the motion it should make (left out
  where the demonstrations do not move);
- ``latent_gain/<primitive>``: how far the prediction moves, in cm per unit step of the latent
  along a random direction (a finite difference, averaged over the starts and the directions):
  how strongly those ticks amplify a difference between latents;
- ``weight_gain/<primitive>``: how far it moves, in cm, when every decoder parameter tensor is
  displaced along a random direction by a fraction ``epsilon`` of its own norm, divided by
  ``epsilon``: how far a training step of a given relative size moves those ticks;
- ``hidden_spread/<primitive>``: how far apart the starts' decoder states are where the
  read-out stack reads them (a GRU's outputs, an ODE's integrated state): the root mean square
  distance from their mean over the starts, relative to the same at the first primitive's
  ticks. Where the demonstrations converge, a decoder that does not bring its states together
  leaves the read-out to map distinct states onto one pose;
- ``field_rate/<primitive>`` and ``field_saturated/<primitive>``, for a decoder that integrates
  a vector field (ODE): the field's output at the states the read-out reads, i.e. how fast each
  state coordinate moves per tick, as the mean of its magnitude and as the share of
  coordinates within 1 % of ``hdril.models.ode.FIELD_BOUND`` (the closing tanh bounds every
  coordinate's rate at 1 per tick). Near the bound, a state that must move faster cannot;
  well below it, a lag is not that bound's doing.

Predictions decode the latent's mean in float32 through the decoder's modules (not the fused
training path, not the samples ``hdril evaluate`` draws). The gains are finite differences, so
they are the local slopes only where they do not change with the step; ``epsilon`` sets both.
The closed-form whole-demo baselines get the error split and the speed ratio, to read a
model's against; they have no latent, weights or decoder states.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from hdril.data.reader import open_dataset
from hdril.errors import HdrilError
from hdril.eval.latent_trace import check_shape, single_net
from hdril.eval.start_dependence import common_ticks
from hdril.models.base import DynamicsModel
from hdril.models.loading import load_checkpoint
from hdril.models.metrics import METRES_TO_CM
from hdril.models.net import DynamicsNet
from hdril.models.ode import FIELD_BOUND

DEFAULT_EPSILON = 1e-3  # the finite differences' step, latent units or a fraction of a norm
SATURATED = 0.99  # a coordinate's rate this close to the bound counts as saturated


def error_split(pred: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(bias, start-dependent part) of the root mean square Euclidean error of ``pred`` against
    ``target``, both (N, T, D) with N >= 2 starts: the first from the means over the starts, the
    second from the deviations from them; their squares sum to the mean squared error."""
    if pred.shape != target.shape or pred.ndim != 3 or pred.shape[0] < 2:
        raise HdrilError(
            f"predictions {pred.shape} and targets {target.shape}: expected the same "
            "(starts, ticks, dims) shape with two or more starts"
        )
    error = pred - target
    mean = error.mean(axis=0)
    bias = float(np.sqrt((mean**2).sum(axis=-1).mean()))
    start = float(np.sqrt(((error - mean) ** 2).sum(axis=-1).mean()))
    return bias, start


Decode = Callable[[Tensor], Tensor]


def tick_speed(positions: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Mean over the starts of the distance moved into each tick, (T,), of ``positions``
    (N, T, D) that follow ``before`` (N, D)."""
    path = np.concatenate([before[:, None], positions], axis=1)
    return np.sqrt((np.diff(path, axis=1) ** 2).sum(axis=-1)).mean(axis=0)


class Decoding:
    """The decoded gripper positions (N, steps, D) in cm of given latents for fixed starts;
    ``with_readout_input`` also returns what the decoder's read-out stack ``fc`` read
    (N, steps, H), whether it reads the whole sequence at once or one tick at a time."""

    def __init__(self, model: DynamicsModel, net: DynamicsNet, states: Tensor) -> None:
        self.model, self.net = model, net
        k = model.spec.observed
        self.steps = states.shape[1] - k
        self.offset = model.normalize(states[:, k - 1 : k]) if net.output == "delta" else None
        self.positions = list(model.position_indices)

    def __call__(self, z: Tensor) -> Tensor:
        pred = self.net.decoder(z, self.steps)
        if self.offset is not None:
            pred = pred + self.offset
        return self.model.denormalize(pred)[..., self.positions] * METRES_TO_CM

    def with_readout_input(self, z: Tensor) -> tuple[Tensor, Tensor]:
        """``self(z)`` and, from the same decoding, the read-out's input (N, steps, H)."""
        readout = getattr(self.net.decoder, "fc", None)
        if not isinstance(readout, nn.Module):
            raise HdrilError(
                f"{type(self.net.decoder).__name__}: no read-out stack ``fc`` to read the "
                "decoder's states from"
            )
        seen: list[Tensor] = []
        hook = readout.register_forward_pre_hook(lambda _, args: seen.append(args[0]))
        try:
            positions = self(z)
        finally:
            hook.remove()
        states = torch.cat([s.reshape(z.shape[0], -1, s.shape[-1]) for s in seen], dim=1)
        if states.shape[1] != self.steps:
            raise HdrilError(
                f"the read-out read {states.shape[1]} ticks of a {self.steps}-tick decoding"
            )
        return positions, states


def _tick_distance(a: Tensor, b: Tensor) -> Tensor:
    """Mean over starts of the per-tick Euclidean distance, (steps,)."""
    return (a - b).square().sum(dim=-1).sqrt().mean(dim=0)


def latent_gain(decode: Decode, z: Tensor, epsilon: float, directions: int,
                generator: torch.Generator, base: Tensor | None = None) -> Tensor:  # fmt: skip
    """Per tick, the mean distance the prediction moves per unit step of the latent along
    ``directions`` random unit directions of size ``epsilon``, (steps,); ``base``: ``decode(z)``
    where the caller has it."""
    base = decode(z) if base is None else base
    total = torch.zeros(base.shape[1], dtype=torch.float64)
    for _ in range(directions):
        u = torch.randn(z.shape, generator=generator)
        u = u / u.norm(dim=-1, keepdim=True)
        total += _tick_distance(decode(z + epsilon * u), base).double() / epsilon
    return total / directions


def weight_gain(decode: Decode, decoder: nn.Module, z: Tensor, epsilon: float,
                directions: int, generator: torch.Generator,
                base: Tensor | None = None) -> Tensor:  # fmt: skip
    """Per tick, the mean distance the prediction moves when each of ``decoder``'s parameter
    tensors is displaced along a random direction by ``epsilon`` times its norm, over
    ``epsilon``, (steps,); the weights are restored afterwards. ``base`` as for
    :func:`latent_gain`."""
    params = [p for p in decoder.parameters() if p.numel()]
    with torch.no_grad():  # the weights are moved in place
        base = decode(z) if base is None else base
        total = torch.zeros(base.shape[1], dtype=torch.float64)
        for _ in range(directions):
            saved = [p.detach().clone() for p in params]
            try:
                for p in params:
                    u = torch.randn(p.shape, generator=generator)
                    p.add_(u * (epsilon * p.norm() / u.norm().clamp_min(1e-12)))
                total += _tick_distance(decode(z), base).double() / epsilon
            finally:
                for p, value in zip(params, saved, strict=True):
                    p.copy_(value)
    return total / directions


def field_rates(field: nn.Module, states: Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Per tick (steps,): the mean magnitude of ``field(t, h)`` over starts and coordinates at
    the states (N, steps, H) of ticks t = 1 ... steps, and the share of those magnitudes at or
    above ``SATURATED`` of ``FIELD_BOUND``."""
    rates = torch.stack(
        [field(torch.tensor(float(t + 1)), h) for t, h in enumerate(states.unbind(1))], dim=1
    ).abs().double()  # fmt: skip
    saturated = (rates >= SATURATED * FIELD_BOUND).double()
    return rates.mean(dim=(0, 2)).numpy(), saturated.mean(dim=(0, 2)).numpy()


def _decoder_numbers(
    model: DynamicsModel, net: DynamicsNet, states: Tensor, epsilon: float, directions: int,
    seed: int,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
    """The prediction (N, steps, D) in cm from the latent's mean and, per tick, the gains and
    the read-out input's between-start spread (and an ODE field's rates there)."""
    decode = Decoding(model, net, states)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        out = model.run_net(
            net,
            model.normalize(states[:, : model.spec.observed]),
            None,
            decode.steps,
            teacher_forcing=False,
            sample=False,
        )
        z = out.mean.float()
        pred, hidden = decode.with_readout_input(z)
        wide = hidden.double()
        centred = wide - wide.mean(dim=0)
        per_tick = {
            "latent_gain": latent_gain(decode, z, epsilon, directions, generator, pred).numpy(),
            "weight_gain": weight_gain(
                decode, net.decoder, z, epsilon, directions, generator, pred
            ).numpy(),
            "hidden_spread": centred.square().sum(dim=-1).mean(dim=0).sqrt().numpy(),
        }
        field = getattr(net.decoder, "field", None)
        if isinstance(field, nn.Module):
            rate, saturated = field_rates(field, hidden)
            per_tick["field_rate"], per_tick["field_saturated"] = rate, saturated
        return pred.numpy(), per_tick


def tick_sensitivity(
    demos_path: str | Path,
    checkpoint: str | Path,
    epsilon: float = DEFAULT_EPSILON,
    directions: int = 8,
    limit: int | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Every number of the module docstring for one single-model checkpoint on the demos of
    ``demos_path`` (the first ``limit`` of them, given one: a test file or a training file, to
    tell fitting from generalising); ``seed`` draws the directions. A closed-form whole-demo
    baseline (average trajectory, nearest demo, ridge) gets the error split and the speed
    ratio, so that a model's can be read against its; it has no latent or decoder."""
    if not epsilon > 0 or directions < 1 or (limit is not None and limit < 2):
        raise HdrilError(
            f"tick sensitivity: epsilon ({epsilon}) must be positive, directions ({directions}) "
            f">= 1 and the demo limit ({limit}) >= 2"
        )
    model = load_checkpoint(checkpoint).eval()
    nets = getattr(model, "nets", None)
    baseline = (
        not getattr(model, "per_primitive", True)
        and nets is not None
        and len(nets) == 1
        and not isinstance(nets[0], DynamicsNet)
    )
    if not baseline:
        net = single_net(model, checkpoint)
    demos = open_dataset(demos_path).load(("states", "primitive"))
    states = torch.as_tensor(demos.states[:limit], dtype=torch.float32)
    primitive = np.asarray(demos.primitive[:limit])
    if states.shape[0] < 2:
        raise HdrilError(f"{demos_path}: {states.shape[0]} demo(s); the split needs two or more")
    check_shape(model, states, f"{demos_path}: demos")
    k = model.spec.observed
    columns = list(model.position_indices)
    if baseline:
        with torch.no_grad():
            pred = model.rollout(states[:, :k]).numpy()[..., columns] * METRES_TO_CM
        per_tick: dict[str, np.ndarray] = {}
    else:
        pred, per_tick = _decoder_numbers(model, net, states, epsilon, directions, seed)
    if not np.isfinite(pred).all():
        raise HdrilError(f"{checkpoint}: the prediction on {demos_path} is not finite")
    positions = states[..., columns].numpy() * METRES_TO_CM
    target, before = positions[:, k:], positions[:, k - 1]
    result: dict[str, float] = {}
    ticks_of = common_ticks(primitive[:, k:], tuple(model.spec.primitive_names))
    speed, demonstrated = tick_speed(pred, before), tick_speed(target, before)
    for name, ticks in ticks_of.items():
        bias, start = error_split(pred[:, ticks], target[:, ticks])
        result[f"bias_cm/{name}"] = bias
        result[f"start_cm/{name}"] = start
        if demonstrated[ticks].mean() > 0:  # a primitive the demos hold still has no ratio
            result[f"speed_ratio/{name}"] = float(speed[ticks].mean() / demonstrated[ticks].mean())
    for key in ("latent_gain", "weight_gain", "field_rate", "field_saturated"):
        for name, ticks in ticks_of.items():
            if key in per_tick:
                result[f"{key}/{name}"] = float(per_tick[key][ticks].mean())
    spread = per_tick.get("hidden_spread")
    first = (
        float(spread[next(iter(ticks_of.values()))].mean())
        if spread is not None and ticks_of
        else 0.0
    )
    if first > 0:  # starts the decoder cannot tell apart have no relative spread
        for name, ticks in ticks_of.items():
            result[f"hidden_spread/{name}"] = float(spread[ticks].mean()) / first
    return result
