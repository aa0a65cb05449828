"""Projection: a whole trajectory predicted from a start state, one primitive at a time.

Every row of the paper's Table 2 comes out of this one code path:

* a single model predicts all remaining ticks in one go (one "segment");
* a Multi model without a planner runs the task's true primitive sequence, each sub-model seeded
  by the last ``observed`` states of the trajectory so far;
* HDR-IL (a Multi model with a planner) asks the planner at every boundary which primitive comes
  next, or whether the task is done, and runs that primitive's sub-model.

Each segment draws ``samples`` latent samples and continues from their mean; their spread is kept
per tick. The same :meth:`Projector.next_segment` serves re-planning in closed loop, where the
history is the simulator's actual states instead of the projection's own predictions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from hdril.errors import HdrilError
from hdril.models.base import DynamicsModel
from hdril.models.baselines import TrajectoryBaseline
from hdril.models.planner import Planner


@dataclass
class Segment:
    """One primitive's predicted ticks (raw states) and the spread of the latent samples."""

    primitive: int
    mean: np.ndarray  # (n, F)
    std: np.ndarray  # (n, F)


@dataclass
class Projection:
    """A projected trajectory, padded or cut to the task's length ``T``.

    ``mean[:observed]`` are the observed start states. Past the predicted end (a planner that said
    "done" early) the last state is held, with ``primitive == -1`` and zero spread there.
    """

    mean: np.ndarray  # (T, F)
    std: np.ndarray  # (T, F)
    primitive: np.ndarray  # (T,) int, -1 past the predicted end
    sequence: list[int]  # primitives in the order they were run
    decisions: list[int]  # the planner's choice at each boundary (P = "done"); [] without one
    length: int  # ticks predicted before padding or cutting
    executed: np.ndarray  # (length, F): the whole projection, what closed loop tracks
    executed_primitive: np.ndarray  # (length,) primitive per tick of ``executed``


