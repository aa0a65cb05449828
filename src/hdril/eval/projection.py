"""Projection: a whole trajectory predicted from a start state, one primitive at a time.

Every row of the paper's Table 2 comes out of this one code path:

* a single model predicts all remaining ticks in one go (one "segment");
* a Multi model without a planner runs the start's true primitive order (the one its demo ran:
  a task may declare several), each sub-model seeded by the last ``observed`` states of the
  trajectory so far; a single model's prediction is executed along that order too (its gripper
  schedule and its length), as it has no way to say which order it predicted;
* HDR-IL (a Multi model with a planner) asks the planner at every boundary which primitive comes
  next, or whether the task is done, and runs that primitive's sub-model. The paper's planner
  chooses freely among all of them; ``planner_orders="declared"`` lets it choose only what keeps
  the run one of the orders the data declares (no primitive repeated where no order repeats it,
  "done" only where an order ends), so only its choice between orders is left to it.

Each segment draws ``samples`` latent samples and continues from their mean; their spread is kept
per tick. The same :meth:`Projector.next_segment` serves re-planning in closed loop, where the
history is the simulator's actual states instead of the projection's own predictions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from hdril.errors import HdrilError
from hdril.models.base import DynamicsModel
from hdril.models.baselines import TrajectoryBaseline
from hdril.models.nearest_order import NearestOrder
from hdril.models.planner import Planner
from hdril.orders import PLANNER_ORDERS, PlannerOrders, next_choices

# What may choose the next primitive: the learned planner or its trivial baseline.
Chooser = Planner | NearestOrder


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
        planner: a trained planner (or its baseline, ``NearestOrder``); only with a Multi model
            (single models predict the whole demo at once, there is nothing to choose).
        samples: latent samples per segment; 1 uses the latent mean (deterministic).
        seed: seed of the sampling noise (a ``torch.Generator``; no global RNG is touched).
        max_segments: guard against a planner that never says "done" (default 2 x primitives).
        planner_orders: ``free`` (the paper's): the planner's most probable choice, whatever it
            is; ``declared``: its most probable choice among those that keep the primitives run
            so far one of the data's declared orders.
    """

    def __init__(
        self,
        dynamics: DynamicsModel | TrajectoryBaseline,
        planner: Chooser | None = None,
        samples: int = 1,
        seed: int = 0,
        max_segments: int | None = None,
        planner_orders: PlannerOrders = "free",
    ) -> None:
        if samples < 1:
            raise HdrilError(f"samples must be at least 1, got {samples}")
        if planner_orders not in PLANNER_ORDERS:
            raise HdrilError(
                f"planner_orders must be one of {list(PLANNER_ORDERS)}, got {planner_orders!r}"
            )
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
        self.planner_orders = planner_orders
        self.generator = torch.Generator().manual_seed(seed)
        self.sequence = 0  # the true primitive order of the start being projected

    def use_sequence(self, sequence: int) -> None:
        """The start's true primitive order (an index into the data's declared orders): what a
        projection without a planner runs, and what a single model's prediction is cut to."""
        if not 0 <= sequence < self.spec.num_sequences:
            raise HdrilError(
                f"primitive order {sequence} is not one of the {self.spec.num_sequences} the "
                "data declares"
            )
        self.sequence = int(sequence)

    @property
    def per_primitive(self) -> bool:
        return bool(self.dynamics.per_primitive)

    def reseed(self, seed: int) -> None:
        """Restart the sampling noise (each start gets its own, whatever the order)."""
        self.generator.manual_seed(seed)

    # -- one segment -----------------------------------------------------------------------
    def choose(self, history: np.ndarray, ran: Sequence[int]) -> int:
        """The primitive to run after ``history`` (t, F) and the primitives ``ran`` so far;
        ``num_primitives`` means "done".

        Without a planner: the start's true order (``use_sequence``) at position ``len(ran)``.
        ``planner_orders="declared"`` continues ``ran`` along a declared order.
        """
        done = self.spec.num_primitives
        position = len(ran)
        if self.planner is None:
            if not self.per_primitive:
                return 0 if position == 0 else done
            order = self.spec.primitive_sequences[self.sequence]
            return order[position] if position < len(order) else done
        trajectory = torch.as_tensor(history, dtype=torch.float32).unsqueeze(0)
        probs = self.planner.predict_next(trajectory, trajectory.shape[1], ran=ran)[0]
        if self.planner_orders == "declared":
            allowed = next_choices(self.spec.primitive_sequences, ran, done)
            if allowed:  # empty only if the run left the declared orders: choose freely
                mask = torch.full_like(probs, float("-inf"))
                mask[allowed] = 0.0
                probs = probs + mask
        return int(probs.argmax())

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

    def next_segment(self, history: np.ndarray, ran: Sequence[int]) -> tuple[int, Segment | None]:
        """The choice after ``history`` and the primitives ``ran`` so far, and its segment; None
        when done (or out of segments)."""
        if len(ran) >= self.max_segments:
            return self.spec.num_primitives, None
        choice = self.choose(history, ran)
        if choice >= self.spec.num_primitives:
            return choice, None
        return choice, self.predict(history, choice, first=not ran)

    # -- whole trajectories ----------------------------------------------------------------
    def project(
        self, observed: np.ndarray, seed: int | None = None, sequence: int | None = None
    ) -> Projection:
        """Open-loop projection from the raw observed start states (k, F) of a start whose
        true primitive order is ``sequence`` (default: the last ``use_sequence``)."""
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
        if sequence is not None:
            self.use_sequence(sequence)
        layout = spec.tick_primitives(self.sequence)  # a single model's, the true order's
        means = [np.asarray(observed, dtype=np.float64)]
        stds = [np.zeros_like(means[0])]
        labels = [np.full(k, -1, dtype=np.int64)]
        order: list[int] = []
        decisions: list[int] = []
        history = means[0]
        while True:
            choice, segment = self.next_segment(history, order)
            if self.planner is not None and len(order) < self.max_segments:
                decisions.append(choice)
            if segment is None:
                break
            order.append(choice)
            means.append(segment.mean)
            stds.append(segment.std)
            if self.per_primitive:
                labels.append(np.full(len(segment.mean), choice, dtype=np.int64))
            else:
                labels.append(layout[k:])
            history = np.concatenate([history, segment.mean])
        mean, std, primitive = (np.concatenate(x) for x in (means, stds, labels))
        if self.per_primitive:
            primitive[:k] = order[0] if order else 0
        else:  # along the start's own order, cut to its ticks: the rest is a longer one's
            primitive[:k] = layout[:k]
            ticks = spec.sequence_ticks(self.sequence)
            mean, std, primitive = mean[:ticks], std[:ticks], primitive[:ticks]
            order = list(spec.primitive_sequences[self.sequence])
        return _fit_length(mean, std, primitive, spec.num_ticks, order, decisions)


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


def planner_accuracy(
    decisions: list[list[int]],
    num_primitives: int,
    true_orders: list[tuple[int, ...]] | None = None,
) -> tuple[float, np.ndarray]:
    """Share of boundaries where the planner chose the true next primitive, and the confusion.

    The true decisions of a start are its true order's primitives, then ``num_primitives``
    ("done"); default order: every primitive once, in order. Boundaries a projection never
    reached count as wrong, choices past the true end are ignored.
    """
    n = num_primitives + 1
    confusion = np.zeros((n, n), dtype=np.int64)
    correct = total = 0
    for i, chosen in enumerate(decisions):
        order = tuple(range(num_primitives)) if true_orders is None else true_orders[i]
        for j, truth in enumerate([*order, num_primitives]):
            total += 1
            if j < len(chosen):
                confusion[truth, chosen[j]] += 1
                correct += int(chosen[j] == truth)
    return (correct / total if total else float("nan")), confusion
