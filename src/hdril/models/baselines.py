"""Closed-form baselines: the rows a learned dynamics model has to beat to have learned anything.

A comparison of variants means little without the trivial answers beside it. On table lift most
primitives look alike from every start once the table has been dragged to its canonical spot, so
a model that predicts the training set's mean trajectory already scores well on them; only rows
that beat these baselines show what the start state was used for. Three predictors, each fitted
in closed form from the training split of the same DataModule the learned variants train on:

* ``average``: the training demos' mean trajectory (in normalised units), the same for every
  start;
* ``nearest``: the training demo whose observed start is closest in normalised units (the
  DataSpec's normalisation, so metres and quaternion components weigh alike), replayed;
* ``ridge``: ridge regression from the normalised observed state(s), with an unpenalised bias,
  to the whole normalised trajectory; the regularisation is chosen on the validation split from
  a grid (the grid, the choice and every validation error are kept in the checkpoint).

Each is a LightningModule whose "training" is one pass with no optimiser step (the fit happens
in ``on_fit_start``), so ``hdril fit/test``, checkpoints, ``hdril evaluate``, ``hdril
reproduce`` and the dashboard treat it like any variant. It exposes the same ``nets[p](seed,
None, steps, ...)`` entry point the projection calls on a dynamics model. The ``Multi`` versions
fit one such predictor per primitive window (seeded by the states before the primitive), which
gives them a re-planned success rate too: in closed loop each primitive is re-predicted from
the simulator's actual state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
from torch import Tensor, nn

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.models import catalog
from hdril.models.chain import Bounds, by_sequence
from hdril.models.loading import CheckpointClassMixin
from hdril.models.metrics import tick_error_cm
from hdril.models.trajectory_metrics import TrajectoryMetrics, error_metrics

# The baselines of every comparison (their Multi versions add "_multi"), in table order.
BASELINES: tuple[str, ...] = catalog.BASELINE_ROWS
DEFAULT_RIDGE_GRID: tuple[float, ...] = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4)

Score = Callable[[np.ndarray, np.ndarray], float]  # (pred, target) normalised -> error (cm)


# -- the closed-form fits, on plain arrays -------------------------------------------------------
def average_fit(targets: np.ndarray) -> np.ndarray:
    """The mean over demos of ``targets`` (n, m, F)."""
    return np.asarray(targets, dtype=np.float64).mean(axis=0)


def nearest_rows(train_seeds: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """For each query seed (q, k, F), the row of the closest training seed (n, k, F), L2."""
    a = np.asarray(train_seeds, dtype=np.float64).reshape(len(train_seeds), -1)
    b = np.asarray(queries, dtype=np.float64).reshape(len(queries), -1)
    distances = (b * b).sum(1)[:, None] - 2.0 * b @ a.T + (a * a).sum(1)[None, :]
    return distances.argmin(axis=1)


@dataclass(frozen=True)
class RidgeSolution:
    """``y ≈ x @ weight + bias`` for one regularisation strength."""

    lam: float
    weight: np.ndarray  # (d, o)
    bias: np.ndarray  # (o,)


def ridge_path(x: np.ndarray, y: np.ndarray, lambdas: Sequence[float]) -> list[RidgeSolution]:
    """Ridge regressions of ``y`` (n, o) on ``x`` (n, d) with an unpenalised bias, one per lambda.

    Centring removes the bias from the penalty; one SVD of the centred ``x`` then gives every
    lambda's solution, ``V diag(s / (s² + λ)) Uᵀ y``. With λ = 0 that is the minimum-norm least
    squares solution (``numpy.linalg.lstsq`` with a column of ones, when ``x`` has full rank);
    singular values below a relative tolerance count as zero, so a constant feature gets weight 0.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y) or len(x) == 0:
        raise HdrilError(f"ridge needs x (n, d) and y (n, o) with n > 0, got {x.shape}, {y.shape}")
    if any(not math.isfinite(lam) or lam < 0 for lam in lambdas):
        raise HdrilError(f"ridge lambdas must be finite and >= 0, got {list(lambdas)}")
    x_mean, y_mean = x.mean(axis=0), y.mean(axis=0)
    u, s, vt = np.linalg.svd(x - x_mean, full_matrices=False)
    keep = s > s.max(initial=0.0) * max(x.shape) * np.finfo(np.float64).eps
    uty = u.T @ (y - y_mean)
    out = []
    for lam in lambdas:
        shrink = np.where(keep, s / np.where(keep, s * s + lam, 1.0), 0.0)
        weight = vt.T @ (shrink[:, None] * uty)
        out.append(RidgeSolution(float(lam), weight, y_mean - x_mean @ weight))
    return out