class Projector:
    """Predicts trajectories with a dynamics model and, for HDR-IL, a planner.

    Args:
        dynamics: a trained dynamics model (single or Multi), or a closed-form baseline
            (``hdril.models.baselines``), which offers the same ``nets[p](seed, ...)`` call.
        planner: a trained planner; only with a Multi model (single models predict the whole
            demo at once, there is nothing to choose).
        samples: latent samples per segment; 1 uses the latent mean (deterministic).
        seed: seed of the sampling noise (a ``torch.Generator``; no global RNG is touched).
        max_segments: guard against a planner that never says "done" (default 2 x primitives).
    """

    def __init__(
        self,
        dynamics: DynamicsModel | TrajectoryBaseline,
        planner: Planner | None = None,
        samples: int = 1,
        seed: int = 0,
        max_segments: int | None = None,
    ) -> None:
        if samples < 1:
            raise HdrilError(f"samples must be at least 1, got {samples}")
        if planner is not None and not dynamics.per_primitive:
            raise HdrilError(
                f"a planner needs a Multi model (one network per primitive); "
                f"{type(dynamics).__name__} predicts the whole demo at once"
            )
        spec = dynamics.spec
        if planner is not None:
            ours, theirs = planner.spec, spec
            for name in ("feature_names", "primitive_names", "primitive_ticks"):
                if getattr(ours, name) != getattr(theirs, name):
                    raise HdrilError(f"planner and dynamics model disagree on {name}")
        self.dynamics = dynamics.eval()
        self.planner = planner.eval() if planner is not None else None
        self.spec = spec
        self.samples = samples
        self.seed = seed
        self.max_segments = max_segments or 2 * spec.num_primitives
        self.generator = torch.Generator().manual_seed(seed)

    @property
    def per_primitive(self) -> bool:
        return bool(self.dynamics.per_primitive)

    def reseed(self, seed: int) -> None:
        """Restart the sampling noise (each start gets its own, whatever the order)."""
        self.generator.manual_seed(seed)

    # -- one segment -----------------------------------------------------------------------
    def choose(self, history: np.ndarray, position: int) -> int:
        """The primitive to run after ``history`` (t, F); ``num_primitives`` means "done".

        Without a planner: the task's true sequence, ``position`` being the segment's number.
        """
        if self.planner is None:
            if not self.per_primitive:
                return 0 if position == 0 else self.spec.num_primitives
            return position if position < self.spec.num_primitives else self.spec.num_primitives
        trajectory = torch.as_tensor(history, dtype=torch.float32).unsqueeze(0)
        probs = self.planner.predict_next(trajectory, trajectory.shape[1])
        return int(probs.argmax(dim=-1)[0])

    @torch.no_grad()
    def predict(self, history: np.ndarray, primitive: int, first: bool) -> Segment:
        """Predict ``primitive``'s ticks after raw ``history`` (t, F).

        ``first``: the observed start states belong to this primitive, so it predicts its ticks
        minus ``observed``. A single model (``primitive`` 0) predicts everything after them.
        """
        spec = self.spec
        k = spec.observed
        model = self.dynamics
        seed = model.normalize(torch.as_tensor(history[-k:], dtype=torch.float32)).unsqueeze(0)
        seed = seed.expand(self.samples, -1, -1)
        if self.per_primitive:
            net = model.nets[primitive]
            steps = spec.primitive_ticks[primitive] - (k if first else 0)
        else:
            net = model.nets[0]
            steps = spec.num_ticks - k
        sample = self.samples > 1
        out = model.run_net(
            net, seed, None, steps, teacher_forcing=False, sample=sample, generator=self.generator
        ).pred  # the model's own decoder path and compute dtype, as in its rollout
        states = model.denormalize(out).double().numpy()
        std = states.std(axis=0) if sample else np.zeros_like(states[0])
        return Segment(primitive, states.mean(axis=0), std)

    def next_segment(self, history: np.ndarray, position: int) -> tuple[int, Segment | None]:
        """The choice after ``history`` and its segment; None when done (or out of segments)."""
        if position >= self.max_segments:
            return self.spec.num_primitives, None
        choice = self.choose(history, position)
        if choice >= self.spec.num_primitives:
            return choice, None
        return choice, self.predict(history, choice, first=position == 0)

    # -- whole trajectories ----------------------------------------------------------------
    def project(self, observed: np.ndarray, seed: int | None = None) -> Projection:
        """Open-loop projection from the raw observed start states (k, F)."""
        spec = self.spec
        k = spec.observed
        if observed.shape != (k, spec.num_features):
            raise HdrilError(
                f"projection needs the {k} observed state(s) of {spec.num_features} features, "
                f"got shape {tuple(observed.shape)}"
            )
        if not np.all(np.isfinite(observed)):
            raise HdrilError("the observed start state holds NaN or infinite values")
        if seed is not None:
            self.reseed(seed)
        means = [np.asarray(observed, dtype=np.float64)]
        stds = [np.zeros_like(means[0])]
        labels = [np.full(k, -1, dtype=np.int64)]
        sequence: list[int] = []
        decisions: list[int] = []
        history = means[0]
        position = 0
        while True:
            choice, segment = self.next_segment(history, position)
            if self.planner is not None and position < self.max_segments:
                decisions.append(choice)
            if segment is None:
                break
            sequence.append(choice)
            means.append(segment.mean)
            stds.append(segment.std)
            if self.per_primitive:
                labels.append(np.full(len(segment.mean), choice, dtype=np.int64))
            else:
                labels.append(spec.tick_primitive()[k:].astype(np.int64))
            history = np.concatenate([history, segment.mean])
            position += 1
        mean, std, primitive = (np.concatenate(x) for x in (means, stds, labels))
        if self.per_primitive:
            primitive[:k] = sequence[0] if sequence else 0
        else:
            primitive[:k] = spec.tick_primitive()[:k]
        return _fit_length(mean, std, primitive, spec.num_ticks, sequence, decisions)


def _fit_length(
    mean: np.ndarray,
    std: np.ndarray,
    primitive: np.ndarray,
    ticks: int,
    sequence: list[int],
    decisions: list[int],
) -> Projection:
    length = len(mean)
    executed, executed_primitive = mean, primitive.copy()
    if length < ticks:
        pad = ticks - length
        mean = np.concatenate([mean, np.repeat(mean[-1:], pad, axis=0)])
        std = np.concatenate([std, np.zeros((pad, std.shape[1]))])
        primitive = np.concatenate([primitive, np.full(pad, -1, dtype=np.int64)])
    return Projection(
        mean[:ticks],
        std[:ticks],
        primitive[:ticks],
        sequence,
        decisions,
        length,
        executed,
        executed_primitive,
    )


def planner_accuracy(decisions: list[list[int]], num_primitives: int) -> tuple[float, np.ndarray]:
    """Share of boundaries where the planner chose the true next primitive, and the confusion.

    The true decision at boundary ``j`` is primitive ``j`` (``num_primitives``: done); boundaries
    a projection never reached count as wrong, choices past the true end are ignored.
    """
    n = num_primitives + 1
    confusion = np.zeros((n, n), dtype=np.int64)
    correct = total = 0
    for chosen in decisions:
        for j in range(n):
            total += 1
            if j < len(chosen):
                confusion[j, chosen[j]] += 1
                correct += int(chosen[j] == j)
    return (correct / total if total else float("nan")), confusion
