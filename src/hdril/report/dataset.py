"""Summaries and figures of a demonstration dataset (for ``notebooks/dataset_tour.ipynb``).

Per-primitive statistics say what each primitive does to the scene: how far each gripper and
each object moves during it, and how much that varies across demos; that variation is what a
dynamics model has to learn from the start state, so it is the first thing to look at when one
primitive's error is much larger than the others'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from hdril.data.reader import DemoArrays
from hdril.data.schema import DatasetMeta, primitive_runs
from hdril.errors import HdrilError

COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class PrimitiveStats:
    """How far each entity's position moves within one primitive, over the demos (cm)."""

    name: str
    ticks: int
    displacement_mean_cm: dict[str, float]  # entity -> mean |end - start| position
    displacement_std_cm: dict[str, float]
    path_mean_cm: dict[str, float]  # entity -> mean path length (sum of per-tick steps)


def _position_columns(meta: DatasetMeta, entity: str) -> list[int]:
    names = list(meta.feature_names)
    return [names.index(f"{entity}.{c}") for c in COMPONENTS[:3] if f"{entity}.{c}" in names]


def describe(meta: DatasetMeta) -> list[tuple[str, str]]:
    """The facts about a file a reader wants first, as (field, value) rows."""
    return [
        ("task / split", f"{meta.task} / {meta.split}"),
        ("demos", f"{meta.num_demos} (of {meta.target_demos} planned)"),
        ("expert success", f"{meta.successes} of {meta.attempts} attempts"),
        ("ticks x features", f"{meta.num_ticks} x {meta.num_features}"),
        ("entities", ", ".join(meta.entity_names)),
        (
            "primitives",
            ", ".join(f"{p} ({t})" for p, t in zip(meta.primitive_names, meta.primitive_ticks)),
        ),
        *(
            [("primitive orders", "; ".join(meta.order_names()))]
            if len(meta.primitive_sequences) > 1
            else []
        ),
        ("phases", ", ".join(meta.phase_names)),
        ("parameters", ", ".join(meta.parameter_names)),
    ]


def rows_markdown(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table (what notebooks display)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def primitive_statistics(meta: DatasetMeta, arrays: DemoArrays) -> list[PrimitiveStats]:
    """Displacement and path length of every entity during every primitive, in cm."""
    states = arrays.states
    if states.ndim != 3 or not len(states):
        raise HdrilError("primitive statistics need the states of at least one demo")
    runs = [primitive_runs(row) for row in arrays.primitive]
    out = []
    for p, name in enumerate(meta.primitive_names):
        # demos by the tick range of this primitive's first run: one group for a fixed order
        groups: dict[tuple[int, int], list[int]] = {}
        for k, demo_runs in enumerate(runs):
            span = next(((a, b) for q, a, b in demo_runs if q == p), None)
            if span is not None:
                groups.setdefault(span, []).append(k)
        if not groups:
            continue
        disp_mean, disp_std, path_mean = {}, {}, {}
        for entity in meta.entity_names:
            cols = _position_columns(meta, entity)
            disp_parts, path_parts = [], []
            for (start, end), demos in groups.items():
                seg = states[demos, start:end][:, :, cols]
                first = states[demos, max(start - 1, 0)][:, cols]  # the tick before it began
                disp_parts.append(100 * np.linalg.norm(seg[:, -1] - first, axis=-1))
                steps = np.diff(np.concatenate([first[:, None], seg], axis=1), axis=1)
                path_parts.append(100 * np.linalg.norm(steps, axis=-1).sum(axis=1))
            disp, path = np.concatenate(disp_parts), np.concatenate(path_parts)
            disp_mean[entity] = float(disp.mean())
            disp_std[entity] = float(disp.std())
            path_mean[entity] = float(path.mean())
        out.append(PrimitiveStats(name, meta.primitive_ticks[p], disp_mean, disp_std, path_mean))
    return out


def statistics_markdown(stats: Sequence[PrimitiveStats]) -> str:
    """Displacement mean ± s.d. (cm) per primitive and entity, as a Markdown table."""
    entities = list(stats[0].displacement_mean_cm) if stats else []
    rows = [
        [s.name, s.ticks]
        + [
            f"{s.displacement_mean_cm[e]:.1f} ± {s.displacement_std_cm[e]:.1f}"
            f" (path {s.path_mean_cm[e]:.1f})"
            for e in entities
        ]
        for s in stats
    ]
    return rows_markdown(["primitive", "ticks", *entities], rows)


def overlay_figure(meta: DatasetMeta, arrays: DemoArrays, features: Sequence[str]) -> Figure:
    """Every demo's ``features`` against the tick, primitive boundaries dashed."""
    names = list(meta.feature_names)
    missing = [f for f in features if f not in names]
    if missing:
        raise HdrilError(f"no feature(s) {missing}; the dataset has {names}")
    fig = Figure(figsize=(11.0, 2.3 * len(features)))
    axes = fig.subplots(len(features), 1, squeeze=False, sharex=True)[:, 0]
    t = np.arange(meta.num_ticks)
    # the boundaries of the order most demos ran (the only one, for most tasks)
    common = int(np.bincount(arrays.sequence.astype(int)).argmax()) if len(arrays) else 0
    runs = primitive_runs(meta.tick_primitives(common))
    bounds = np.array([start for _, start, _ in runs[1:]])
    for ax, feature in zip(axes, features):
        column = arrays.states[:, :, names.index(feature)]
        for row in column:
            ax.plot(t, row, lw=0.8, alpha=0.6)
        for b in bounds:
            ax.axvline(b, color="0.5", lw=0.7, ls="--")
        ax.set_ylabel(feature, fontsize=8)
        ax.grid(alpha=0.3)
    starts = np.concatenate([[0], bounds])
    for s, name in zip(starts, [meta.primitive_names[p] for p, _, _ in runs]):
        axes[0].text(s + 0.5, 1.02, name, transform=axes[0].get_xaxis_transform(), fontsize=7)
    axes[-1].set_xlabel("tick")
    fig.suptitle(f"{meta.task} {meta.split}: {len(arrays)} demos", x=0.01, ha="left")
    fig.tight_layout()
    return fig


def start_positions_figure(meta: DatasetMeta, arrays: DemoArrays) -> Figure:
    """Where each object starts (x, y at tick 0): the randomised region the demos cover."""
    objects = [e for e in meta.entity_names if not e.endswith("gripper")]
    fig = Figure(figsize=(4.5 * max(len(objects), 1), 4.0))
    axes = fig.subplots(1, max(len(objects), 1), squeeze=False)[0]
    for ax, entity in zip(axes, objects):
        cols = _position_columns(meta, entity)
        xy = arrays.states[:, 0][:, cols[:2]]
        ax.scatter(xy[:, 0], xy[:, 1], s=14)
        ax.set_xlabel(f"{entity}.x (m)")
        ax.set_ylabel(f"{entity}.y (m)")
        ax.set_title(f"{entity}: start positions", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
