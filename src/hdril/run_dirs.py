"""Where runs live on disk: training runs, their evaluations and sweep trials, named in one place.

A training run is ``<run_root>/<task>/<variant>/<name>`` (``name`` is ``seed<seed>`` unless given;
a taken name gets ``-2``, ``-3``...). ``hdril fit`` writes there the resolved ``config.yaml``,
``checkpoints/best.ckpt`` and ``last.ckpt`` and ``metrics.csv`` (a resumed fit keeps the earlier
file as ``metrics.partN.csv``); ``hdril evaluate`` writes into ``<run>/evaluation[-N]``; a sweep
trial is a training run under ``<run_root>/sweeps/<study>`` named ``trial-NNNN``. Training,
evaluation, ``hdril reproduce``, the sweep and the reports all name and read these paths through
this module. Torch-free: the reports read curves without loading a model.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hdril.errors import HdrilError

CHECKPOINTS = "checkpoints"
CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.csv"
FINISHED_FILE = "FINISHED"  # written by ``hdril reproduce`` when a fit has ended
FIT_FILE = "fit.json"  # written by ``hdril fit`` when it ends: the optimiser steps it ran
EVALUATION_DIR = "evaluation"
Which = Literal["best", "last"]


# -- naming -------------------------------------------------------------------------------------
def seed_name(seed: int) -> str:
    """The default name of a training run: ``seed<seed>``."""
    return f"seed{seed}"


def variant_root(run_root: str | Path, task: str, variant: str) -> Path:
    """The folder holding every run of one variant on one task."""
    return Path(run_root) / task / variant


def training_run(run_root: str | Path, task: str, variant: str, name: str) -> Path:
    return variant_root(run_root, task, variant) / name


def checkpoint(run: Path, which: Which = "best") -> Path:
    """``<run>/checkpoints/best.ckpt`` (or ``last.ckpt``)."""
    return run / CHECKPOINTS / f"{which}.ckpt"


def run_of(checkpoint_path: str | Path) -> Path:
    """The run directory a checkpoint belongs to (``<run>/checkpoints/x.ckpt`` -> ``<run>``)."""
    path = Path(checkpoint_path)
    return path.parent.parent if path.parent.name == CHECKPOINTS else path.parent


def trial_name(number: int) -> str:
    """The run name of sweep trial ``number``: ``trial-0007``."""
    return f"trial-{number:04d}"


def study_root(run_root: str | Path, study: str) -> Path:
    """The run root of one sweep study's trials."""
    return Path(run_root) / "sweeps" / study


# -- free names, finding runs again ---------------------------------------------------------------
def _is_empty_or_absent(path: Path) -> bool:
    return not path.exists() or not any(path.iterdir())


def free_dir(base: Path, name: str) -> Path:
    """``base/name``, or ``base/name-2``, ``-3``... : the first one that is absent or empty."""
    candidate, n = base / name, 1
    while not _is_empty_or_absent(candidate):
        n += 1
        candidate = base / f"{name}-{n}"
    return candidate


def is_taken(path: Path) -> bool:
    """A directory that exists and holds something: a run must not be written over it."""
    return not _is_empty_or_absent(path)


def runs_named(base: Path, name: str) -> list[Path]:
    """``base/name`` and its ``-N`` siblings that exist."""
    runs = [base / name, *sorted(base.glob(f"{name}-*"))]
    return [r for r in runs if r.is_dir()]


def find_checkpoint(base: Path, name: str, which: Which) -> Path:
    """Newest ``last.ckpt`` / ``best*.ckpt`` among the runs called ``name`` under ``base``."""
    pattern = "last*.ckpt" if which == "last" else "best*.ckpt"
    found = [p for run in runs_named(base, name) for p in (run / CHECKPOINTS).glob(pattern)]
    if not found:
        raise HdrilError(
            f"--ckpt_path {which}: no {pattern} under {base}/{name}[-N]/{CHECKPOINTS}; "
            "train first, or pass a checkpoint file"
        )
    return max(found, key=lambda p: p.stat().st_mtime)


def evaluation_dir(run: Path) -> Path:
    """Where ``hdril evaluate`` writes for a run: ``evaluation``, or ``evaluation-2``, ``-3``..."""
    name, n = EVALUATION_DIR, 1
    while (run / name).exists():
        n += 1
        name = f"{EVALUATION_DIR}-{n}"
    return run / name


def set_aside_incomplete(run: Path) -> Path:
    """Rename a run that died before its first checkpoint (kept, never deleted); the new path."""
    aside = run.with_name(f"{run.name}.incomplete-{int(time.time())}")
    run.rename(aside)
    return aside


