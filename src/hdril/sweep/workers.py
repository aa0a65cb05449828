"""Running a sweep: W worker processes sharing one study and one trial budget.

Each worker is a separate process (spawned, so torch starts clean) that opens the storage itself
and loops: while the study holds fewer than ``--trials`` counted trials, run one more. The check
before a trial can race with another worker's; the trial-number check inside the objective then
settles it exactly (see :mod:`hdril.sweep.study`), so ``--trials`` is respected across any number
of workers and machines. A worker uses ``threads`` torch threads (default: the cores divided
among the workers; two one-thread trials side by side beat one two-thread trial on 2 cores).

Running the same command again resumes: the study is loaded, its numbering continues, and only
the missing trials are run. Runs go to ``<run_root>/sweeps/<study>/<task>/<variant>/trial-NNNN``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hdril.errors import HdrilError
from hdril.run_dirs import study_root
from hdril.sweep.recipes import enqueue_recipes, read_recipe
from hdril.sweep.score import parse_score
from hdril.sweep.space import SearchSpace, check_config_keys, check_study_name, load_space
from hdril.sweep.storage import default_storage, describe, normalize_url, open_storage

log = logging.getLogger("hdril.sweep")
_QUIET_LOGGERS = ("lightning.pytorch", "lightning.fabric", "pytorch_lightning", "lightning")


@dataclass(frozen=True)
class SweepRequest:
    """What ``hdril sweep SPACE.yaml ...`` asks for."""

    space: str
    trials: int
    workers: int = 1
    storage: str | None = None  # default: SQLite under the run root
    study: str | None = None  # default: the space's study name
    run_root: str = "runs"
    threads: int | None = None  # torch threads per worker; default cores // workers
    configs: Sequence[str] = ()  # more -c files for every trial (not exported)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # --set KEY=VALUE (not exported)
    enqueue: Sequence[str] = ()  # recipe files tried as trials before sampling (--enqueue)
    score: str | None = None  # --score: replaces the space file's (hdril.sweep.score)

    @property
    def storage_url(self) -> str:
        return normalize_url(
            self.storage if self.storage is not None else default_storage(self.run_root)
        )


@dataclass(frozen=True)
class SweepOutcome:
    study: str
    storage: str  # password hidden
    counted_before: int
    counted_after: int
    target: int
    exit_codes: tuple[int, ...]


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def threads_per_worker(workers: int, threads: int | None) -> int:
    return threads if threads is not None else max(1, available_cores() // workers)


class _NoInterruptTraceback(logging.Filter):
    """Optuna logs the traceback of whatever ended a trial; for Ctrl-C that is one traceback per
    worker of no use to anyone (the trial is failed and its place run again on resume)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt):
            record.exc_info = None
            record.exc_text = None
            record.msg = f"{record.msg} (interrupted)"
        return True


@contextmanager
def _trial_environment(threads: int | None) -> Any:
    """Torch threads and quiet Lightning logs for the trials in this process; restored after."""
    import torch

    before_threads = torch.get_num_threads()
    before_levels = {name: logging.getLogger(name).level for name in _QUIET_LOGGERS}
    if threads is not None:
        torch.set_num_threads(threads)
    for name in _QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    import optuna  # noqa: F401  (its log handler exists once it is imported)

    quiet = _NoInterruptTraceback()
    optuna_handlers = list(logging.getLogger("optuna").handlers)
    for handler in optuna_handlers:
        handler.addFilter(quiet)
    added = None
    if not log.handlers:
        added = logging.StreamHandler(sys.stderr)
        added.setFormatter(logging.Formatter("[hdril sweep] %(message)s"))
        log.addHandler(added)
        log.setLevel(logging.INFO)
    try:
        yield
    finally:
        for handler in optuna_handlers:
            handler.removeFilter(quiet)
        torch.set_num_threads(before_threads)
        for name, level in before_levels.items():
            logging.getLogger(name).setLevel(level)
        if added is not None:
            log.removeHandler(added)


def _space_and_name(request: SweepRequest) -> tuple[SearchSpace, str]:
    space = load_space(request.space)
    if request.score is not None:
        space = replace(space, score=parse_score(request.score, "--score"))
    return space, check_study_name(request.study or space.default_study_name())