# -- one window's predictor ----------------------------------------------------------------------
@dataclass
class BaselineOutput:
    """What the projection reads from a net's forward: the predicted (normalised) states."""

    pred: Tensor  # (B, steps, F)


@dataclass(frozen=True)
class WindowFit:
    """What one window's predictor is fitted from, all in normalised units."""

    seeds: np.ndarray  # (n, k, F) training seeds
    targets: np.ndarray  # (n, steps, F) what follows each
    val_seeds: np.ndarray  # (v, k, F), possibly empty
    val_targets: np.ndarray  # (v, steps, F)
    score: Score  # (pred, target) -> the paper's error (cm)
    index: np.ndarray  # (n,) which training demo each row is


class WindowPredictor(nn.Module):
    """Predicts one window's ``steps`` normalised states from its normalised seed (B, k, F).

    The fitted arrays are buffers, so they are saved in (and loaded from) the checkpoint; their
    shapes depend on the data (the nearest neighbour keeps every training demo), so loading
    resizes them to the stored shapes first.
    """

    def __init__(self, steps: int, features: int) -> None:
        super().__init__()
        self.steps = steps
        self.features = features
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.register_load_state_dict_pre_hook(resize_fitted_buffers)

    def fit(self, data: WindowFit) -> None:
        """Fit from one window's normalised training (and validation) seeds and targets."""
        raise NotImplementedError

    def predict(self, seed: Tensor) -> Tensor:
        """(B, steps, F) normalised states from normalised seeds (B, k, F)."""
        raise NotImplementedError

    def forward(
        self,
        seed: Tensor,
        target: Tensor | None = None,
        steps: int | None = None,
        teacher_forcing: bool = False,
        sample: bool = False,
        generator: torch.Generator | None = None,
    ) -> BaselineOutput:
        """The dynamics nets' call (as the projection makes it); the target, teacher forcing,
        sampling and generator do not apply to a deterministic closed-form fit."""
        if not bool(self.fitted):
            raise HdrilError(f"{type(self).__name__}: not fitted yet (run hdril fit first)")
        if steps is not None and steps != self.steps:
            raise HdrilError(
                f"{type(self).__name__}: fitted to predict {self.steps} ticks, asked for {steps}"
            )
        return BaselineOutput(self.predict(seed).to(seed.dtype))

    def _store(self, **arrays: np.ndarray) -> None:
        for name, value in arrays.items():
            tensor = torch.as_tensor(value)
            tensor = tensor.float() if tensor.is_floating_point() else tensor.long()
            setattr(self, name, tensor)
        self.fitted.fill_(True)

    def report(self) -> dict[str, Any]:
        return {}


def resize_fitted_buffers(
    module: nn.Module, state_dict: dict[str, Tensor], prefix: str, *_: Any
) -> None:
    """Load-state-dict pre-hook: a fit's buffers take the stored shapes (they depend on the
    data) before the stored values are copied in."""
    for name in list(module._buffers):
        stored = state_dict.get(prefix + name)
        if stored is not None and module._buffers[name] is not None:
            module._buffers[name] = torch.empty_like(stored)