def set_aside_metrics(run: Path) -> Path | None:
    """Before a resumed fit: ``metrics.csv`` becomes the next ``metrics.partN.csv`` (Lightning's
    CSVLogger would delete it). The new name, or None when there was none."""
    metrics = run / METRICS_FILE
    if not metrics.is_file():
        return None
    part = run / f"metrics.part{len(metrics_parts(run)) + 1}.csv"
    metrics.rename(part)
    return part


def metrics_parts(run: Path) -> list[Path]:
    """The earlier parts of a resumed run's metrics, oldest first."""
    return sorted(
        run.glob("metrics.part*.csv"),
        key=lambda p: int("".join(c for c in p.stem if c.isdigit()) or 0),
    )


# -- what a run holds -----------------------------------------------------------------------------
def run_config(run: Path) -> dict[str, Any] | None:
    """The run's resolved ``config.yaml``, or None when absent or unreadable."""
    config = run / CONFIG_FILE
    if not config.is_file():
        return None
    import yaml

    try:
        data = yaml.safe_load(config.read_text()) or {}
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def config_class_path(run: Path) -> str | None:
    """``model.class_path`` of the run's config: which class trained it."""
    model = (run_config(run) or {}).get("model") or {}
    return model.get("class_path") if isinstance(model, dict) else None


def train_seed(run: Path | None) -> int | None:
    """The ``seed_everything`` the run was trained with, when its config says."""
    if run is None:
        return None
    seed = (run_config(run) or {}).get("seed_everything")
    return int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None


@dataclass(frozen=True)
class Series:
    """One logged metric: the steps and epochs it was logged at and its values."""

    step: np.ndarray
    epoch: np.ndarray
    value: np.ndarray


@dataclass(frozen=True)
class Curves:
    """The metrics of a training run's ``metrics.csv`` (and of earlier parts, when resumed)."""

    path: Path
    series: Mapping[str, Series]

    @property
    def names(self) -> list[str]:
        return sorted(self.series)

    def get(self, name: str) -> Series | None:
        return self.series.get(name)


def _float(text: str | None) -> float:
    if text is None or text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan


def has_curves(run: Path) -> bool:
    return (run / METRICS_FILE).is_file()


def load_curves(run_dir: str | Path) -> Curves:
    """Every column of a training run's CSVLogger output, NaN rows dropped per column.

    Lightning writes train and val metrics on separate, interleaved rows; a resumed ``fit``
    keeps the earlier file as ``metrics.partN.csv``, read first so the curve is whole.
    """
    run_dir = Path(run_dir)
    main = run_dir / METRICS_FILE
    if not main.is_file():
        raise HdrilError(f"{run_dir}: no {METRICS_FILE} (is it a training run directory?)")
    columns: dict[str, list[tuple[float, float, float]]] = {}
    for path in [*metrics_parts(run_dir), main]:
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            if not reader.fieldnames or "step" not in reader.fieldnames:
                raise HdrilError(f"{path}: not a Lightning metrics.csv (no 'step' column)")
            for row in reader:
                step, epoch = _float(row.get("step")), _float(row.get("epoch"))
                for name, text in row.items():
                    if name in ("step", "epoch") or name is None:
                        continue
                    value = _float(text)
                    if not math.isnan(value):
                        columns.setdefault(name, []).append((step, epoch, value))
    series = {
        name: Series(
            step=np.array([r[0] for r in rows]),
            epoch=np.array([r[1] for r in rows]),
            value=np.array([r[2] for r in rows]),
        )
        for name, rows in columns.items()
    }
    return Curves(main, series)


def write_fit_summary(run: Path, *, optimiser_steps: int, epochs: int, interrupted: bool) -> Path:
    """Write ``run/fit.json``: the optimiser steps the fit has run in all (a resumed fit counts
    its earlier parts), the epochs it completed, and whether it was interrupted."""
    summary = {"optimiser_steps": optimiser_steps, "epochs": epochs, "interrupted": interrupted}
    path = Path(run) / FIT_FILE
    path.write_text(json.dumps(summary, indent=1) + "\n")
    return path


def optimiser_steps(run: Path) -> int | None:
    """The optimiser steps a fit ran when it last ended (``fit.json``; a resumed fit still
    running shows its earlier part's); None for a run without one (a first fit still running,
    or one written before the file existed)."""
    path = Path(run) / FIT_FILE
    if not path.is_file():
        return None
    try:
        summary = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        summary = None
    if not isinstance(summary, dict):
        raise HdrilError(f"{path}: not a fit summary (expected a JSON object)")
    steps = summary.get("optimiser_steps")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise HdrilError(f"{path}: 'optimiser_steps' must be a non-negative integer, got {steps!r}")
    return steps