def prepare(request: SweepRequest) -> tuple[SearchSpace, str, int]:
    """Check everything once, before any worker starts; create or load the study.

    Returns (space, study name, counted trials already in the study).
    """
    from hdril.sweep import study as S

    if request.trials < 1:
        raise HdrilError(f"--trials must be at least 1, got {request.trials}")
    if request.workers < 1:
        raise HdrilError(f"--workers must be at least 1, got {request.workers}")
    if request.threads is not None and request.threads < 1:
        raise HdrilError(f"--threads must be at least 1, got {request.threads}")
    for config in request.configs:
        if not Path(config).is_file():
            raise HdrilError(f"-c {config}: no such config file")
    space, name = _space_and_name(request)
    check_config_keys(space, request.configs, request.overrides)
    recipes = [read_recipe(path, space) for path in request.enqueue]
    storage = open_storage(request.storage_url)
    study = S.open_study(storage, name, space, base_text=Path(space.base).read_text())
    S.fail_stale(study)  # trials of workers that died since the last run: their places reopen
    already = study.get_trials(deepcopy=False)
    root = study_root(request.run_root, name)
    if not already and root.is_dir() and any(root.iterdir()):
        raise HdrilError(
            f"{root} holds runs of an earlier study named {name!r} that is not in "
            f"{describe(request.storage_url)}; pass another --study or --run-root "
            "(nothing was deleted)"
        )
    for said in enqueue_recipes(study, recipes, request.trials):
        print(f"[hdril sweep] study {name}: {said}", file=sys.stderr, flush=True)
    return space, name, S.counted(study)


def run_worker(request: SweepRequest, index: int, threads: int | None, poll_s: float = 5.0) -> int:
    """One worker's loop in this process; returns the number of trials it started.

    It ends when the budget is full and, on a database storage, no trial is running any more, so
    a trial left RUNNING by a killed worker is failed by the heartbeat and its place run again.
    """
    from hdril.sweep import study as S
    from hdril.sweep.objective import Objective, Surplus, worker_label

    space, name = _space_and_name(request)
    storage = open_storage(request.storage_url)
    study = S.open_study(storage, name, space)
    objective = Objective(
        space=space,
        n_trials=request.trials,
        study_root=study_root(request.run_root, name),
        extra_configs=tuple(request.configs),
        extra_args=dict(request.overrides),
        worker=worker_label(index),
    )
    started = 0
    with _trial_environment(threads):
        while True:
            S.fail_stale(study)
            if S.counted(study) < request.trials:
                study.optimize(objective, n_trials=1, catch=(Surplus,), gc_after_trial=True)
                started += 1
            elif S.has_heartbeat(study) and S.running(study):
                # The budget is full, but someone's trials are still running: wait for them.
                # If their worker died, the heartbeat fails them and their places open again.
                time.sleep(poll_s)
            else:
                return started


def _worker_process(request: SweepRequest, index: int, threads: int) -> None:
    """Entry point of a spawned worker: errors become an exit status, as in the CLI."""
    try:
        run_worker(request, index, threads)
    except HdrilError as exc:
        print(f"hdril: error: worker {index}: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)


def run_sweep(request: SweepRequest) -> SweepOutcome:
    """Run (or resume) the study until it holds ``request.trials`` counted trials.

    One worker runs in this process; more are spawned processes. Raises ``HdrilError`` for bad
    input; ``KeyboardInterrupt`` after the workers have stopped (their running trials are marked
    FAIL, and the next run of the same command runs their places again).
    """
    from hdril.sweep import study as S

    _, name, before = prepare(request)
    url = request.storage_url
    if before >= request.trials:
        log.info(
            "study %s already holds %d trials (--trials %d): nothing to run",
            name,
            before,
            request.trials,
        )
        codes: tuple[int, ...] = ()
    else:
        # No more workers than missing trials: extra ones would only race for the last places.
        workers = min(request.workers, request.trials - before)
        threads = threads_per_worker(workers, request.threads)
        if workers == 1:
            run_worker(request, 0, threads)
            codes = (0,)
        else:
            codes = _run_processes(replace(request, workers=workers), threads)
    study = S.load_existing(open_storage(url, heartbeat=False), name, url)
    return SweepOutcome(
        study=name,
        storage=describe(url),
        counted_before=before,
        counted_after=S.counted(study),
        target=request.trials,
        exit_codes=codes,
    )


def _run_processes(request: SweepRequest, threads: int) -> tuple[int, ...]:
    context = multiprocessing.get_context("spawn")
    processes = [
        context.Process(
            target=_worker_process,
            args=(request, index, threads),
            name=f"hdril-sweep-w{index}",
        )
        for index in range(request.workers)
    ]
    for process in processes:
        process.start()
    try:
        for process in processes:
            process.join()
    except KeyboardInterrupt:
        # The workers got the same Ctrl-C; give them time to mark their trials and exit.
        for process in processes:
            process.join(timeout=60)
            if process.is_alive():
                process.terminate()
                process.join()
        raise
    codes = tuple(int(p.exitcode or 0) for p in processes)
    failed = [c for c in codes if c != 0]
    if failed:
        raise HdrilError(
            f"{len(failed)} of {len(codes)} workers stopped with an error (see above); "
            "run the same command again to resume once it is fixed"
        )
    return codes
