"""Matplotlib figures of evaluation runs: errors, success, training curves, trajectories.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot, so nothing
accumulates in pyplot's global figure list when a report draws dozens of them, and no display is
needed (Agg renders them). :func:`png_bytes` turns one into PNG bytes for the dashboard and
wandb; notebooks show them with :func:`show`.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from hdril.errors import HdrilError
from hdril.eval.results import EvalRun, Projections, display_names
from hdril.report.tables import ComparisonTable, SuccessRow

POSITION = ("x", "y", "z")
DEFAULT_CURVES = ("train/loss", "val/loss", "val/err_cm/all")


def png_bytes(fig: Figure, dpi: int = 100) -> bytes:
    """The figure as PNG bytes (rendered by Agg, whatever backend pyplot uses).

    Figures laid out by hand (``fixed_layout``) are saved as they are: trimming the margins
    (``bbox_inches="tight"``) costs a second full draw, the bulk of a many-panel figure's time.
    """
    buf = io.BytesIO()
    tight = None if getattr(fig, "fixed_layout", False) else "tight"
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches=tight)
    return buf.getvalue()


def fixed_layout(fig: Figure, **margins: float) -> Figure:
    """Place the subplots by hand and mark the figure so :func:`png_bytes` draws it once."""
    fig.subplots_adjust(**margins)
    fig.fixed_layout = True  # type: ignore[attr-defined]
    return fig


def show(fig: Figure, dpi: int = 100) -> object:
    """An IPython image of ``fig``: works in notebooks whatever matplotlib backend is active."""
    from IPython.display import Image

    return Image(data=png_bytes(fig, dpi), format="png")


def run_colours(n: int) -> list[tuple[float, float, float, float]]:
    """One colour per run, the same one in every figure of a report."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(k % cmap.N) for k in range(n)]


