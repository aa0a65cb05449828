"""Many closed-loop rollouts at once: one executor per worker process, results in job order.

The physics is the cost of a rollout and PyBullet is single-threaded, so rollouts run in worker
processes (spawn context, as in ``hdril.data.generate``: no forked PyBullet clients), each owning
one simulator built once from the dataset's generator config. Every rollout starts from a rebuilt
world, so a result does not depend on the worker it ran on nor on the rollouts before it: any
worker count gives bit-for-bit the same results.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hdril.control.executor import (
    RolloutResult,
    TrajectoryExecutor,
    check_parameters,
    check_targets,
)
from hdril.control.jitter import TargetJitter
from hdril.control.tracking import Tracking
from hdril.errors import HdrilError
from hdril.sim.pushes import Push
from hdril.sim.render import Camera
from hdril.sim.tasks import get_task

# (index, start parameters (P,), targets (T, F), primitive id per tick (T,))
Job = tuple[int, np.ndarray, np.ndarray, np.ndarray]
ProgressFn = Callable[[int, int], None]  # done, total


@dataclass(frozen=True)
class ExecutorSpec:
    """What a worker needs to build its own executor; plain values, so it pickles."""

    generator_config: dict[str, Any]
    render: bool = False
    camera: Camera | None = None
    tracking: Tracking | None = None

    def build(self) -> TrajectoryExecutor:
        return TrajectoryExecutor.from_config(
            self.generator_config, render=self.render, camera=self.camera, tracking=self.tracking
        )


def _config_of(meta: Any) -> dict[str, Any]:
    config = meta if isinstance(meta, dict) else getattr(meta, "generator_config", None)
    if not isinstance(config, dict) or "task" not in config:
        raise HdrilError(
            "execute_many needs a dataset's meta (or its generator_config dict) to rebuild the "
            f"simulator, got {type(meta).__name__}"
        )
    return config


def check_jobs(config: dict[str, Any], jobs: Sequence[Job]) -> None:
    """Validate every job in this process, before any worker starts, naming the bad one."""
    try:
        task = get_task(config["task"], config.get("task_config"))
    except (TypeError, ValueError) as exc:
        raise HdrilError(f"bad generator configuration: {exc}") from None
    for position, job in enumerate(jobs):
        try:
            index, parameters, targets, primitives = job
        except (TypeError, ValueError):
            raise HdrilError(
                f"job {position}: expected (index, parameters, targets, primitives)"
            ) from None
        try:
            check_parameters(task, parameters)
            check_targets(task, targets, primitives)
        except HdrilError as exc:
            raise HdrilError(f"rollout job {index}: {exc}") from None


# -- worker side ------------------------------------------------------------------------------
_executor: TrajectoryExecutor | None = None


def _init_worker(spec: ExecutorSpec) -> None:
    global _executor
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _executor = spec.build()


def _rollout(
    executor: TrajectoryExecutor,
    job: Job,
    push: Push | None = None,
    jitter: TargetJitter | None = None,
) -> RolloutResult:
    _, parameters, targets, primitives = job
    return executor.execute(parameters, targets, primitives, push, jitter)


def _work(item: tuple[Job, Push | None, TargetJitter | None]) -> RolloutResult:
    assert _executor is not None
    return _rollout(_executor, *item)


# -- parent side ------------------------------------------------------------------------------
def execute_many(
    meta: Any,
    jobs: Sequence[Job],
    workers: int = 1,
    *,
    render: bool = False,
    camera: Camera | None = None,
    tracking: Tracking | None = None,
    progress: ProgressFn | None = None,
    pushes: Sequence[Push | None] | None = None,
    jitters: Sequence[TargetJitter | None] | None = None,
) -> list[RolloutResult]:
    """Execute every job (index, parameters, targets, primitives); results in job order.

    ``meta`` is a dataset's ``DatasetMeta`` (or its ``generator_config``): the simulator is the
    one the data was generated with. ``workers`` > 1 runs the rollouts in that many processes.
    ``pushes``, one per job (None: that job undisturbed), disturb the rollouts; ``jitters``, one
    per job (None: that job's targets as given), move their commanded positions.
    """
    if workers < 1:
        raise HdrilError(f"workers must be at least 1, got {workers}")
    config = _config_of(meta)
    jobs = list(jobs)
    check_jobs(config, jobs)
    pushes = [None] * len(jobs) if pushes is None else list(pushes)
    if len(pushes) != len(jobs):
        raise HdrilError(f"{len(pushes)} pushes for {len(jobs)} rollout jobs; give one per job")
    jitters = [None] * len(jobs) if jitters is None else list(jitters)
    if len(jitters) != len(jobs):
        raise HdrilError(f"{len(jitters)} jitters for {len(jobs)} rollout jobs; give one per job")
    items = list(zip(jobs, pushes, jitters))
    spec = ExecutorSpec(config, render=render, camera=camera, tracking=tracking)
    results: list[RolloutResult] = []
    if not jobs:
        return results
    if workers == 1 or len(jobs) == 1:
        executor = spec.build()
        try:
            for item in items:
                results.append(_rollout(executor, *item))
                if progress:
                    progress(len(results), len(jobs))
        finally:
            executor.close()
        return results
    context = multiprocessing.get_context("spawn")
    processes = min(workers, len(jobs))
    with context.Pool(processes, initializer=_init_worker, initargs=(spec,)) as pool:
        for result in pool.imap(_work, items, chunksize=1):
            results.append(result)
            if progress:
                progress(len(results), len(jobs))
    return results
