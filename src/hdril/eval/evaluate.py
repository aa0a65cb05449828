"""``hdril evaluate``: the paper's two questions for one variant on one test file.

1. How far are the projected trajectories from the demonstrations? Per primitive (per phase for a
   task with several phases) the Euclidean error of both grippers' positions, mean ± one s.d. in
   cm over every predicted tick of every held-out start (design §6).
2. How often does executing them succeed? The projected gripper poses tracked by IK in the
   simulator from the same start, judged by the task's own check: open loop, and re-planned
   (Multi models: each primitive re-projected from the simulator's actual states).

Without a checkpoint the demonstrations themselves are executed through the same control path:
the scripted expert's upper bound (its trajectory error is zero by construction).

:func:`evaluate` runs three steps: :func:`project` (the model's trajectories from every held-out
start), :func:`execute` (those trajectories in the simulator) and :func:`record` (the numbers),
then hands them to ``hdril.eval.results.write_evaluation``, which owns the directory's files.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hdril.control import DEFAULT_JITTER_M, execute_many, execution_jitter
from hdril.control.executor import RolloutResult
from hdril.data.reader import DemoDataset, require_finite
from hdril.data.schema import DatasetMeta
from hdril.data.spec import DataSpec
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.eval.closed_loop import ReplanJob, ReplanResult, replan_many
from hdril.eval.hands import hand_error_table
from hdril.eval.projection import Chooser, Projection, Projector, planner_accuracy
from hdril.eval.stats import Rate, RepeatedRate
from hdril.models import catalog
from hdril.models.base import DynamicsModel
from hdril.models.baselines import TrajectoryBaseline
from hdril.models.loading import load_checkpoint
from hdril.models.metrics import grouped_error, tick_error_cm
from hdril.orders import PLANNER_ORDERS, PlannerOrders
from hdril.run_dirs import run_of
from hdril.sim.pushes import Push, PushRule, push_rng
from hdril.sim.tasks import get_task, task_class


@dataclass
class EvaluationRequest:
    """What to evaluate and where the results go.

    ``checkpoint`` None evaluates the expert's recorded trajectories. ``gifs`` renders the first
    N rollouts (open loop, or re-planned when that mode runs). ``max_starts`` uses the first N
    test demos (quick runs). Seeds: start ``i`` draws its latent samples from ``seed + index``.
    ``executions`` > 1 executes every start that many times, open loop and re-planned, the first
    as predicted and each other with its targets jittered by ``jitter_m`` (a seeded normal draw
    per position coordinate, ``hdril.control.jitter``; the same prediction and latent samples):
    each start's success fraction.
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
    pushes: int | None = None  # push seed (hdril.sim.pushes); None: undisturbed execution
    planner_orders: PlannerOrders = "free"  # what the planner may choose (Projector)
    executions: int = 1
    jitter_m: float = DEFAULT_JITTER_M
    command: str = field(default_factory=lambda: shlex.join(["hdril", *sys.argv[1:]]))

    def check(self) -> None:
        if not 1 <= self.samples <= 10_000:
            raise HdrilError(f"--samples must be between 1 and 10000, got {self.samples}")
        if not 1 <= self.workers <= 512:
            raise HdrilError(f"--workers must be between 1 and 512, got {self.workers}")
        if not 0 <= self.gifs <= 10_000:
            raise HdrilError(f"--gifs must be between 0 and 10000, got {self.gifs}")
        if not 0 <= self.seed <= 2**32 - 1:
            raise HdrilError(f"--seed must be between 0 and {2**32 - 1}, got {self.seed}")
        if self.pushes is not None and not 0 <= self.pushes <= 2**32 - 1:
            raise HdrilError(f"--pushes must be between 0 and {2**32 - 1}, got {self.pushes}")
        if not 1 <= self.executions <= 1000:
            raise HdrilError(f"--executions must be between 1 and 1000, got {self.executions}")
        if not (math.isfinite(self.jitter_m) and 0 < self.jitter_m <= MAX_JITTER_M):
            raise HdrilError(
                f"--jitter must be a number of metres in (0, {MAX_JITTER_M}], got {self.jitter_m} "
                "(a jitter is meant to be far below any model's error; a disturbance is a push)"
            )
        if self.max_starts is not None and self.max_starts < 1:
            raise HdrilError(f"--max-starts must be at least 1, got {self.max_starts}")
        if self.planner is not None and self.checkpoint is None:
            raise HdrilError("--planner needs a dynamics checkpoint (--ckpt) to plan for")
        if self.planner_orders not in PLANNER_ORDERS:
            raise HdrilError(
                f"--planner-orders must be one of {list(PLANNER_ORDERS)}, "
                f"got {self.planner_orders!r}"
            )
        if self.planner_orders != "free" and self.planner is None:
            raise HdrilError(
                f"--planner-orders {self.planner_orders} constrains a planner: pass --planner"
            )


