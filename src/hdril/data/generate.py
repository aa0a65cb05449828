"""Parallel, seeded, resumable demonstration generation into a dataset file.

Worker processes each own one simulator; the parent process is the only writer and appends each
demo the moment it arrives. Demo ``i`` of a split is simulated from the seed spawned from
(root seed, split, i, attempt); a failed attempt is counted, recorded and retried with the next
attempt number, so the same command always produces the same demos, whatever the worker count.
"""

from __future__ import annotations

import dataclasses
import fcntl
import multiprocessing
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from hdril.data.reader import DemoDataset, check_header
from hdril.data.schema import (
    FORMAT_VERSION,
    PAD,
    DatasetMeta,
    code_version,
    config_fingerprint,
    planned_indices,
)
from hdril.data.writer import DatasetWriter
from hdril.errors import HdrilError
from hdril.paths import check_output_path
from hdril.sim.episode import DemoGenerator, Episode
from hdril.sim.seeding import demo_seed_value, split_code
from hdril.sim.tasks import TASKS, build_config, task_class


@dataclass(frozen=True)
class GeneratorSpec:
    """Everything that determines the simulated demos (and must match when resuming/merging)."""

    task: str
    task_config: dict[str, Any] = field(default_factory=dict)
    physics: dict[str, Any] = field(default_factory=dict)
    rig: dict[str, Any] = field(default_factory=dict)

    def resolved(self) -> dict[str, Any]:
        """The full config with every default filled in, as stored in the dataset."""
        task_cls = task_class(self.task)
        task_cfg = build_config(TASKS[self.task][1], self.task_config)
        return _plain(
            {
                "task": task_cls.name,
                "task_config": dataclasses.asdict(task_cfg),
                "physics": dataclasses.asdict(task_cls.physics(self.physics)),
                "rig": dataclasses.asdict(task_cls.rig(self.rig)),
            }
        )

    @classmethod
    def from_resolved(cls, config: dict[str, Any]) -> GeneratorSpec:
        return cls(config["task"], config["task_config"], config["physics"], config["rig"])

    def make_generator(self, *, visual: bool = False) -> DemoGenerator:
        return DemoGenerator(
            self.task,
            self.task_config,
            task_class(self.task).physics(self.physics),
            task_class(self.task).rig(self.rig),
            visual=visual,
        )


def _plain(value: Any) -> Any:
    """JSON-friendly copy: tuples to lists, enums to their values."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Enum):
        return value.value
    return value


@dataclass(frozen=True)
class GenerateRequest:
    spec: GeneratorSpec
    split: str
    demos: int
    out: Path
    seed: int = 0
    workers: int = 1
    shard: tuple[int, int] = (1, 1)
    max_attempts: int = 25
    overwrite: bool = False


@dataclass
class GenerateResult:
    path: Path
    written: int
    attempts: int
    successes: int
    seconds: float
    total_demos: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.attempts if self.attempts else float("nan")


@dataclass
class DemoOutcome:
    """A worker's answer for one demo index: the successful episode and the failures before."""

    index: int
    attempt: int
    seed: int
    episode: Episode
    failures: list[tuple[int, int, str]]


def parse_shard(text: str) -> tuple[int, int]:
    """'K/N' with 1 <= K <= N, e.g. '2/4' is the second of four shards."""
    try:
        k_text, n_text = text.split("/")
        k, n = int(k_text), int(n_text)
    except ValueError:
        raise HdrilError(f"--shard must look like K/N (e.g. 1/4), got {text!r}") from None
    if not 1 <= k <= n:
        raise HdrilError(f"--shard {text}: need 1 <= K <= N")
    return k, n


# -- worker side ------------------------------------------------------------------------------
_worker: DemoGenerator | None = None
_worker_job: tuple[int, str, int] | None = None


def _init_worker(spec: GeneratorSpec, seed: int, split: str, max_attempts: int) -> None:
    global _worker, _worker_job
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _worker = spec.make_generator()
    _worker_job = (seed, split, max_attempts)


def simulate_demo(
    generator: DemoGenerator, seed: int, split: str, index: int, max_attempts: int
) -> DemoOutcome:
    failures: list[tuple[int, int, str]] = []
    for attempt in range(max_attempts):
        episode = generator.run(seed, split, index, attempt)
        if episode.success:
            return DemoOutcome(
                index, attempt, demo_seed_value(seed, split, index, attempt), episode, failures
            )
        failures.append((index, attempt, episode.reason))
    reasons = "; ".join(r for _, _, r in failures[-3:])
    raise HdrilError(
        f"demo {index}: the expert failed {max_attempts} attempts in a row ({reasons}); "
        "the task configuration is probably unreachable"
    )


