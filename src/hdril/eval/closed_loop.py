"""Closed-loop rollouts: projected trajectories executed in the simulator, open loop or re-planned.

Open loop: the whole trajectory is projected first (in the calling process, in batches of latent
samples) and the simulator only tracks it, so the workers never need torch.
Re-planned: at every primitive boundary the planner and the next primitive's model read the
simulator's *actual* states so far, so prediction errors do not compound across primitives. Each
worker process then loads its own copy of the checkpoints (one thread each).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdril.control import TargetJitter, TrajectoryExecutor
from hdril.data.schema import DatasetMeta
from hdril.eval.projection import Projector
from hdril.models.loading import load_checkpoint
from hdril.orders import PlannerOrders
from hdril.sim.pushes import Push


@dataclass
class ReplanJob:
    index: int
    parameters: np.ndarray
    observed: np.ndarray  # (k, F): the demo's observed start states
    seed: int
    push: Push | None = None  # a disturbance during execution (hdril.sim.pushes)
    sequence: int = 0  # the start's true primitive order: what runs without a planner
    jitter: TargetJitter | None = None  # moves every commanded position (hdril.control.jitter)


@dataclass
class ReplanResult:
    index: int
    success: bool
    reason: str
    states: np.ndarray  # (L, F) actual states
    sequence: list[int]


def replan_rollout(
    executor: TrajectoryExecutor, projector: Projector, job: ReplanJob
) -> ReplanResult:
    """Execute one start, re-projecting each primitive from the simulator's actual states."""
    projector.reseed(job.seed)
    projector.use_sequence(job.sequence)
    executor.reset(job.parameters, job.push, job.jitter)
    observed = np.asarray(job.observed, dtype=np.float64)
    k = len(observed)
    choice = projector.choose(observed, ())
    sequence: list[int] = []
    if choice >= projector.spec.num_primitives:
        history = executor.run(observed, np.zeros(k, dtype=np.int64))
    else:
        history = executor.run(observed, np.full(k, choice, dtype=np.int64))
        segment = projector.predict(history, choice, first=True)
        while segment is not None:
            sequence.append(segment.primitive)
            actual = executor.run(segment.mean, np.full(len(segment.mean), segment.primitive))
            history = np.concatenate([history, actual])
            _, segment = projector.next_segment(history, sequence)
    outcome = executor.outcome()
    return ReplanResult(job.index, bool(outcome.ok), outcome.reason, history, sequence)


# -- worker processes ----------------------------------------------------------------------------
_WORKER: dict[str, object] = {}


def _init_worker(
    meta: DatasetMeta,
    dynamics: str,
    planner: str | None,
    samples: int,
    seed: int,
    planner_orders: PlannerOrders = "free",
    single_thread: bool = True,
) -> None:
    import torch

    if single_thread:  # worker processes share the cores; the calling process keeps its setting
        torch.set_num_threads(1)
    model = load_checkpoint(dynamics)
    plan = load_checkpoint(planner) if planner else None
    _WORKER["executor"] = TrajectoryExecutor.from_meta(meta)
    _WORKER["projector"] = Projector(
        model,  # type: ignore[arg-type]
        plan,  # type: ignore[arg-type]
        samples=samples,
        seed=seed,
        planner_orders=planner_orders,
    )


def _run_job(job: ReplanJob) -> ReplanResult:
    executor = _WORKER["executor"]
    assert isinstance(executor, TrajectoryExecutor)
    projector = _WORKER["projector"]
    assert isinstance(projector, Projector)
    return replan_rollout(executor, projector, job)


def replan_many(
    meta: DatasetMeta,
    dynamics: Path,
    planner: Path | None,
    jobs: list[ReplanJob],
    *,
    samples: int,
    seed: int,
    workers: int,
    planner_orders: PlannerOrders = "free",
) -> Iterator[ReplanResult]:
    """Re-planned rollouts of ``jobs`` in ``workers`` processes, yielded in job order."""
    init = (meta, str(dynamics), str(planner) if planner else None, samples, seed, planner_orders)
    if workers <= 1:
        _init_worker(*init, single_thread=False)
        for job in jobs:
            yield _run_job(job)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=init) as pool:
        yield from pool.imap(_run_job, jobs)