MAX_JITTER_M = 1e-3  # a millimetre: beyond it a jitter would be a disturbance of its own


# What a dynamics checkpoint may hold: a learned variant, or a closed-form baseline.
Predictor = DynamicsModel | TrajectoryBaseline


def default_label(model: Predictor | None, planner: Chooser | None) -> str:
    """The catalogue's label of what is evaluated (HDR-IL for its planner + ResInt Multi)."""
    if model is None:
        return catalog.label(catalog.EXPERT)
    variant = catalog.variant_of(model)
    if planner is None:
        return catalog.label(variant)
    chooser = catalog.variant_of(planner)
    combined = catalog.combined_label((variant, chooser))
    return combined or f"{catalog.label(variant)} + {catalog.label(chooser)}"


def _load_models(request: EvaluationRequest) -> tuple[Predictor | None, Chooser | None]:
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
        if not isinstance(loaded, Chooser):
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
    ran = g >= 0  # a shorter primitive order's padding (PAD) is no demonstrated tick
    errors, g = errors[ran], g[ran]
    mean, std = grouped_error(errors, g, len(names))
    return {
        "names": list(names),
        "mean_cm": [float(v) for v in mean],
        "std_cm": [float(v) for v in std],
        "all_mean_cm": float(errors.mean()),
        "all_std_cm": float(errors.std(unbiased=False)),
    }


