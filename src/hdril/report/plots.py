"""Matplotlib figures of demonstrations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from hdril.data.schema import DatasetMeta, primitive_runs

COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")


def demo_figure(
    meta: DatasetMeta,
    states: np.ndarray,
    *,
    primitive: np.ndarray | None = None,
    title: str | None = None,
) -> Figure:
    """Every state feature against time, one row per entity, primitive boundaries marked.

    ``primitive`` is the demo's per-tick ids (its ``primitive`` row), which place the boundaries
    of whichever order it ran; without it, the file's first order is assumed.
    """
    entities = meta.entity_names
    seconds = float(meta.generator_config["physics"]["time_step"]) * int(
        meta.generator_config["physics"]["substeps"]
    )
    t = np.arange(states.shape[0]) * seconds
    fig = Figure(figsize=(12, 2.4 * len(entities)))
    axes = fig.subplots(len(entities), 2, sharex=True, squeeze=False)
    runs = primitive_runs(meta.tick_primitives(0) if primitive is None else primitive)
    starts = np.array([start for _, start, _ in runs], dtype=float) * seconds
    boundaries = starts[1:]
    names = [meta.primitive_names[p] for p, _, _ in runs]
    for row, entity in enumerate(entities):
        block = states[:, 7 * row : 7 * row + 7]
        pos_ax, quat_ax = axes[row]
        for c in range(3):
            pos_ax.plot(t, block[:, c], label=COMPONENTS[c])
        for c in range(3, 7):
            quat_ax.plot(t, block[:, c], label=COMPONENTS[c])
        pos_ax.set_ylabel(f"{entity}\nposition (m)")
        quat_ax.set_ylabel("quaternion")
        for ax in (pos_ax, quat_ax):
            for b in boundaries:
                ax.axvline(b, color="0.6", lw=0.8, ls="--")
            ax.legend(loc="upper right", fontsize=7, ncol=4)
            ax.grid(alpha=0.3)
    for ax in axes[0]:
        ymax = ax.get_ylim()[1]
        for s, name in zip(starts, names):
            ax.text(s + 0.02, ymax, name, fontsize=7, va="bottom")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title or f"{meta.task}: one demonstration", y=1.0)
    fig.tight_layout()
    return fig


def plot_demo_trajectories(
    meta: DatasetMeta,
    states: np.ndarray,
    out: Path,
    *,
    primitive: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """:func:`demo_figure` written to ``out`` (PNG)."""
    fig = demo_figure(meta, states, primitive=primitive, title=title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    return out