class AverageWindow(WindowPredictor):
    def __init__(self, steps: int, features: int) -> None:
        super().__init__(steps, features)
        self.register_buffer("mean", torch.zeros(steps, features))

    def fit(self, data: WindowFit) -> None:
        self._store(mean=average_fit(data.targets))

    def predict(self, seed: Tensor) -> Tensor:
        return self.mean.unsqueeze(0).expand(seed.shape[0], -1, -1)


class NearestWindow(WindowPredictor):
    def __init__(self, steps: int, features: int) -> None:
        super().__init__(steps, features)
        self.register_buffer("seeds", torch.zeros(0))
        self.register_buffer("targets", torch.zeros(0))
        self.register_buffer("demo_index", torch.zeros(0, dtype=torch.long))

    def fit(self, data: WindowFit) -> None:
        index = np.asarray(data.index, dtype=np.int64)
        self._store(seeds=data.seeds, targets=data.targets, demo_index=index)

    def rows(self, seed: Tensor) -> Tensor:
        """The training row nearest to each seed (B, k, F)."""
        a = self.seeds.double().flatten(1)
        b = seed.detach().double().flatten(1)
        return torch.cdist(b, a).argmin(dim=1)

    def predict(self, seed: Tensor) -> Tensor:
        return self.targets[self.rows(seed)]


class RidgeWindow(WindowPredictor):
    def __init__(self, steps: int, features: int, lambdas: Sequence[float]) -> None:
        super().__init__(steps, features)
        self.register_buffer("weight", torch.zeros(0))
        self.register_buffer("bias", torch.zeros(0))
        self.register_buffer("lambdas", torch.tensor(list(lambdas), dtype=torch.float64))
        self.register_buffer("val_err_cm", torch.full((len(lambdas),), math.nan))
        self.register_buffer("chosen", torch.tensor(math.nan))

    def fit(self, data: WindowFit) -> None:
        lambdas = [float(v) for v in self.lambdas]
        n = len(data.seeds)
        solutions = ridge_path(data.seeds.reshape(n, -1), data.targets.reshape(n, -1), lambdas)
        if len(data.val_seeds):
            flat = data.val_seeds.reshape(len(data.val_seeds), -1)
            shape = data.val_targets.shape
            errors = [
                data.score((flat @ s.weight + s.bias).reshape(shape), data.val_targets)
                for s in solutions
            ]
        elif len(solutions) == 1:
            errors = [math.nan]
        else:
            raise HdrilError(
                "ridge: choosing the regularisation needs validation demos "
                "(data.val_fraction > 0), or a single value in lambdas"
            )
        best = int(np.nanargmin(errors)) if len(errors) > 1 else 0
        self._store(weight=solutions[best].weight, bias=solutions[best].bias)
        self.val_err_cm = torch.tensor(errors, dtype=torch.float64)
        self.chosen = torch.tensor(solutions[best].lam, dtype=torch.float64)

    def predict(self, seed: Tensor) -> Tensor:
        flat = seed.detach().float().flatten(1)
        return (flat @ self.weight + self.bias).reshape(seed.shape[0], self.steps, self.features)

    def report(self) -> dict[str, Any]:
        return {
            "lambdas": [float(v) for v in self.lambdas],
            "val_err_cm": [float(v) for v in self.val_err_cm],
            "chosen_lambda": float(self.chosen),
        }


# -- the LightningModules ------------------------------------------------------------------------
def prepare_closed_form(module: L.LightningModule, spec: DataSpec) -> None:
    """What a closed-form fit's LightningModule needs: no optimisation, one parameter that never
    changes (for the single optimiser step that makes Lightning checkpoint the fit), and the
    data's normalisation as buffers (saved in the checkpoint)."""
    module.automatic_optimization = False
    module.step_marker = nn.Parameter(torch.zeros(0), requires_grad=False)
    f = spec.num_features
    mean = torch.zeros(f) if spec.norm_mean is None else torch.tensor(spec.norm_mean)
    std = torch.ones(f) if spec.norm_std is None else torch.tensor(spec.norm_std)
    module.register_buffer("norm_mean", mean.float())
    module.register_buffer("norm_std", std.float())


