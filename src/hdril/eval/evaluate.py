"""``hdril evaluate``: the paper's two questions for one variant on one test file.

1. How far are the projected trajectories from the demonstrations? Per primitive (per phase for a
   task with several phases) the Euclidean error of both grippers' positions, mean ± one s.d. in
   cm over every predicted tick of every held-out start (design §6).
2. How often does executing them succeed? The projected gripper poses tracked by IK in the
   simulator from the same start, judged by the task's own check: open loop, and re-planned
   (Multi models: each primitive re-projected from the simulator's actual states).

Without a checkpoint the demonstrations themselves are executed through the same control path:
the scripted expert's upper bound (its trajectory error is zero by construction).

An evaluation directory holds ``evaluation.json`` (schema below, read by ``hdril report``),
``evaluation.md`` (the table), ``projections.npz`` (demonstrated and projected trajectories with
the spread of the latent samples) and, when asked, ``rollouts/<index>.gif``.
"""

from __future__ import annotations

import datetime as dt
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hdril.control import execute_many
from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.eval.closed_loop import ReplanJob, replan_many
from hdril.eval.projection import Projection, Projector, planner_accuracy
from hdril.eval.stats import Rate
from hdril.models.base import DynamicsModel
from hdril.models.baselines import BASELINE_LABELS, TrajectoryBaseline
from hdril.models.loading import load_checkpoint, run_of
from hdril.models.metrics import grouped_error, tick_error_cm
from hdril.models.planner import Planner

SCHEMA = 1
EXPERT = "expert"


@dataclass
class EvaluationRequest:
    """What to evaluate and where the results go.

    ``checkpoint`` None evaluates the expert's recorded trajectories. ``gifs`` renders the first
    N rollouts (open loop, or re-planned when that mode runs). ``max_starts`` uses the first N
    test demos (quick runs). Seeds: start ``i`` draws its latent samples from ``seed + index``.
    """

    test_path: Path
    out: Path
    checkpoint: Path | None = None
    planner: Path | None = None
    label: str | None = None
    samples: int = 8
    seed: int = 0
    workers: int = 1
    replan: bool = True
    gifs: int = 0
    max_starts: int | None = None
    task: str | None = None
    command: str = field(default_factory=lambda: shlex.join(["hdril", *sys.argv[1:]]))

    def check(self) -> None:
        if self.samples < 1:
            raise HdrilError(f"--samples must be at least 1, got {self.samples}")
        if self.workers < 1:
            raise HdrilError(f"--workers must be at least 1, got {self.workers}")
        if self.gifs < 0:
            raise HdrilError(f"--gifs must be >= 0, got {self.gifs}")
        if self.max_starts is not None and self.max_starts < 1:
            raise HdrilError(f"--max-starts must be at least 1, got {self.max_starts}")
        if self.planner is not None and self.checkpoint is None:
            raise HdrilError("--planner needs a dynamics checkpoint (--ckpt) to plan for")


# What a dynamics checkpoint may hold: a learned variant, or a closed-form baseline.
Predictor = DynamicsModel | TrajectoryBaseline


def default_label(model: Predictor | None, planner: Planner | None) -> str:
    if model is None:
        return "expert"
    names = {
        "gru_gru": "GRU-GRU",
        "res": "Res",
        "int": "Int",
        "resint": "ResInt",
        "ode": "ODE",
        "gru_gru_multi": "GRU-GRU Multi",
        "res_multi": "Res Multi",
        "int_multi": "Int Multi",
        "resint_multi": "ResInt Multi",
        **BASELINE_LABELS,
    }
    variant = getattr(model, "variant", type(model).__name__)
    if planner is not None and variant == "resint_multi":
        return "HDR-IL"
    label = names.get(variant, variant)
    return f"{label} + planner" if planner is not None else label