@dataclass
class Projected:
    """The held-out starts and what is executed from each: the model's projections, or the
    demonstrations themselves for the expert."""

    meta: DatasetMeta
    spec: DataSpec
    model: Predictor | None
    planner: Chooser | None
    index: np.ndarray  # (N,) demo indices of the starts
    demos: np.ndarray  # (N, T, F)
    parameters: np.ndarray  # (N, P)
    sequence: np.ndarray  # (N,) the primitive order each demo ran
    true_primitive: np.ndarray  # (N, T), PAD past a shorter order's end
    true_phase: np.ndarray  # (N, T)
    mean: np.ndarray  # (N, T, F) projected mean
    std: np.ndarray  # (N, T, F) spread of the latent samples
    predicted_primitive: np.ndarray  # (N, T)
    executed: list[tuple[np.ndarray, np.ndarray]]  # per start: states and primitive per tick
    projections: list[Projection] = field(default_factory=list)  # empty for the expert

    @property
    def num_starts(self) -> int:
        return len(self.index)

    def jobs(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        return [
            (int(self.index[i]), self.parameters[i], *self.executed[i])
            for i in range(self.num_starts)
        ]


@dataclass
class Executed:
    """The closed-loop outcomes: open loop per start, re-planned (Multi models) and rendered."""

    open_loop: list[RolloutResult]
    replanned: list[ReplanResult] | None
    frames: dict[int, list[np.ndarray]]  # test index -> GIF frames
    pushes: list[Push] | None = None  # per start, what disturbed it (``--pushes``)
    # per start, the outcome of every execution (``--executions``), the first the one above
    repeated_open_loop: list[list[bool]] | None = None
    repeated_replanned: list[list[bool]] | None = None


def push_rule_of(meta: DatasetMeta) -> PushRule:
    """The push rule of the task the data was generated with, or a clear error."""
    try:
        task = task_class(meta.task)
    except ValueError as exc:
        raise HdrilError(f"--pushes: {exc}") from None
    if task.push_rule is None:
        raise HdrilError(f"--pushes: task {meta.task!r} declares no pushes (no push_rule)")
    return task.push_rule


def draw_pushes(meta: DatasetMeta, index: np.ndarray, seed: int) -> list[Push]:
    """Start ``index[i]``'s push under push seed ``seed``: the same for every model evaluated."""
    push_rule_of(meta)
    config = meta.generator_config
    try:
        task = get_task(config["task"], config.get("task_config"))
        return [task.draw_push(push_rng(seed, int(i))) for i in index]
    except (KeyError, TypeError, ValueError) as exc:
        raise HdrilError(f"--pushes: {exc}") from None


StageProgress = Callable[[str, int, int], None]  # stage, done, total


def _stage(progress: StageProgress | None, stage: str) -> Callable[[int, int], None] | None:
    return None if progress is None else (lambda done, total: progress(stage, done, total))


def data_digest(demos: np.ndarray, sequence: np.ndarray) -> str:
    """A short hash of the evaluated demonstrations' states and primitive orders (float32 and
    int64 bytes): equal for the same data, whatever file or path holds it."""
    digest = hashlib.sha256(np.ascontiguousarray(demos, dtype=np.float32).tobytes())
    digest.update(np.ascontiguousarray(sequence, dtype=np.int64).tobytes())
    return digest.hexdigest()[:16]


def project(
    request: EvaluationRequest, overwrite: bool = False, progress: StageProgress | None = None
) -> Projected:
    """Read the test file and models, check they fit, and project every start."""
    request.check()
    dataset = DemoDataset(request.test_path)
    meta = dataset.meta
    if request.task is not None and request.task != meta.task:
        raise HdrilError(f"{request.test_path}: a {meta.task} dataset, not {request.task}")
    arrays = dataset.load(("states", "primitive", "phase", "parameters", "sequence"))
    if len(arrays) == 0:
        raise HdrilError(f"{request.test_path}: holds no demos")
    require_finite(request.test_path, arrays, ("states", "parameters"))
    n = len(arrays) if request.max_starts is None else min(request.max_starts, len(arrays))
    demos, parameters, index = arrays.states[:n], arrays.parameters[:n], arrays.index[:n]
    true_primitive, true_phase = arrays.primitive[:n], arrays.phase[:n]
    sequence = arrays.sequence[:n].astype(np.int64)
    model, planner = _load_models(request)
    spec = model.spec if model is not None else DataSpec.from_meta(meta)
    why = spec.compatible_with(meta)
    if why:
        raise HdrilError(f"{request.test_path}: does not match the model's data: {why}")
    if results.is_evaluation_dir(request.out) and not overwrite:
        raise HdrilError(
            f"{request.out} already holds an evaluation; choose another --out or pass --overwrite"
        )

    projections: list[Projection] = []
    if model is None:
        mean, std = demos.astype(np.float64), np.zeros_like(demos, dtype=np.float64)
        predicted_primitive = true_primitive.astype(np.int64)
        ran = [meta.sequence_ticks(int(s)) for s in sequence]  # not the padding after
        executed = [
            (demos[i, : ran[i]], true_primitive[i, : ran[i]].astype(np.int64)) for i in range(n)
        ]
    else:
        projector = Projector(
            model,
            planner,
            samples=request.samples,
            seed=request.seed,
            planner_orders=request.planner_orders,
        )
        k = spec.observed
        for i in range(n):
            start, seed = demos[i, :k], request.seed + int(index[i])
            projections.append(projector.project(start, seed=seed, sequence=int(sequence[i])))
            if progress:
                progress("project", i + 1, n)
        if not all(np.isfinite(p.executed).all() for p in projections):
            raise HdrilError(
                f"{request.checkpoint}: the model's projections hold NaN or infinite values "
                "(a diverged checkpoint?); nothing was written"
            )
        mean = np.stack([p.mean for p in projections])
        std = np.stack([p.std for p in projections])
        predicted_primitive = np.stack([p.primitive for p in projections])
        executed = [(p.executed, p.executed_primitive) for p in projections]
    return Projected(
        meta,
        spec,
        model,
        planner,
        index,
        demos,
        parameters,
        sequence,
        true_primitive,
        true_phase,
        mean,
        std,
        predicted_primitive,
        executed,
        projections,
    )


def execute(
    request: EvaluationRequest, projected: Projected, progress: StageProgress | None = None
) -> Executed:
    """Track every projection in the simulator: open loop, re-planned, and the GIFs asked for."""
    p, meta = projected, projected.meta
    jobs = p.jobs()
    pushes = None if request.pushes is None else draw_pushes(meta, p.index, request.pushes)
    open_loop = list(
        execute_many(
            meta,
            jobs,
            workers=request.workers,
            progress=_stage(progress, "open loop"),
            pushes=pushes,
        )
    )
    replans = request.replan and p.model is not None and p.model.per_primitive
    stage = _stage(progress, "re-planned")
    replanned = _replan(request, p, pushes, range(1), stage) if replans else None
    repeated_open_loop = repeated_replanned = None
    if request.executions > 1:
        repeated_open_loop = [[bool(r.success)] for r in open_loop]
        extra = range(1, request.executions)
        jitters = [
            execution_jitter(request.seed, int(i), e, request.jitter_m)
            for e in extra
            for i in p.index
        ]
        again = execute_many(
            meta,
            jobs * len(extra),
            workers=request.workers,
            progress=_stage(progress, "open loop, jittered"),
            pushes=None if pushes is None else pushes * len(extra),
            jitters=jitters,
        )
        for k, result in enumerate(again):
            repeated_open_loop[k % p.num_starts].append(bool(result.success))
        if replanned is not None:
            repeated_replanned = [[bool(r.success)] for r in replanned]
            stage = _stage(progress, "re-planned, jittered")
            for k, result in enumerate(_replan(request, p, pushes, extra, stage)):
                repeated_replanned[k % p.num_starts].append(bool(result.success))
    frames: dict[int, list[np.ndarray]] = {}
    if request.gifs:
        rendered = execute_many(
            meta,
            jobs[: request.gifs],
            workers=request.workers,
            render=True,
            progress=_stage(progress, "gifs"),
            pushes=None if pushes is None else pushes[: request.gifs],
        )
        for job, result in zip(jobs, rendered):
            if result.frames:
                frames[job[0]] = result.frames
    return Executed(open_loop, replanned, frames, pushes, repeated_open_loop, repeated_replanned)


def _replan(
    request: EvaluationRequest,
    p: Projected,
    pushes: list[Push] | None,
    executions: range,
    progress: Callable[[int, int], None] | None,
) -> list[ReplanResult]:
    """Re-planned rollouts of every start, once per execution number in ``executions`` (0: as
    predicted; others jittered), in execution-major order. Every execution of a start draws the
    same latent samples: only the jitter tells them apart."""
    assert request.checkpoint is not None
    replan_jobs = [
        ReplanJob(
            int(p.index[i]),
            p.parameters[i],
            p.demos[i, : p.spec.observed],
            request.seed + int(p.index[i]),
            None if pushes is None else pushes[i],
            int(p.sequence[i]),
            execution_jitter(request.seed, int(p.index[i]), e, request.jitter_m),
        )
        for e in executions
        for i in range(p.num_starts)
    ]
    out: list[ReplanResult] = []
    for result in replan_many(
        p.meta,
        request.checkpoint,
        request.planner,
        replan_jobs,
        samples=request.samples,
        seed=request.seed,
        workers=request.workers,
        planner_orders=request.planner_orders,
    ):
        out.append(result)
        if progress:
            progress(len(out), len(replan_jobs))
    return out


def record(
    request: EvaluationRequest, projected: Projected, executed: Executed, wall_s: float
) -> dict[str, Any]:
    """The ``evaluation.json`` content (``hdril.eval.results`` reads it back as an EvalRun)."""
    p, spec, model, planner = projected, projected.spec, projected.model, projected.planner
    n = p.num_starts
    multi_phase = len(spec.phase_names) > 1
    by_primitive = error_table(spec, p.mean, p.demos, p.true_primitive, list(spec.primitive_names))
    by_phase = error_table(spec, p.mean, p.demos, p.true_phase, list(spec.phase_names))
    group_by = "phase" if multi_phase else "primitive"
    errors = {"group_by": group_by} | (by_phase if multi_phase else by_primitive)
    groups = p.true_phase if multi_phase else p.true_primitive
    between_hands = hand_error_table(spec, p.mean, p.demos, groups, group_by)

    accuracy = confusion = None
    if planner is not None:
        value, matrix = planner_accuracy(
            [q.decisions for q in p.projections],
            spec.num_primitives,
            [spec.primitive_sequences[int(s)] for s in p.sequence],
        )
        accuracy = value
        confusion = {"labels": [*spec.primitive_names, "done"], "matrix": matrix.tolist()}

    open_loop, replanned = executed.open_loop, executed.replanned
    rollouts = []
    for i, result in enumerate(open_loop):
        index, s = int(p.index[i]), int(p.sequence[i])
        entry = {
            "index": index,
            "success": bool(result.success),
            "reason": result.reason,
            "replanned_success": None if replanned is None else bool(replanned[i].success),
            "replanned_reason": None if replanned is None else replanned[i].reason,
            "gif": results.gif_name(index) if index in executed.frames else None,
        }
        entry["true_sequence"] = [spec.primitive_names[q] for q in spec.primitive_sequences[s]]
        if p.projections:
            entry["sequence"] = [spec.primitive_names[q] for q in p.projections[i].sequence]
        if replanned is not None:
            entry["replanned_sequence"] = [spec.primitive_names[q] for q in replanned[i].sequence]
        if executed.pushes is not None:
            entry["push"] = executed.pushes[i].to_dict()
        if executed.repeated_open_loop is not None:
            entry["executions"] = executed.repeated_open_loop[i]
            if executed.repeated_replanned is not None:
                entry["replanned_executions"] = executed.repeated_replanned[i]
        rollouts.append(entry)
    success = {
        "open_loop": Rate(sum(r.success for r in open_loop), n).to_dict(),
        "replanned": None
        if replanned is None
        else Rate(sum(r.success for r in replanned), n).to_dict(),
    }

    def repeated_rate(outcomes: list[list[bool]] | None) -> dict[str, object] | None:
        return (
            None
            if outcomes is None
            else RepeatedRate.from_outcomes(outcomes, request.jitter_m).to_dict()
        )

    repeated = None
    if executed.repeated_open_loop is not None:
        repeated = {
            "open_loop": repeated_rate(executed.repeated_open_loop),
            "replanned": repeated_rate(executed.repeated_replanned),
        }
    pushes = None
    notes = [] if request.planner_orders == "free" else [f"{request.planner_orders} orders"]
    if getattr(planner, "reads_progress", False):
        notes.insert(0, "planner told what ran")
    if request.pushes is not None:
        rule = dataclasses.asdict(push_rule_of(p.meta))
        pushes = {"seed": request.pushes, "rule": rule}
        notes.append("pushed")
    label = default_label(model, planner) + (f" ({', '.join(notes)})" if notes else "")
    label = request.label or label
    return {
        "schema": results.SCHEMA,
        "task": p.meta.task,
        "label": label,
        "variant": catalog.EXPERT if model is None else catalog.variant_of(model),
        "uses_planner": planner is not None,
        "checkpoint": None if request.checkpoint is None else str(request.checkpoint),
        "planner_checkpoint": None if request.planner is None else str(request.planner),
        "train_run": _run_dir(request.checkpoint),
        "planner_run": _run_dir(request.planner),
        "test_path": str(request.test_path),
        # the held-out demonstrations' content: two files of one path (data regenerated on
        # another machine) are told apart, so their starts are never paired as the same trials
        "test_digest": data_digest(p.demos, p.sequence),
        "num_starts": n,
        "samples": request.samples if model is not None else 0,
        "seed": request.seed,
        "pushes": pushes,
        "errors": errors,
        "errors_by_primitive": by_primitive,
        "errors_between_hands": between_hands,
        "success": success,
        # --executions: each start's success fraction over jittered executions; None: one each
        "repeated": repeated,
        # where the executed primitive order comes from: what chose it (the planner, or its
        # baseline), or "true": the start's own order, given rather than predicted
        "order_source": catalog.variant_of(planner) if planner is not None else "true",
        "planner_orders": request.planner_orders if planner is not None else None,
        "primitive_orders": [
            {"order": spec.order_name(s), "starts": int((p.sequence == s).sum())}
            for s in range(spec.num_sequences)
        ],
        "planner_accuracy": accuracy,
        "planner_confusion": confusion,
        "baseline_fit": model.fit_report() if isinstance(model, TrajectoryBaseline) else None,
        "rollouts": rollouts,
        "command": request.command,
        "versions": results.package_versions(),
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(wall_s, 2),
    }


def evaluate(
    request: EvaluationRequest, overwrite: bool = False, progress: StageProgress | None = None
) -> dict[str, Any]:
    """Run the evaluation and write its directory; returns the ``evaluation.json`` content.

    ``progress`` hears (stage, done, total) after every projection and rollout, stages being
    ``project``, ``open loop``, ``re-planned`` and ``gifs``.
    """
    started = time.perf_counter()
    projected = project(request, overwrite, progress)
    executed = execute(request, projected, progress)
    content = record(request, projected, executed, time.perf_counter() - started)
    p = projected
    trajectories = results.Projections(
        index=p.index,
        demo=p.demos,
        mean=p.mean,
        std=p.std,
        primitive=p.predicted_primitive,
        true_primitive=p.true_primitive.astype(np.int64),
        feature_names=tuple(p.spec.feature_names),
        primitive_names=tuple(p.spec.primitive_names),
    )
    results.write_evaluation(request.out, content, trajectories, executed.frames)
    return content