# -- comparison figures -------------------------------------------------------------------------
def error_figure(table: ComparisonTable) -> Figure:
    """Grouped bars of mean error (cm) per primitive for every run, one s.d. as whiskers."""
    columns = list(table.columns)
    n = len(table.rows)
    fig = Figure(figsize=(max(6.0, 1.1 * len(columns) + 0.25 * n * len(columns)), 3.8))
    ax = fig.add_subplot()
    width = 0.8 / max(n, 1)
    x = np.arange(len(columns))
    for k, (row, colour) in enumerate(zip(table.rows, run_colours(n))):
        means = [c.mean if c is not None else np.nan for c in row.cells]
        stds = [c.std if c is not None else 0.0 for c in row.cells]
        ax.bar(
            x + (k - (n - 1) / 2) * width,
            means,
            width,
            yerr=stds,
            capsize=2,
            color=colour,
            label=row.name,
            hatch="//" if row.run.is_reference else None,
            error_kw={"lw": 0.8},
        )
    ax.set_xticks(x, columns)
    ax.set_ylabel("gripper position error (cm)")
    ax.set_title(f"{table.task}: error by {table.group_by} (mean ± 1 s.d.)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, ncol=min(n, 4), loc="upper left")
    fig.tight_layout()
    return fig


def success_figure(rows: Sequence[SuccessRow]) -> Figure | None:
    """Success rate per run with its 95 % interval, open loop and replanned side by side."""
    rows = [r for r in rows if r.open_loop is not None or r.replanned is not None]
    if not rows:
        return None
    fig = Figure(figsize=(7.0, 0.5 * len(rows) + 1.4))
    ax = fig.add_subplot()
    y = np.arange(len(rows))
    for offset, key, colour in ((-0.18, "open_loop", "C0"), (0.18, "replanned", "C2")):
        rates = [getattr(r, key) for r in rows]
        if all(v is None for v in rates):
            continue
        mid = np.array([v.rate if v else np.nan for v in rates]) * 100
        low = np.array([v.rate - v.ci95[0] if v else 0 for v in rates]) * 100
        high = np.array([v.ci95[1] - v.rate if v else 0 for v in rates]) * 100
        label = "open loop" if key == "open_loop" else "with replanning"
        ax.barh(y + offset, mid, 0.34, xerr=[low, high], capsize=3, color=colour, label=label)
    ax.set_yticks(y, [r.name for r in rows])
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("task success (%) with 95 % interval")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    fig.tight_layout()
    return fig


def curves_figure(
    runs: Sequence[EvalRun], metrics: Sequence[str] = DEFAULT_CURVES, x: str = "step"
) -> Figure | None:
    """Training and validation curves of every run with a training run, overlaid per metric."""
    with_curves = [(n, r, c) for n, r, c in zip(display_names(runs), runs, run_colours(len(runs)))]
    with_curves = [t for t in with_curves if t[1].curves is not None]
    present = [
        m
        for m in metrics
        if any(r.curves.get(m) is not None for _, r, _ in with_curves if r.curves)
    ]
    if not present:
        return None
    fig = Figure(figsize=(4.2 * len(present), 3.4))
    axes = fig.subplots(1, len(present), squeeze=False)[0]
    for ax, metric in zip(axes, present):
        for name, run, colour in with_curves:
            assert run.curves is not None
            s = run.curves.get(metric)
            if s is None:
                continue
            xs = s.step if x == "step" else s.epoch
            ax.plot(xs, s.value, color=colour, label=name, marker="." if len(xs) < 30 else None)
        ax.set_title(metric)
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
        if "loss" in metric and all(
            (r.curves.get(metric) is None or np.all(r.curves.get(metric).value > 0))
            for _, r, _ in with_curves
            if r.curves
        ):
            ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


# -- trajectories -------------------------------------------------------------------------------
def trajectory_features(projections: Projections) -> list[list[int]]:
    """Feature indices to plot: x, y, z of each entity, one row per entity (grippers first)."""
    entities: list[str] = []
    for name in projections.feature_names:
        entity = name.split(".", 1)[0]
        if entity not in entities:
            entities.append(entity)
    rows = []
    for entity in entities:
        idx = [
            projections.feature_names.index(f"{entity}.{c}")
            for c in POSITION
            if f"{entity}.{c}" in projections.feature_names
        ]
        if idx:
            rows.append(idx)
    return rows


def trajectory_figure(
    run: EvalRun, demo: int = 0, sigma: float = 2.0, title: str | None = None
) -> Figure | None:
    """Predicted mean with its ±``sigma``·s.d. band over latent samples vs the demonstration.

    One panel per position coordinate of every entity; dashed lines at the true primitive
    boundaries, grey where the model's predicted primitive has ended (-1).
    """
    proj = run.projections
    if proj is None or not len(proj.index):
        return None
    if not 0 <= demo < len(proj.index):
        raise HdrilError(
            f"{run.path}: no test demo {demo} to plot; it projected {len(proj.index)} starts"
        )
    rows = trajectory_features(proj)
    height = 1.9 * len(rows) + 0.9
    fig = Figure(figsize=(11.0, height))
    axes = fig.subplots(len(rows), 3, squeeze=False, sharex=True)
    t = np.arange(proj.num_ticks)
    bounds = proj.boundaries(demo)
    ended = np.nonzero(proj.primitive[demo] < 0)[0]
    for r, idx in enumerate(rows):
        for c in range(3):
            ax = axes[r][c]
            if c >= len(idx):
                ax.set_visible(False)
                continue
            f = idx[c]
            mean = proj.mean[demo, :, f]
            band = sigma * proj.std[demo, :, f]
            ax.fill_between(t, mean - band, mean + band, color="C0", alpha=0.25, lw=0)
            ax.plot(t, proj.demo[demo, :, f], color="k", lw=1.2, label="demonstrated")
            ax.plot(t, mean, color="C0", lw=1.2, label="predicted mean")
            for start, _, _ in bounds[1:]:
                ax.axvline(start, color="0.6", lw=0.7, ls="--")
            if len(ended):
                ax.axvspan(ended[0] - 0.5, t[-1] + 0.5, color="0.88", lw=0)
            ax.text(
                0.01,
                0.96,
                proj.feature_names[f],
                transform=ax.transAxes,
                fontsize=8,
                va="top",
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.7, "pad": 1},
            )
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if c == 0:
                ax.set_ylabel("m", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("tick", fontsize=8)
    for ax in axes[0]:
        for start, end, name in bounds:
            ax.text(
                (start + end) / 2,
                1.02,
                name,
                transform=ax.get_xaxis_transform(),
                fontsize=7,
                ha="center",
                va="bottom",
            )
    handles, labels = axes[0][0].get_legend_handles_labels()
    from matplotlib.patches import Patch

    handles.append(Patch(color="C0", alpha=0.25))
    labels.append(f"±{sigma:g} s.d. of {run.samples} latent samples")
    fig.legend(handles, labels, loc="upper right", fontsize=8, ncol=3, frameon=False)
    fig.suptitle(
        title or f"{run.label}: test demo {int(proj.index[demo])}",
        x=0.01,
        y=1 - 0.12 / height,
        ha="left",
        fontsize=10,
    )
    return fixed_layout(
        fig, left=0.06, right=0.99, bottom=0.5 / height, top=1 - 0.62 / height, hspace=0.25
    )


def confusion_figure(run: EvalRun) -> Figure | None:
    """The planner's confusion matrix, rows normalised to the true primitive's ticks."""
    conf = run.planner_confusion
    if conf is None:
        return None
    m = conf.matrix
    norm = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    n = len(conf.labels)
    fig = Figure(figsize=(0.38 * n + 2.2, 0.34 * n + 1.6))
    ax = fig.add_subplot()
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(n), conf.labels, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(n), conf.labels, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(n):
        for j in range(n):
            if m[i, j]:
                colour = "white" if norm[i, j] > 0.5 else "black"
                ax.text(j, i, f"{int(m[i, j])}", ha="center", va="center", fontsize=7, color=colour)
    fig.colorbar(im, ax=ax, fraction=0.046)
    acc = f" (accuracy {100 * run.planner_accuracy:.1f} %)" if run.planner_accuracy else ""
    ax.set_title(f"{run.label}: planner{acc}", fontsize=9)
    fig.tight_layout()
    return fig