def _work(index: int) -> DemoOutcome:
    assert _worker is not None and _worker_job is not None
    seed, split, max_attempts = _worker_job
    return simulate_demo(_worker, seed, split, index, max_attempts)


def _outcomes(request: GenerateRequest, missing: list[int]) -> Iterator[DemoOutcome]:
    if request.workers <= 1:
        generator = request.spec.make_generator()
        try:
            for index in missing:
                yield simulate_demo(
                    generator, request.seed, request.split, index, request.max_attempts
                )
        finally:
            generator.close()
        return
    context = multiprocessing.get_context("spawn")
    initargs = (request.spec, request.seed, request.split, request.max_attempts)
    with context.Pool(request.workers, initializer=_init_worker, initargs=initargs) as pool:
        yield from pool.imap_unordered(_work, missing, chunksize=1)


# -- parent side ------------------------------------------------------------------------------
def demo_record(outcome: DemoOutcome, num_ticks: int) -> dict[str, Any]:
    """The demo as one file row, padded to the file's ``num_ticks`` (schema: ``PAD``)."""
    e = outcome.episode
    return {
        "states": pad_ticks(e.states, num_ticks),
        "primitive": pad_ticks(e.primitive, num_ticks, fill=PAD),
        "phase": pad_ticks(e.phase, num_ticks, fill=PAD),
        "gripper_closed": pad_ticks(e.gripper_closed, num_ticks),
        "joint_positions": pad_ticks(e.joint_positions, num_ticks),
        "ik_targets": pad_ticks(e.ik_targets, num_ticks),
        "parameters": e.parameters,
        "index": outcome.index,
        "attempt": outcome.attempt,
        "seed": np.uint64(outcome.seed),
        "sequence": np.int8(e.sequence),
    }


def pad_ticks(values: np.ndarray, num_ticks: int, fill: int | None = None) -> np.ndarray:
    """``values`` (T, ...) extended to ``num_ticks`` rows: ``fill``, or its last row repeated."""
    missing = num_ticks - values.shape[0]
    if missing < 0:
        raise HdrilError(f"a demo of {values.shape[0]} ticks is longer than the file's {num_ticks}")
    if missing == 0:
        return values
    tail = np.repeat(values[-1:], missing, axis=0)
    if fill is not None:
        tail = np.full_like(tail, fill)
    return np.concatenate([values, tail])


def new_meta(request: GenerateRequest, resolved: dict[str, Any]) -> DatasetMeta:
    task = task_class(request.spec.task)
    return DatasetMeta(
        format_version=FORMAT_VERSION,
        task=task.name,
        split=request.split,
        root_seed=request.seed,
        target_demos=request.demos,
        shard=request.shard,
        feature_names=task.feature_names(),
        entity_names=task.entity_names(),
        primitive_names=task.primitive_names,
        primitive_ticks=task.primitive_ticks,
        phase_names=task.phase_names,
        primitive_phases=task.primitive_phases,
        primitive_sequences=task.sequences(),
        parameter_names=task.parameter_names,
        generator_config=resolved,
        code_version=code_version(),
        num_demos=0,
        attempts=0,
        successes=0,
    )


def _remove_unused(path: Path) -> None:
    """Delete ``path`` for --overwrite, unless another process has it open through HDF5.

    HDF5 holds an flock on every open file (exclusive for a writer, shared for readers), so
    taking it exclusively proves nobody is using the file; it is held until the unlink.
    """
    if path.is_dir():
        raise HdrilError(f"--out {path} is a directory, not a dataset file")
    try:
        with path.open("rb") as handle:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise HdrilError(
                    f"{path} is in use by another process (HDF5 file lock); --overwrite "
                    "would delete a file that is still being written or read. Wait for it"
                ) from None
            path.unlink()
    except FileNotFoundError:
        return
    except PermissionError as exc:
        raise HdrilError(f"--out {path}: cannot replace it ({exc.strerror})") from None


def _check_same_request(
    request: GenerateRequest, resolved: dict[str, Any], meta: DatasetMeta
) -> None:
    path = request.out
    mismatches = [
        name
        for name, mine, theirs in (
            ("task", request.spec.task, meta.task),
            ("split", request.split, meta.split),
            ("seed", request.seed, meta.root_seed),
            ("shard", tuple(request.shard), tuple(meta.shard)),
            (
                "generator config",
                config_fingerprint(resolved),
                config_fingerprint(meta.generator_config),
            ),
            (
                "primitive sequences",
                task_class(request.spec.task).sequences(),
                meta.primitive_sequences,
            ),
        )
        if mine != theirs
    ]
    if mismatches:
        raise HdrilError(
            f"{path} exists with a different {', '.join(mismatches)}; it was left untouched. "
            "Choose another --out, or pass --overwrite to replace it"
        )