class TrajectoryBaseline(TrajectoryMetrics, CheckpointClassMixin, L.LightningModule):
    """Base of the closed-form baselines. Not a variant itself: configs pick a subclass.

    Args:
        data: layout and normalisation of the data (a ``DataSpec`` as a dict); ``hdril fit``
            links it from the DataModule, as for every dynamics model.
    """

    variant: ClassVar[str] = "baseline"
    per_primitive: ClassVar[bool] = False

    def __init__(self, data: dict[str, Any] | None = None) -> None:
        super().__init__()
        name = type(self).__name__
        if data is None:
            raise HdrilError(
                f"{name}: 'data' (the dataset layout) is missing; hdril fit links it from the "
                "DataModule, by hand pass DemoDataModule(...).spec_dict"
            )
        self.spec = DataSpec.from_dict(data)
        want = "primitive" if self.per_primitive else "demo"
        if self.spec.windows != want:
            raise HdrilError(
                f"{name} fits {'per-primitive windows' if self.per_primitive else 'whole demos'}"
                f": set data.windows: {want} (got {self.spec.windows!r})"
            )
        self.save_hyperparameters()
        prepare_closed_form(self, self.spec)
        f = self.spec.num_features
        self.position_indices = self.spec.position_indices()
        self.nets = nn.ModuleList([self.build_window(m, f) for m in self.window_steps()])
        self.metrics = error_metrics(self.spec)

    def build_window(self, steps: int, features: int) -> WindowPredictor:
        raise NotImplementedError

    def window_steps(self) -> list[int]:
        """Ticks each net predicts: the rest of the demo, or each primitive's own ticks."""
        k = self.spec.observed
        if not self.per_primitive:
            return [self.spec.num_ticks - k]
        return [self.spec.window_length(p) - k for p in range(self.spec.num_primitives)]

    # -- normalisation ---------------------------------------------------------------------
    def normalize(self, states: Tensor) -> Tensor:
        return (states - self.norm_mean) / self.norm_std

    def denormalize(self, states: Tensor) -> Tensor:
        return states * self.norm_std + self.norm_mean

    # -- fitting -----------------------------------------------------------------------------
    def split_windows(
        self, states: np.ndarray, sequence: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(seed, target, rows) of every net's window, from normalised demos (n, T, F) that run
        orders ``sequence`` (n,): the whole demo, or each primitive's window wherever each
        demo's order puts it (only the demos that run it: ``rows`` says which)."""
        k = self.spec.observed
        if not self.per_primitive:
            return [(states[:, :k], states[:, k:], np.arange(len(states)))]
        out = []
        for p in range(self.spec.num_primitives):
            length = self.spec.window_length(p)
            rows, windows = [], []
            for s in range(self.spec.num_sequences):
                start = {q: a for q, a, _ in self.spec.sequence_windows(s)}.get(p)
                if start is None:
                    continue
                (these,) = np.nonzero(sequence == s)
                rows.append(these)
                windows.append(states[these, start : start + length])
            row = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
            window = np.concatenate(windows) if windows else np.zeros((0, length, states.shape[2]))
            order = np.argsort(row, kind="stable")  # demo order, whatever the orders' order
            out.append((window[order][:, :k], window[order][:, k:], row[order]))
        return out

    def error_cm(self, pred: np.ndarray, target: np.ndarray) -> float:
        """Mean gripper-position error (cm) between normalised predictions and targets."""
        p, t = (self.denormalize(torch.as_tensor(a, dtype=torch.float32)) for a in (pred, target))
        return float(tick_error_cm(p, t, self.position_indices).mean())

    def fit_arrays(
        self,
        train: np.ndarray,
        val: np.ndarray,
        train_index: np.ndarray | None = None,
        train_sequence: np.ndarray | None = None,
        val_sequence: np.ndarray | None = None,
    ) -> None:
        """Fit every window from raw training and validation demos (n, T, F), in metres, that
        run primitive orders ``train_sequence`` / ``val_sequence`` (default: the first)."""
        t, f = self.spec.num_ticks, self.spec.num_features
        for name, states in (("training", train), ("validation", val)):
            if states.ndim != 3 or states.shape[1:] != (t, f):
                raise HdrilError(f"{name} demos must be (n, {t}, {f}), got {states.shape}")
            if not np.all(np.isfinite(states)):
                raise HdrilError(f"the {name} demos hold NaN or infinite values")
        if len(train) == 0:
            raise HdrilError("no training demos to fit the baseline on")
        index = np.arange(len(train)) if train_index is None else np.asarray(train_index)

        def normalised(states: np.ndarray) -> np.ndarray:
            return self.normalize(torch.as_tensor(states, dtype=torch.float32)).double().numpy()

        sequences = []
        for name, states, sequence in (
            ("training", train, train_sequence),
            ("validation", val, val_sequence),
        ):
            sequence = np.zeros(len(states), np.int64) if sequence is None else np.asarray(sequence)
            if sequence.shape != (len(states),):
                raise HdrilError(f"{name}: one primitive order per demo, got {sequence.shape}")
            if ((sequence < 0) | (sequence >= self.spec.num_sequences)).any():
                raise HdrilError(
                    f"{name}: primitive orders outside the {self.spec.num_sequences} declared"
                )
            sequences.append(sequence)
        windows = self.split_windows(normalised(train), sequences[0])
        val_windows = self.split_windows(normalised(val), sequences[1])
        names = self.spec.primitive_names if self.per_primitive else ("the demo",)
        for net, name, (seeds, targets, rows), (vs, vt, _) in zip(
            self.nets, names, windows, val_windows
        ):
            if not len(rows):
                raise HdrilError(f"no training demo runs {name}: nothing to fit its window on")
            try:
                net.fit(WindowFit(seeds, targets, vs, vt, self.error_cm, index[rows]))
            except HdrilError as exc:
                raise HdrilError(f"{exc} (fitting {name})") from None

    def fit_report(self) -> dict[str, Any]:
        """What the fit chose (ridge: the grid, validation errors and lambda per window)."""
        names = ["all"] if not self.per_primitive else list(self.spec.primitive_names)
        reports = {n: net.report() for n, net in zip(names, self.nets)}
        return {n: r for n, r in reports.items() if r}

    def on_fit_start(self) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is None:
            raise HdrilError(f"{type(self).__name__}: fitting needs a DataModule")
        train, index, sequence = collect_demos(datamodule.train_dataloader())
        val, _, val_sequence = collect_demos(datamodule.val_dataloader())
        if val is None:
            val = np.zeros((0, self.spec.num_ticks, self.spec.num_features))
        if train is None:
            raise HdrilError(f"{type(self).__name__}: the training loader gave no demos")
        order = np.argsort(index)  # the same fit whatever order the loader shuffled them in
        self.fit_arrays(train[order], val, index[order], sequence[order], val_sequence)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        # One optimiser step that changes nothing: Lightning then counts the fit as a step, so
        # the checkpoint callback writes best.ckpt (by the validation error) as for any variant.
        if batch_idx == 0:
            self.optimizers().step()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD([self.step_marker], lr=0.0)

    # -- prediction ------------------------------------------------------------------------
    def run_net(
        self, net: nn.Module, observed: Tensor, target: Tensor | None, steps: int, **kw: Any
    ) -> BaselineOutput:
        """One window's prediction, called as the projection calls a dynamics model's (latent
        sampling and compute options mean nothing to a closed-form fit and are ignored)."""
        return net(observed, target, steps)

    @torch.no_grad()
    def rollout(self, observed: Tensor, sequence: Tensor | None = None) -> Tensor:
        """Prediction of the rest of the demo from raw ``observed`` (B, k, F), raw states out.

        Multi versions chain their windows along each demo's primitive order ``sequence`` (B,)
        (default: the first declared): each is seeded by the last ``observed`` states before
        its primitive, predicted ones where those exist.
        """
        k = self.spec.observed
        if observed.shape[1] != k:
            raise HdrilError(f"rollout needs {k} observed states, got {observed.shape[1]}")
        trajectory = self.normalize(observed)
        if not self.per_primitive:
            return self.denormalize(self.nets[0](trajectory).pred)

        def chain(seed: Tensor, bounds: Bounds) -> Tensor:
            for p, start, _ in bounds:
                window = seed[:, :k] if start == 0 else seed[:, start - k : start]
                seed = torch.cat([seed, self.nets[p](window).pred], dim=1)
            return seed

        return self.denormalize(by_sequence(self.spec, trajectory, sequence, chain)[:, k:])

    def _evaluate(self, batch: dict[str, Any], stage: str) -> None:
        self.update_rollout_errors(batch, stage)


def collect_demos(loader: Any) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """Every demo's raw states (n, T, F), index and primitive order from a DataLoader (states
    None when it is empty)."""
    states, index, sequence = [], [], []
    for batch in loader or []:
        states.append(batch["states"].double().numpy())
        index.append(batch["index"].numpy())
        if "sequence" in batch:
            sequence.append(batch["sequence"].numpy())
        else:
            sequence.append(np.zeros(len(index[-1]), dtype=np.int64))
    if not states:
        return None, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(states), np.concatenate(index), np.concatenate(sequence)


class AverageTrajectory(TrajectoryBaseline):
    """The training demos' mean trajectory, whatever the start."""

    variant: ClassVar[str] = "average"

    def build_window(self, steps: int, features: int) -> WindowPredictor:
        return AverageWindow(steps, features)


class NearestDemo(TrajectoryBaseline):
    """The training demo with the closest observed start (normalised units), replayed."""

    variant: ClassVar[str] = "nearest"

    def build_window(self, steps: int, features: int) -> WindowPredictor:
        return NearestWindow(steps, features)


class RidgeTrajectory(TrajectoryBaseline):
    """Ridge regression from the observed state(s) to the whole trajectory.

    Args:
        data: see :class:`TrajectoryBaseline`.
        lambdas: the regularisation grid; the value with the lowest validation error (gripper
            positions, cm) is kept, per window.
    """

    variant: ClassVar[str] = "ridge"

    def __init__(
        self, data: dict[str, Any] | None = None, lambdas: list[float] | None = None
    ) -> None:
        self.lambdas = list(DEFAULT_RIDGE_GRID if lambdas is None else lambdas)
        if not self.lambdas:
            raise HdrilError(f"{type(self).__name__}: lambdas must hold at least one value")
        if any(not math.isfinite(v) or v < 0 for v in self.lambdas):
            raise HdrilError(
                f"{type(self).__name__}: lambdas must be finite and >= 0, got {self.lambdas}"
            )
        super().__init__(data)

    def build_window(self, steps: int, features: int) -> WindowPredictor:
        return RidgeWindow(steps, features, self.lambdas)


class AverageTrajectoryMulti(AverageTrajectory):
    """Each primitive's mean window: re-planned, it replays the mean of the primitive."""

    variant: ClassVar[str] = "average_multi"
    per_primitive: ClassVar[bool] = True


class NearestDemoMulti(NearestDemo):
    """Per primitive, the training window whose seed is closest to the current state."""

    variant: ClassVar[str] = "nearest_multi"
    per_primitive: ClassVar[bool] = True


class RidgeTrajectoryMulti(RidgeTrajectory):
    """One ridge regression per primitive window, each with its own chosen lambda."""

    variant: ClassVar[str] = "ridge_multi"
    per_primitive: ClassVar[bool] = True
