"""Whether a planner chooses right on the states the tracking controller reaches.

A planner is trained on the demonstrations' states. Re-planned, it reads the states the
tracking controller reached while following a model's prediction, and those differ from the
demonstrations' in two ways: the model's prediction error, and the tracker's own lag and
contacts. This check removes the first. It executes each held-out start's own demonstration
through the tracking controller (the "expert (replayed)" row of the evaluations) and asks the
planner, at every boundary of the start's true order, what comes next, given

- the demonstration's states up to the boundary (what it was trained on), and
- the states the tracker reached following that demonstration, up to the same tick,

the primitives run so far being the true ones in both. Where the planner is right on the
demonstrations and wrong on the tracked states, the tracker is to blame; where it is right on
both but loops when HDR-IL re-plans, the dynamics model's executed predictions are
(``docs/results/peg_in_hole.md``, "Primitive orders run").
"""

from __future__ import annotations

import collections
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.models.planner import DONE, boundary_labels, boundary_ticks

SOURCES = ("demonstration", "tracked")  # what the planner reads at each boundary


class NextPrimitive(Protocol):
    """What is asked of a planner here (``hdril.models.planner.Planner.predict_next``)."""

    def predict_next(
        self, trajectory: Tensor, end: int, ran: Sequence[int] | None = None
    ) -> Tensor: ...


@dataclass
class Boundary:
    """One boundary of the true orders (its position and the primitive that comes next) and
    what the planner chose there, per source of states."""

    position: int  # 1-based position in the order
    expected: str
    decisions: int = 0
    chosen: dict[str, collections.Counter[str]] = field(
        default_factory=lambda: {source: collections.Counter() for source in SOURCES}
    )

    @property
    def label(self) -> str:
        return f"{self.position}: {self.expected}"

    def right(self, source: str) -> int:
        return self.chosen[source][self.expected]

    def commonest_wrong(self, source: str) -> str | None:
        """The commonest wrong choice and its count, e.g. ``"t2_lower (12)"``; None if none."""
        wrong = [(c, n) for c, n in self.chosen[source].most_common() if c != self.expected]
        return f"{wrong[0][0]} ({wrong[0][1]})" if wrong else None


@dataclass
class PlannerStates:
    """The planner's choices at every boundary of the replayed demonstrations."""

    starts: int
    replay_successes: int
    boundaries: list[Boundary]

    def share(self, source: str) -> float:
        """Right choices over all boundaries, reading ``source``'s states."""
        total = sum(b.decisions for b in self.boundaries)
        return sum(b.right(source) for b in self.boundaries) / total if total else float("nan")

    def markdown(self) -> str:
        lines = [
            f"Replayed demonstrations succeeded on {self.replay_successes} of {self.starts}.",
            "",
            "| boundary (next primitive) | decisions | right, demonstration | right, tracked "
            "| commonest wrong, tracked |",
            "|---|---|---|---|---|",
        ]
        for b in self.boundaries:
            shares = [100 * b.right(source) / b.decisions for source in SOURCES]
            wrong = b.commonest_wrong("tracked") or "—"
            lines.append(
                f"| {b.label} | {b.decisions} | {shares[0]:.1f} % | {shares[1]:.1f} % | {wrong} |"
            )
        shares = [100 * self.share(source) for source in SOURCES]
        lines.append(f"| all | {sum(b.decisions for b in self.boundaries)} | {shares[0]:.1f} % "
                     f"| {shares[1]:.1f} % | |")  # fmt: skip
        return "\n".join(lines) + "\n"

    def to_json(self, test: Path, planner: Path) -> dict[str, Any]:
        boundaries = {
            b.label: {
                "decisions": b.decisions,
                **{f"right_{source}": b.right(source) for source in SOURCES},
                **{f"commonest_wrong_{source}": b.commonest_wrong(source) for source in SOURCES},
            }
            for b in self.boundaries
        }
        return {
            "test": str(test),
            "planner": str(planner),
            "starts": self.starts,
            "replay_successes": self.replay_successes,
            "boundaries": boundaries,
        }


def tally(
    planner: NextPrimitive,
    spec: DataSpec,
    demos: Sequence[np.ndarray],
    sequences: Sequence[int],
    tracked: Sequence[np.ndarray],
) -> list[Boundary]:
    """Ask ``planner`` at every boundary of each demo's true order (``sequences``), reading the
    demo's states (``demos``, each (T, F)) and the tracked ones (``tracked``, at least as long
    as the boundary tick), the true primitives having run. Boundaries in order of first use."""
    names = [*spec.primitive_names, DONE]
    found: dict[str, Boundary] = {}
    for demo, sequence, reached in zip(demos, sequences, tracked, strict=True):
        order = spec.primitive_sequences[int(sequence)]
        # the first boundary reads the observed start states (the planner's own convention)
        ends = [max(tick, spec.observed) for tick in boundary_ticks(spec, int(sequence))]
        labels = boundary_labels(spec, int(sequence))
        states: Mapping[str, np.ndarray] = {"demonstration": demo, "tracked": reached}
        for position, (end, label) in enumerate(zip(ends, labels, strict=True)):
            boundary = Boundary(position + 1, names[label])
            boundary = found.setdefault(boundary.label, boundary)
            boundary.decisions += 1
            for source, trajectory in states.items():
                batch = torch.as_tensor(trajectory[:end], dtype=torch.float32).unsqueeze(0)
                with torch.no_grad():
                    probs = planner.predict_next(batch, end, ran=list(order[:position]))
                boundary.chosen[source][names[int(probs[0].argmax())]] += 1
    return list(found.values())


def planner_states(
    test: Path, planner: Path, workers: int = 1, limit: int | None = None
) -> PlannerStates:
    """Replay the first ``limit`` (default all) demonstrations of ``test`` through the tracking
    controller, as ``hdril evaluate --expert`` does, and tally ``planner``'s choices."""
    from hdril.control.parallel import execute_many
    from hdril.eval.evaluate import EvaluationRequest, project
    from hdril.models.loading import load_checkpoint
    from hdril.models.planner import Planner

    model = load_checkpoint(planner).eval()
    if not isinstance(model, Planner):
        raise HdrilError(f"{planner}: a {type(model).__name__} checkpoint, not a planner's")
    # ``project`` only reads, so the request's ``out`` is never written
    replay = project(EvaluationRequest(test, out=test.parent / "unused", max_starts=limit))
    why = model.spec.compatible_with(replay.meta)
    if why:
        raise HdrilError(f"{test}: does not match the planner's data: {why}")
    executed = execute_many(replay.meta, replay.jobs(), workers=workers)
    return PlannerStates(
        starts=replay.num_starts,
        replay_successes=sum(bool(r.success) for r in executed),
        boundaries=tally(
            model,
            replay.spec,
            list(replay.demos),
            [int(s) for s in replay.sequence],
            [r.states for r in executed],
        ),
    )