def _complete_file(request: GenerateRequest, resolved: dict[str, Any]) -> DatasetMeta | None:
    """The metadata of an existing file that already holds every demo asked for, else None.

    It only reads: a complete file is never opened for writing, so that a dataset another process
    is reading (HDF5 locks a writer out) can be asked for again, as every ``hdril reproduce`` does.
    """
    path = request.out
    if request.overwrite or not path.exists():
        return None
    dataset = DemoDataset(path)
    _check_same_request(request, resolved, dataset.meta)
    planned = planned_indices(request.demos, request.shard)
    present = dataset.load(("index",)).index
    return None if np.setdiff1d(planned, present).size else dataset.meta


def _open_writer(request: GenerateRequest, resolved: dict[str, Any]) -> DatasetWriter:
    path = request.out
    if path.exists() and request.overwrite:
        _remove_unused(path)
    if not path.exists():
        return DatasetWriter.create(path, new_meta(request, resolved))
    _check_same_request(request, resolved, check_header(path))
    writer = DatasetWriter.resume(path)
    if request.demos > writer.meta.target_demos:
        writer.set_target_demos(request.demos)
    return writer


ProgressFn = Callable[[int, int, int, int], None]  # done, total, attempts, successes
NoticeFn = Callable[[str], None]

# The limits of what the file format stores (int64 seed and counts, int32 attempts) and of sense.
MAX_SEED = 2**63 - 1
MAX_DEMOS = 10_000_000
MAX_ATTEMPTS = 1_000_000
MAX_WORKERS = 512


def check_request(request: GenerateRequest) -> dict[str, Any]:
    """Validate arguments and config before any work; returns the resolved generator config."""
    try:
        split_code(request.split)
    except ValueError as exc:
        raise HdrilError(str(exc)) from None
    if not 1 <= request.demos <= MAX_DEMOS:
        raise HdrilError(f"--demos must be between 1 and {MAX_DEMOS}, got {request.demos}")
    if not 1 <= request.workers <= MAX_WORKERS:
        raise HdrilError(f"--workers must be between 1 and {MAX_WORKERS}, got {request.workers}")
    if not 0 <= request.seed <= MAX_SEED:
        raise HdrilError(f"--seed must be between 0 and {MAX_SEED} (int64), got {request.seed}")
    if not 1 <= request.max_attempts <= MAX_ATTEMPTS:
        raise HdrilError(
            f"--max-attempts must be between 1 and {MAX_ATTEMPTS}, got {request.max_attempts}"
        )
    check_output_path(request.out, "--out", overwrite=True)
    try:
        return request.spec.resolved()
    except (TypeError, ValueError) as exc:
        raise HdrilError(f"bad generator configuration: {exc}") from None


def generate(
    request: GenerateRequest,
    progress: ProgressFn | None = None,
    notice: NoticeFn | None = None,
) -> GenerateResult:
    """Fill ``request.out`` with the missing demos of its shard; returns what was done.

    ``notice`` hears adjustments worth telling the user (fewer workers than asked for).
    """
    resolved = check_request(request)
    start = time.perf_counter()
    complete = _complete_file(request, resolved)
    if complete is not None:
        total = len(planned_indices(request.demos, request.shard))
        if progress:
            progress(total, total, complete.attempts, complete.successes)
        return GenerateResult(
            path=request.out,
            written=0,
            attempts=0,
            successes=0,
            seconds=time.perf_counter() - start,
            total_demos=complete.num_demos,
        )
    with _open_writer(request, resolved) as writer:
        planned = planned_indices(request.demos, request.shard)
        missing = np.setdiff1d(planned, writer.present_indices()).tolist()
        total = len(planned)
        done = total - len(missing)
        attempts0, successes0 = writer.meta.attempts, writer.meta.successes
        if progress:
            progress(done, total, writer.meta.attempts, writer.meta.successes)
        if 0 < len(missing) < request.workers:
            if notice:
                notice(
                    f"--workers {request.workers}: only {len(missing)} demos are missing, "
                    f"starting {len(missing)} simulator process(es)"
                )
            request = dataclasses.replace(request, workers=len(missing))
        for outcome in _outcomes(request, missing):
            writer.append(demo_record(outcome, writer.meta.num_ticks), outcome.failures)
            done += 1
            if progress:
                progress(done, total, writer.meta.attempts, writer.meta.successes)
        return GenerateResult(
            path=request.out,
            written=len(missing),
            attempts=writer.meta.attempts - attempts0,
            successes=writer.meta.successes - successes0,
            seconds=time.perf_counter() - start,
            total_demos=writer.meta.num_demos,
        )