def package_versions() -> dict[str, str]:
    out = {}
    for package in ("hdril", "torch", "lightning", "torch-geometric", "pybullet", "numpy"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "unknown"
    return out


def _load_models(request: EvaluationRequest) -> tuple[Predictor | None, Planner | None]:
    model = planner = None
    if request.checkpoint is not None:
        loaded = load_checkpoint(request.checkpoint)
        if not isinstance(loaded, DynamicsModel | TrajectoryBaseline):
            raise HdrilError(
                f"{request.checkpoint}: a {type(loaded).__name__}, not a dynamics model "
                "(pass a planner with --planner)"
            )
        model = loaded
    if request.planner is not None:
        loaded = load_checkpoint(request.planner)
        if not isinstance(loaded, Planner):
            raise HdrilError(f"{request.planner}: a {type(loaded).__name__}, not a planner")
        planner = loaded
    return model, planner


def _run_dir(checkpoint: Path | None) -> str | None:
    return None if checkpoint is None else str(run_of(checkpoint))


def error_table(
    spec: DataSpec, projected: np.ndarray, demos: np.ndarray, groups: np.ndarray, names: list[str]
) -> dict[str, Any]:
    """Per-group mean ± s.d. (cm) over the predicted ticks (after the observed ones)."""
    k = spec.observed
    errors = tick_error_cm(
        torch.as_tensor(projected[:, k:]), torch.as_tensor(demos[:, k:]), spec.position_indices()
    )
    g = torch.as_tensor(groups[:, k:], dtype=torch.long)
    mean, std = grouped_error(errors, g, len(names))
    return {
        "names": list(names),
        "mean_cm": [float(v) for v in mean],
        "std_cm": [float(v) for v in std],
        "all_mean_cm": float(errors.mean()),
        "all_std_cm": float(errors.std(unbiased=False)),
    }


def _write_gif(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> None:
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)


def evaluate(request: EvaluationRequest, overwrite: bool = False) -> dict[str, Any]:
    """Run the evaluation and write its directory; returns the ``evaluation.json`` content."""
    request.check()
    started = time.perf_counter()
    dataset = DemoDataset(request.test_path)
    meta = dataset.meta
    if request.task is not None and request.task != meta.task:
        raise HdrilError(f"{request.test_path}: a {meta.task} dataset, not {request.task}")
    arrays = dataset.load(("states", "primitive", "phase", "parameters"))
    if len(arrays) == 0:
        raise HdrilError(f"{request.test_path}: holds no demos")
    n = len(arrays) if request.max_starts is None else min(request.max_starts, len(arrays))
    demos, parameters, index = arrays.states[:n], arrays.parameters[:n], arrays.index[:n]
    true_primitive, true_phase = arrays.primitive[:n], arrays.phase[:n]
    model, planner = _load_models(request)
    spec = model.spec if model is not None else DataSpec.from_meta(meta)
    why = spec.compatible_with(meta)
    if why:
        raise HdrilError(f"{request.test_path}: does not match the model's data: {why}")
    if (request.out / "evaluation.json").exists() and not overwrite:
        raise HdrilError(
            f"{request.out} already holds an evaluation; choose another --out or pass --overwrite"
        )

    # -- projections -----------------------------------------------------------------------
    projections: list[Projection] = []
    if model is None:
        mean, std = demos.astype(np.float64), np.zeros_like(demos, dtype=np.float64)
        predicted_primitive = true_primitive.astype(np.int64)
        executed = [(demos[i], true_primitive[i].astype(np.int64)) for i in range(n)]
    else:
        projector = Projector(model, planner, samples=request.samples, seed=request.seed)
        k = spec.observed
        for i in range(n):
            projections.append(projector.project(demos[i, :k], seed=request.seed + int(index[i])))
        if not all(np.isfinite(p.executed).all() for p in projections):
            raise HdrilError(
                f"{request.checkpoint}: the model's projections hold NaN or infinite values "
                "(a diverged checkpoint?); nothing was written"
            )
        mean = np.stack([p.mean for p in projections])
        std = np.stack([p.std for p in projections])
        predicted_primitive = np.stack([p.primitive for p in projections])
        executed = [(p.executed, p.executed_primitive) for p in projections]

    request.out.mkdir(parents=True, exist_ok=True)
    multi_phase = len(spec.phase_names) > 1
    by_primitive = error_table(spec, mean, demos, true_primitive, list(spec.primitive_names))
    by_phase = error_table(spec, mean, demos, true_phase, list(spec.phase_names))
    errors = {"group_by": "phase" if multi_phase else "primitive"}
    errors |= by_phase if multi_phase else by_primitive

    accuracy = confusion = None
    if planner is not None:
        value, matrix = planner_accuracy([p.decisions for p in projections], spec.num_primitives)
        accuracy = value
        confusion = {"labels": [*spec.primitive_names, "done"], "matrix": matrix.tolist()}

    # -- closed loop -------------------------------------------------------------------------
    jobs = [(int(index[i]), parameters[i], *executed[i]) for i in range(n)]
    open_loop = execute_many(meta, jobs, workers=request.workers)
    replanned = None
    if request.replan and model is not None and model.per_primitive:
        assert request.checkpoint is not None
        replan_jobs = [
            ReplanJob(
                int(index[i]),
                parameters[i],
                demos[i, : spec.observed],
                request.seed + int(index[i]),
            )
            for i in range(n)
        ]
        replanned = list(
            replan_many(
                meta,
                request.checkpoint,
                request.planner,
                replan_jobs,
                samples=request.samples,
                seed=request.seed,
                workers=request.workers,
            )
        )
    gifs: dict[int, str] = {}
    if request.gifs:
        rendered = execute_many(meta, jobs[: request.gifs], workers=request.workers, render=True)
        for job, result in zip(jobs, rendered):
            if result.frames:
                name = f"rollouts/{job[0]}.gif"
                _write_gif(request.out / name, result.frames)
                gifs[job[0]] = name

    rollouts = []
    for i, result in enumerate(open_loop):
        entry = {
            "index": int(index[i]),
            "success": bool(result.success),
            "reason": result.reason,
            "replanned_success": None if replanned is None else bool(replanned[i].success),
            "replanned_reason": None if replanned is None else replanned[i].reason,
            "gif": gifs.get(int(index[i])),
        }
        if projections:
            entry["sequence"] = [spec.primitive_names[p] for p in projections[i].sequence]
        if replanned is not None:
            entry["replanned_sequence"] = [spec.primitive_names[p] for p in replanned[i].sequence]
        rollouts.append(entry)
    success = {
        "open_loop": Rate(sum(r.success for r in open_loop), n).to_dict(),
        "replanned": None
        if replanned is None
        else Rate(sum(r.success for r in replanned), n).to_dict(),
    }

    result: dict[str, Any] = {
        "schema": SCHEMA,
        "task": meta.task,
        "label": request.label or default_label(model, planner),
        "variant": EXPERT if model is None else getattr(model, "variant", type(model).__name__),
        "uses_planner": planner is not None,
        "checkpoint": None if request.checkpoint is None else str(request.checkpoint),
        "planner_checkpoint": None if request.planner is None else str(request.planner),
        "train_run": _run_dir(request.checkpoint),
        "planner_run": _run_dir(request.planner),
        "test_path": str(request.test_path),
        "num_starts": n,
        "samples": request.samples if model is not None else 0,
        "seed": request.seed,
        "errors": errors,
        "errors_by_primitive": by_primitive,
        "success": success,
        "planner_accuracy": accuracy,
        "planner_confusion": confusion,
        "baseline_fit": model.fit_report() if isinstance(model, TrajectoryBaseline) else None,
        "rollouts": rollouts,
        "command": request.command,
        "versions": package_versions(),
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - started, 2),
    }
    np.savez_compressed(
        request.out / "projections.npz",
        index=index.astype(np.int64),
        demo=demos.astype(np.float32),
        mean=mean.astype(np.float32),
        std=std.astype(np.float32),
        primitive=predicted_primitive.astype(np.int64),
        true_primitive=spec.tick_primitive().astype(np.int64),
        feature_names=np.asarray(spec.feature_names),
        primitive_names=np.asarray(spec.primitive_names),
    )
    (request.out / "evaluation.json").write_text(json.dumps(result, indent=2) + "\n")
    (request.out / "evaluation.md").write_text(markdown_report([result]))
    return result


# -- tables ------------------------------------------------------------------------------------
def _pct(rate: dict[str, Any] | None) -> str:
    if rate is None:
        return "—"
    low, high = rate["ci95"]
    count = f"{rate['successes']}/{rate['trials']}"
    return f"{100 * rate['rate']:.0f} % [{100 * low:.0f}, {100 * high:.0f}] ({count})"


def _cell(mean: float, std: float) -> str:
    return "—" if np.isnan(mean) else f"{mean:.2f} ± {std:.2f}"


def comparison_table(results: list[dict[str, Any]]) -> str:
    """The paper's table (error per primitive or phase, cm) with success rates, as Markdown."""
    if not results:
        return ""
    names = results[0]["errors"]["names"]
    unit = results[0]["errors"]["group_by"]
    head = ["model", *names, "all", "success (open loop)", "success (re-planned)", "planner acc."]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        e = r["errors"]
        if e["names"] != names:
            raise HdrilError(f"{r['label']}: its {unit}s differ from the first result's")
        cells = [_cell(m, s) for m, s in zip(e["mean_cm"], e["std_cm"])]
        cells.append(_cell(e["all_mean_cm"], e["all_std_cm"]))
        acc = r.get("planner_accuracy")
        cells += [
            _pct(r["success"]["open_loop"]),
            _pct(r["success"].get("replanned")),
            "—" if acc is None else f"{100 * acc:.1f} %",
        ]
        lines.append("| " + " | ".join([r["label"], *cells]) + " |")
    return "\n".join(lines) + "\n"


def markdown_report(results: list[dict[str, Any]]) -> str:
    first = results[0]
    unit = first["errors"]["group_by"]
    return (
        f"# Evaluation: {first['task']}, {first['num_starts']} held-out starts\n\n"
        f"Trajectory error per {unit}: Euclidean distance of both grippers' positions, mean ± one "
        "s.d. over predicted ticks, in cm. Success: the task's own check after executing the "
        "projection with IK, with a 95 % Wilson interval.\n\n"
        + comparison_table(results)
        + "\n"
        + "\n".join(f"- {r['label']}: `{r['command']}`" for r in results)
        + "\n"
    )
