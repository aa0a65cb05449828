"""``hdril reproduce``: the paper's comparison, end to end, from one command.

Generates (or reuses) the train and test files, trains every variant of the paper's Table 2 and
the planner with the configs in ``conf/<task>/`` (each a real ``hdril fit`` in its own process),
evaluates all of them on the same held-out starts (HDR-IL = planner + ResInt Multi), adds the
expert's upper bound, and writes one comparison table with the exact commands, seeds and versions.

Baselines: the closed-form ``average``, ``nearest`` and ``ridge`` rows
(``hdril.models.baselines``) are fitted from the same training split and evaluated beside the
learned variants (``--baselines``; none with ``--no-baselines``). They take no scale overlay
(they have no network sizes), no time budget and no training seed: their fit is deterministic.

Seeds: ``--seed`` is the data seed (the generated files) and, alone, also the training and
evaluation seed, as before. ``--seeds 0 1 2`` keeps the data seed fixed and trains every learned
variant and the planner once per training seed (run ``seed<k>``), evaluates each with that seed
(``eval/<row>-seed<k>``; baselines and the expert once, ``eval/<row>``), and adds the mean ± s.d.
over seeds of every figure to the comparison (``hdril.eval.seeds``), per-seed values included.

Scales: ``small`` (a few dozen demos, small networks, minutes: tests of the whole pipeline),
``demo`` (what ``make demo`` shows: 800 table-lift demos, hidden 128, the paper-scale recipe,
1,500 optimiser steps per dynamics model and 400 for the planner; about ten minutes in all on an
idle 2-core CPU) and
``paper`` (the paper's 2,500 / 4,700 training demos and 127 / 281 test starts, Table 1 sizes;
hours).
Fits and evaluations share the ``--jobs`` slots: an evaluation starts once the fits it reads
have ended, so evaluations overlap a long fit instead of waiting for every fit.
Everything is resumable: finished data files, trained runs (their ``last.ckpt``) and finished
evaluations are kept and reused when the same command runs again.
``--compare-only`` runs none of it: it compares the evaluations already recorded (e.g. units
run on other machines and copied into ``eval/``) and names, with their commands, the missing ones.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hdril import run_dirs
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.jsonsafe import write_json
from hdril.models.catalog import (
    BASELINE_ROWS,
    EXPERT,
    HDR_IL,
    NEAREST_ORDER,
    PLANNER,
    TABLE_2,
    entry,
    label,
    learned_names,
    pinned,
)
from hdril.resources import conf_dir as find_conf_dir
from hdril.resources import resolve_shipped
from hdril.sim.tasks import task_class
from hdril.yaml_file import read_yaml

# HDR-IL's row again on a task of several orders, its planner kept to the declared ones
# (hdril evaluate --planner-orders declared)
HDR_IL_DECLARED = f"{HDR_IL}+declared_orders"
# ``--progress-planner``: the planner trained a second time with ``progress_input`` (told the
# primitives run so far), in ``planner/seed<N>-progress``, and HDR-IL's row again with it
PROGRESS = "progress"
PROGRESS_PLANNER = f"{PLANNER}+{PROGRESS}"
HDR_IL_PROGRESS = f"{HDR_IL}+{PROGRESS}"
PUSHED = "-pushed"  # suffix of an evaluation's directory and row under ``--pushes``
TUNED_FAMILIES = ("single", "multi", PLANNER)  # learned families, each with its own recipe


def _is_duration(text: str) -> bool:
    """A positive ``DD:HH:MM:SS`` (Lightning's ``trainer.max_time`` string form)."""
    parts = text.split(":")
    return len(parts) == 4 and all(p.isdigit() for p in parts) and any(map(int, parts))


@dataclass(frozen=True)
class Scale:
    """Data sizes, the overlay configs laid on each family's configs, and time budgets."""

    # by config family (``Task.configs_name``): a task's variants share their family's sizes
    train_demos: dict[str, int]
    test_demos: dict[str, int]
    # learned family (``TUNED_FAMILIES``) -> the overlays laid, in order, on the config of each
    # of its fits and tuning trials (before the family's recipe, so the recipe wins)
    overlays: dict[str, tuple[str, ...]]
    budgets: dict[str, str] = field(default_factory=dict)  # name -> trainer.max_time
    default_budget: str | None = None
    tune_budget: str = "00:00:01:00"  # trainer.max_time of one ``--tune`` trial

    def __post_init__(self) -> None:
        if set(self.overlays) != set(TUNED_FAMILIES):
            raise ValueError(f"a scale's overlays name each of {TUNED_FAMILIES}: {self.overlays}")


SCALES = {
    "small": Scale(
        {"table_lift": 48, "peg_in_hole": 16},
        {"table_lift": 10, "peg_in_hole": 4},
        dict.fromkeys(TUNED_FAMILIES, ("scale/small.yaml",)),
        tune_budget="00:00:00:15",
    ),
    "demo": Scale(
        {"table_lift": 800, "peg_in_hole": 200},
        {"table_lift": 20, "peg_in_hole": 10},
        {
            # the single family's decoder reads the GRU's output, as its recipe study chose
            "single": ("scale/demo.yaml", "scale/demo_single.yaml"),
            "multi": ("scale/demo.yaml",),
            "planner": ("scale/demo_planner.yaml",),
        },
        # 1,500 steps per dynamics model (conf/scale/demo.yaml), 400 for the planner
        # (demo_planner.yaml); the times are caps for a busy machine, loose enough that a slow
        # idle one still runs all the steps (GRU-GRU: 315 s for 775 steps on an AVX2-only CPU,
        # where a 5-minute cap stopped it)
        budgets={PLANNER: "00:00:03:00"},
        default_budget="00:00:15:00",
        tune_budget="00:00:01:00",
    ),
    "paper": Scale(
        {"table_lift": 2500, "peg_in_hole": 4700},
        {"table_lift": 127, "peg_in_hole": 281},
        {
            "single": ("scale/paper.yaml",),
            "multi": ("scale/paper.yaml",),
            "planner": ("scale/paper_planner.yaml",),
        },
        # Every dynamics row the same 10 minutes of the whole machine (the fair protocol); in
        # that HDR-IL's dynamics reached 1.17 cm on the bfloat16 path (BENCHMARKS.md)
        budgets={PLANNER: "00:00:08:00"},
        default_budget="00:00:10:00",
        tune_budget="00:00:05:00",
    ),
}


def _step_counts(steps: int | tuple[int, ...]) -> tuple[int, ...]:
    """A ``--steps`` value as its counts: one for every seed, or one per seed."""
    return steps if isinstance(steps, tuple) else (steps,)


@dataclass
class ReproduceRequest:
    task: str
    scale: str
    out: Path
    conf_dir: Path | None = None  # default: hdril.resources.conf_dir()
    data_dir: Path | None = None
    seed: int = 0
    workers: int = 2
    jobs: int = 2
    variants: tuple[str, ...] | None = None
    samples: int = 8
    gifs: int = 1
    extra_fit_args: tuple[str, ...] = ()
    # family -> configs laid on every fit and tuning trial of that family after the scale's
    # overlays (e.g. another network size for the single models), before its recipe
    family_configs: dict[str, tuple[Path, ...]] = field(default_factory=dict)
    budgets: dict[str, str] = field(default_factory=dict)  # overrides of the scale's budgets
    # optimiser-step budgets, no time limit: one count for every training seed, or one per
    # seed in ``train_seeds`` order (e.g. each seed's timed fit on another machine)
    steps: dict[str, int | tuple[int, ...]] = field(default_factory=dict)
    seeds: tuple[int, ...] | None = None  # training seeds; None: just ``seed``
    baselines: tuple[str, ...] | None = None  # None: BASELINE_ROWS with a config; (): none
    tune: int | None = None  # trials of each family's recipe study; None: no tuning
    tune_budget: str | None = None  # one trial's trainer.max_time; None: the scale's
    tune_storage: str | None = None  # the studies' storage; None: <out>/tuning/optuna.db
    tune_workers: int | None = None  # parallel trials of a study; None: ``jobs``
    # another run's tuned/ folder: each family's study tries that recipe as one of its trials
    tune_prior: Path | None = None
    # how a trial's validations become its value (hdril.sweep.score); None: the space's
    tune_score: str | None = None
    pushes: int | None = None  # push seed: every row evaluated a second time under pushes
    recipes: Path | None = None  # another run's tuned/ folder: its recipes instead of tuning
    progress_planner: bool = False  # also a planner with progress_input, and HDR-IL's row with it
    executions: int = 1  # each start executed this many times, jittered (hdril evaluate)
    # run nothing: compare the evaluations already recorded under ``out/eval`` (e.g. units run
    # on other machines), naming the ones still missing
    compare_only: bool = False

    @property
    def train_seeds(self) -> tuple[int, ...]:
        return (self.seed,) if self.seeds is None else self.seeds

    def steps_of(self, model: str, seed: int) -> int | None:
        """The optimiser steps ``model`` trains for with training ``seed`` (None: a time
        budget)."""
        steps = self.steps.get(model)
        if not isinstance(steps, tuple):
            return steps
        if seed not in self.train_seeds:
            raise HdrilError(f"--steps {model}: one count per training seed, and {seed} is none")
        return steps[self.train_seeds.index(seed)]

    def command_line(self) -> str:
        """The ``hdril reproduce`` invocation that makes this request, every option spelled out."""
        args = ["hdril", "reproduce", "--task", self.task, "--scale", self.scale]
        args += ["--seed", str(self.seed), "--out", str(self.out)]
        if self.data_dir is not None:
            args += ["--data-dir", str(self.data_dir)]
        args += ["--workers", str(self.workers), "--jobs", str(self.jobs)]
        if self.variants:
            args += ["--variants", *self.variants]
        args += ["--samples", str(self.samples), "--gifs", str(self.gifs)]
        for extra in self.extra_fit_args:
            args.append(f"--fit-arg={extra}")
        for family, configs in sorted(self.family_configs.items()):
            args += [a for c in configs for a in ("--family-config", f"{family}={c}")]
        for name, budget in sorted(self.budgets.items()):
            args += ["--budget", f"{name}={budget}"]
        for name, steps in sorted(self.steps.items()):
            args += ["--steps", f"{name}={','.join(str(n) for n in _step_counts(steps))}"]
        if self.seeds is not None:
            args += ["--seeds", *(str(s) for s in self.seeds)]
        if self.baselines is not None:
            args += ["--baselines", *self.baselines] if self.baselines else ["--no-baselines"]
        if self.tune is not None:
            args += ["--tune", str(self.tune)]
            if self.tune_budget is not None:
                args += ["--tune-budget", self.tune_budget]
            if self.tune_storage is not None:
                args += ["--tune-storage", "<storage>"]  # may hold a password: never echoed
            if self.tune_workers is not None:
                args += ["--tune-workers", str(self.tune_workers)]
            if self.tune_prior is not None:
                args += ["--tune-prior", str(self.tune_prior)]
            if self.tune_score is not None:
                args += ["--tune-score", self.tune_score]
        if self.pushes is not None:
            args += ["--pushes", str(self.pushes)]
        if self.recipes is not None:
            args += ["--recipes", str(self.recipes)]
        if self.progress_planner:
            args.append("--progress-planner")
        if self.executions != 1:
            args += ["--executions", str(self.executions)]
        if self.compare_only:
            args.append("--compare-only")
        return shlex.join(args)

    def check(self) -> None:
        """Every argument, before any data is generated or model trained."""
        from hdril.paths import check_output_path

        if self.scale not in SCALES:
            raise HdrilError(f"--scale must be one of {sorted(SCALES)}, got {self.scale!r}")
        for option, value in (("--workers", self.workers), ("--jobs", self.jobs)):
            if not 1 <= value <= 512:
                raise HdrilError(f"{option} must be between 1 and 512, got {value}")
        if not 1 <= self.samples <= 10_000:
            raise HdrilError(f"--samples must be between 1 and 10000, got {self.samples}")
        if not 0 <= self.gifs <= 10_000:
            raise HdrilError(f"--gifs must be between 0 and 10000, got {self.gifs}")
        if not 0 <= self.seed <= 2**32 - 1:
            raise HdrilError(f"--seed must be between 0 and {2**32 - 1}, got {self.seed}")
        try:
            task_class(self.task)
        except ValueError as exc:
            raise HdrilError(f"--task: {exc}") from None
        for name, budget in self.budgets.items():
            if not _is_duration(budget):
                raise HdrilError(f"--budget {name}={budget}: expected a positive DD:HH:MM:SS")
            if name != PLANNER and name not in learned_names():
                raise HdrilError(
                    f"--budget {name}=...: no such model; one of {PLANNER}, "
                    f"{', '.join(learned_names())}"
                )
        for name, steps in self.steps.items():
            if name != PLANNER and name not in learned_names():
                raise HdrilError(
                    f"--steps {name}=...: no such model; one of {PLANNER}, "
                    f"{', '.join(learned_names())}"
                )
            counts = _step_counts(steps)
            shown = ",".join(str(n) for n in counts)
            if not counts or not all(1 <= n <= 10**9 for n in counts):
                raise HdrilError(f"--steps {name}={shown}: expected positive step counts")
            if isinstance(steps, tuple) and len(steps) != len(self.train_seeds):
                raise HdrilError(
                    f"--steps {name}={shown}: {len(steps)} step counts for "
                    f"{len(self.train_seeds)} training seeds "
                    f"({', '.join(str(s) for s in self.train_seeds)}); give one count, or one "
                    "per seed in --seeds order"
                )
            if name in self.budgets:
                raise HdrilError(f"--steps {name} and --budget {name}: give one budget per model")
        if not 1 <= self.executions <= 1000:
            raise HdrilError(f"--executions must be between 1 and 1000, got {self.executions}")
        if self.tune is not None and not 1 <= self.tune <= 10_000:
            raise HdrilError(f"--tune must be between 1 and 10000 trials, got {self.tune}")
        if self.tune_budget is not None and not _is_duration(self.tune_budget):
            raise HdrilError(f"--tune-budget {self.tune_budget}: expected a positive DD:HH:MM:SS")
        if self.compare_only and self.tune is not None:
            raise HdrilError("--compare-only runs nothing; it excludes --tune")
        tune_options = (
            self.tune_budget,
            self.tune_storage,
            self.tune_workers,
            self.tune_prior,
            self.tune_score,
        )
        if self.tune is None and any(o is not None for o in tune_options):
            raise HdrilError(
                "--tune-budget, --tune-storage, --tune-workers, --tune-prior and --tune-score "
                "need --tune TRIALS"
            )
        if self.tune_score is not None:
            from hdril.sweep.score import parse_score

            parse_score(self.tune_score, "--tune-score")
        if self.tune_prior is not None and not self.tune_prior.is_dir():
            raise HdrilError(f"--tune-prior {self.tune_prior}: no such folder")
        if self.recipes is not None:
            if self.tune is not None:
                raise HdrilError("--recipes reuses recipes tuned before; it excludes --tune")
            if not self.recipes.is_dir():
                raise HdrilError(f"--recipes {self.recipes}: no such folder")
        if self.pushes is not None:
            if not 0 <= self.pushes <= 2**32 - 1:
                raise HdrilError(f"--pushes must be between 0 and {2**32 - 1}, got {self.pushes}")
            if task_class(self.task).push_rule is None:
                raise HdrilError(f"--pushes: task {self.task!r} declares no pushes (no push_rule)")
        for family, configs in self.family_configs.items():
            if family not in TUNED_FAMILIES:
                raise HdrilError(
                    f"--family-config {family}=...: no such family; one of "
                    f"{', '.join(TUNED_FAMILIES)}"
                )
            for config in configs:
                _check_family_config(family, config)
        if self.tune_workers is not None and not 1 <= self.tune_workers <= 512:
            raise HdrilError(f"--tune-workers must be between 1 and 512, got {self.tune_workers}")
        if self.variants:
            unknown = [v for v in self.variants if v not in learned_names()]
            if unknown:
                raise HdrilError(
                    f"--variants: unknown {', '.join(unknown)}; "
                    f"choose from {', '.join(learned_names())}"
                )
        if self.seeds is not None:
            if not self.seeds:
                raise HdrilError("--seeds needs at least one training seed")
            if len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
                raise HdrilError(f"--seeds must be distinct and >= 0, got {list(self.seeds)}")
        check_output_path(self.out, "--out", directory=True)
        if self.data_dir is not None:
            check_output_path(self.data_dir, "--data-dir", directory=True)


def _check_family_config(family: str, config: Path) -> None:
    """A ``--family-config`` file exists and is a YAML mapping (what ``hdril fit -c`` reads)."""
    where = f"--family-config {family}={config}"
    loaded = read_yaml(config, where)
    if not isinstance(loaded, dict) or not loaded:
        raise HdrilError(f"{where}: expected a mapping of config keys, e.g. model: init_args: ...")


def _hdr_il_parts() -> tuple[str, ...]:
    """The models HDR-IL evaluates together (its dynamics model and the planner)."""
    hdr_il = entry(HDR_IL)
    assert hdr_il is not None
    return hdr_il.made_of


def _hdr_il_dynamics() -> str:
    """HDR-IL's dynamics model: the variant whose presence among ``--variants`` brings
    HDR-IL's row (and the planner's fit) into a run."""
    (dynamics,) = [part for part in _hdr_il_parts() if part != PLANNER]
    return dynamics


def available_variants(conf_dir: Path, task: str, wanted: tuple[str, ...] | None) -> list[str]:
    """Table 2 variants with a config for ``task`` (or exactly ``wanted``, each checked)."""
    names = list(wanted or [v for v in TABLE_2 if (conf_dir / task / f"{v}.yaml").is_file()])
    for name in names:
        if not (conf_dir / task / f"{name}.yaml").is_file():
            raise HdrilError(f"no config {conf_dir / task / name}.yaml for variant {name!r}")
    if not names:
        raise HdrilError(f"{conf_dir / task}: no variant configs (*.yaml) there; pass --conf-dir")
    if _hdr_il_dynamics() in names and not (conf_dir / task / f"{PLANNER}.yaml").is_file():
        raise HdrilError(f"no planner config {conf_dir / task / PLANNER}.yaml")
    return names


def available_baselines(conf_dir: Path, task: str, wanted: tuple[str, ...] | None) -> list[str]:
    """Baselines with a config for ``task`` (default: ``BASELINE_ROWS``), each checked."""
    if wanted is None:
        return [b for b in BASELINE_ROWS if (conf_dir / task / f"{b}.yaml").is_file()]
    for name in wanted:
        if name.removesuffix("_multi") not in BASELINE_ROWS:
            raise HdrilError(
                f"--baselines: {name!r} is not a baseline (one of {', '.join(BASELINE_ROWS)}, "
                "or those with _multi)"
            )
        if not (conf_dir / task / f"{name}.yaml").is_file():
            raise HdrilError(f"no config {conf_dir / task / name}.yaml for baseline {name!r}")
    return list(wanted)


@dataclass(frozen=True)
class Retrained:
    """A catalogue model trained a second time with its options changed, beside its own fit:
    same config, recipe, budget and seed, in ``<model>/seed<N>-<suffix>``."""

    model: str
    suffix: str
    args: tuple[str, ...]


# fit name -> what it retrains; every other fit name is the catalogue model itself
RETRAINED = {
    PROGRESS_PLANNER: Retrained(PLANNER, PROGRESS, ("--model.init_args.progress_input", "true")),
}


def _model(name: str) -> str:
    """The catalogue model a fit of ``name`` trains."""
    return RETRAINED[name].model if name in RETRAINED else name


def _run_name(name: str, seed: int) -> str:
    """``seed<N>``, and ``seed<N>-<suffix>`` for a model retrained beside its own fit."""
    base = run_dirs.seed_name(seed)
    return f"{base}-{RETRAINED[name].suffix}" if name in RETRAINED else base


def _hdril(*args: str) -> list[str]:
    return [sys.executable, "-m", "hdril.cli", *args]


def threads_per_process(processes: int) -> int:
    """Torch threads for each of ``processes`` commands run at once: the machine's cores shared
    out, and no more than an ``OMP_NUM_THREADS`` the caller set, so that two reproductions run
    side by side, each told one thread, do not each take every core."""
    share = max(1, (os.cpu_count() or 1) // max(1, processes))
    cap = os.environ.get("OMP_NUM_THREADS", "").strip()
    return min(share, int(cap)) if cap.isdigit() and int(cap) > 0 else share


# The commands running now, in any slot: stopped with the run, so that none outlives it and a
# later run of the same command never trains into a run directory another process still writes.
_children: set[subprocess.Popen] = set()
_children_lock = threading.Lock()


def _run(cmd: list[str], log: Path, threads: int) -> None:
    """Run one command with its output in ``log``; a failure names the log."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    env.setdefault("WANDB_MODE", "offline")
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as handle:
        handle.write(f"$ {shlex.join(cmd)}\n")
        handle.flush()
        process = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env=env)
        with _children_lock:
            _children.add(process)
        try:
            code = process.wait()
        except BaseException:  # Ctrl-C or SIGTERM while this thread waits: the command too
            _end(process, STOP_GRACE_S)
            raise
        finally:
            with _children_lock:
                _children.discard(process)
    if code != 0:
        tail = log.read_text().splitlines()[-15:]
        raise HdrilError(f"command failed ({code}); see {log}:\n  " + "\n  ".join(tail))


STOP_GRACE_S = 60.0  # how long a stopped command may take to end before it is killed


def _end(process: subprocess.Popen, grace_s: float, signalled: bool = False) -> None:
    """SIGTERM (unless ``signalled`` already), then SIGKILL if it has not ended after
    ``grace_s``; reaped either way."""
    if process.poll() is not None:
        return
    if not signalled:
        process.terminate()
    try:
        process.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def stop_children(grace_s: float = STOP_GRACE_S) -> int:
    """SIGTERM every command still running (a fit ends with its checkpoints kept, and exits
    non-zero, so it is not marked trained), then SIGKILL any still running after ``grace_s``.
    Returns how many were stopped."""
    with _children_lock:
        running = [p for p in _children if p.poll() is None]
    for process in running:
        process.terminate()
    deadline = time.monotonic() + grace_s
    for process in running:
        _end(process, max(0.0, deadline - time.monotonic()), signalled=True)
    return len(running)


class Stopped(SystemExit):
    """``hdril reproduce`` itself received SIGTERM."""


@contextlib.contextmanager
def _sigterm_stops() -> Any:
    """While this runs, SIGTERM raises :class:`Stopped` in the main thread, as Ctrl-C raises
    ``KeyboardInterrupt``, instead of ending the process at once with its commands left
    running. Only the main thread can install a handler; elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise Stopped(128 + signum)

    before = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def _after(pool: ThreadPoolExecutor, deps: list[Future], fn: Callable, *args: Any) -> Future:
    """A future of ``fn(*args)``, submitted to ``pool`` once every future in ``deps`` has ended
    (at once without any); it fails with the first dependency's error instead of running."""
    result: Future = Future()
    remaining = len(deps)
    lock = threading.Lock()

    def start() -> None:
        try:
            inner = pool.submit(fn, *args)
        except RuntimeError as exc:  # the pool is shutting down: an earlier step failed
            result.set_exception(HdrilError(f"not started: {exc}"))
            return
        inner.add_done_callback(_copy_outcome(result))

    def on_dependency(_: Future) -> None:
        nonlocal remaining
        with lock:
            remaining -= 1
            if remaining:
                return
        failed = [d.exception() for d in deps if d.exception() is not None]
        if failed:
            result.set_exception(failed[0])  # type: ignore[arg-type]
        else:
            start()

    if not deps:
        start()
    for dep in deps:
        dep.add_done_callback(on_dependency)
    return result


def _copy_outcome(target: Future) -> Callable[[Future], None]:
    def copy(source: Future) -> None:
        error = source.exception()
        if error is not None:
            target.set_exception(error)
        else:
            target.set_result(source.result())

    return copy


StepFn = Callable[[int, int, str], None]  # steps done, steps in all, the step just finished


class Reproduction:
    """The steps of one ``reproduce`` run; ``say`` receives progress lines, ``step`` hears each
    finished (or already finished) step: a data file, a fit, an evaluation."""

    def __init__(
        self,
        request: ReproduceRequest,
        say: Callable[[str], None] = print,
        step: StepFn | None = None,
    ) -> None:
        request.check()
        self.request = request
        self.scale = SCALES[request.scale]
        self.say = say
        self._step = step
        self._steps_done = 0
        self._lock = threading.Lock()
        self.out = request.out
        self.data = request.data_dir or (self.out / "data")
        self.train_path = self.data / request.task / "train.h5"
        self.test_path = self.data / request.task / "test.h5"
        self.conf = find_conf_dir(request.conf_dir)
        self.conf_task = task_class(request.task).configs_name()
        self.variants = available_variants(self.conf, self.conf_task, request.variants)
        # HDR-IL's row (and the planner's fit) come with its dynamics model among the variants
        self.has_hdr_il = _hdr_il_dynamics() in self.variants
        if request.progress_planner and not self.has_hdr_il:
            raise HdrilError(
                f"--progress-planner retrains {label(HDR_IL)}'s planner; it needs the "
                f"{_hdr_il_dynamics()} variant among --variants"
            )
        self.baselines = available_baselines(self.conf, self.conf_task, request.baselines)
        self.several_orders = len(task_class(request.task).sequences()) > 1
        self.choosers = self.order_choosers()
        self.commands: list[str] = []
        if request.tune_prior is not None:
            self.check_prior(request.tune_prior)
        tuning = 0 if request.tune is None else len(self.families())
        self.total_steps = 2 + tuning + len(self.fits()) + len(self.evaluations())

    def _done(self, label: str) -> None:
        with self._lock:
            self._steps_done += 1
            if self._step:
                self._step(self._steps_done, self.total_steps, label)

    def _fit_order(self) -> list[str]:
        """HDR-IL's dynamics model first (the longest budget, and what matters most), then one
        other variant beside it, then the planner (the shortest budget, so the slot it frees is
        not left waiting on a long fit), then the rest."""
        hdr_il = _hdr_il_parts()
        if not self.has_hdr_il:
            return list(self.variants)
        dynamics = [n for n in hdr_il if n != PLANNER and n in self.variants]
        others = [n for n in self.variants if n not in hdr_il]
        planners = [PLANNER, PROGRESS_PLANNER] if self.request.progress_planner else [PLANNER]
        return [*dynamics, *others[:1], *planners, *others[1:]]

    # -- data --------------------------------------------------------------------------------
    def generate(self) -> None:
        req = self.request
        for split, path, demos in (
            ("train", self.train_path, self.scale.train_demos[self.conf_task]),
            ("test", self.test_path, self.scale.test_demos[self.conf_task]),
        ):
            cmd = _hdril(
                "generate",
                "--task", req.task,
                "--split", split,
                "--demos", str(demos),
                "--workers", str(req.workers),
                "--seed", str(req.seed),
                "--out", str(path),
                "--quiet",
            )  # fmt: skip
            self.say(f"data: {split} {demos} demos -> {path}")
            self.commands.append(shlex.join(["hdril", *cmd[3:]]))
            _run(cmd, self.out / "logs" / f"generate_{split}.log", threads=1)
            self._done(f"data {split}")

    # -- tuning ------------------------------------------------------------------------------
    def families(self) -> list[str]:
        """The learned families of this run (single, multi, planner), each tuned once."""
        found: list[str] = []
        for name in [*self.variants, *([PLANNER] if self.has_hdr_il else [])]:
            row = entry(name)
            if row is not None and row.family in TUNED_FAMILIES and row.family not in found:
                found.append(row.family)
        return found

    def family_of(self, name: str) -> str | None:
        row = entry(_model(name))
        return row.family if row is not None and row.family in TUNED_FAMILIES else None

    def overlay_args(self, family: str) -> list[str]:
        """``-c`` arguments of the scale's overlays on ``family``'s fits and tuning trials,
        then the run's ``--family-config`` files of that family."""
        configs = [self.conf / o for o in self.scale.overlays[family]]
        configs += self.request.family_configs.get(family, ())
        return [arg for c in configs for arg in ("-c", str(c))]

    def tuned_config(self, family: str) -> Path:
        """The best recipe trial's values of ``family``, an overlay for each of its fits."""
        return self.out / "tuned" / f"{family}.yaml"

    def study_name(self, family: str) -> str:
        """One study per task, scale, data seed and family; a family's ``--family-config`` files
        add their contents' digest, so a shared storage never resumes a study whose trials
        trained another network, and a ``--tune-score`` other than the default its name
        (``-median3``), so none whose values mean another measure."""
        req = self.request
        name = f"{req.task}-recipe-{family}-{req.scale}-data{req.seed}"
        configs = req.family_configs.get(family, ())
        if configs:
            digest = hashlib.sha256(b"\0".join(c.read_bytes() for c in configs)).hexdigest()
            name += f"-cfg{digest[:8]}"
        if req.tune_score is not None:
            from hdril.sweep.score import parse_score

            score = parse_score(req.tune_score, "--tune-score")
            if not score.is_default:
                name += f"-{score.reduce}{score.last}"
        return name

    def tune(self) -> None:
        """One Optuna study per family over ``sweeps/<task>/recipe/<family>.yaml``: the same
        trial count and per-trial budget for each, on the run's data and under the scale
        overlays that family's fits train with; the best trial's values become
        ``tuned/<family>.yaml``. Resumes: a study already holding its trials only re-exports
        its best."""
        req = self.request
        if req.recipes is not None:
            self.reuse_recipes(req.recipes)
            return
        if req.tune is None:
            return
        database = self.out / "tuning" / "optuna.db"
        storage = req.tune_storage or f"sqlite:///{database.resolve()}"
        # the commands a run records name the database as --out did, never this machine's paths
        shown = "<storage>" if req.tune_storage else f"sqlite:///{database}"
        budget = req.tune_budget or self.scale.tune_budget
        workers = req.tune_workers or req.jobs
        threads = threads_per_process(workers)
        for family in self.families():
            space = self.recipe_space(family)
            common = ["--storage", storage, "--study", self.study_name(family)]
            run = [
                "sweep", "run", str(space), "--trials", str(req.tune),
                "--workers", str(workers), "--threads", str(threads), *common,
                "--run-root", str(self.out / "tuning"),
                *self.overlay_args(family),
                "--set", f"data.train_path={self.train_path}",
                "--set", f"data.test_path={self.test_path}",
                "--set", f"trainer.max_time={budget}",
            ]  # fmt: skip
            if req.tune_prior is not None:
                run += ["--enqueue", str(req.tune_prior / f"{family}.yaml")]
            if req.tune_score is not None:
                run += ["--score", req.tune_score]
            best = ["sweep", "best", *common, "--params-only", "--overwrite"]
            best += ["--out", str(self.tuned_config(family))]
            for cmd in (run, best):
                self.commands.append(
                    shlex.join(["hdril", *(shown if a == storage else a for a in cmd)])
                )
            self.say(f"tune: {family}, {req.tune} trials of {budget} ({space})")
            log = self.out / "logs" / f"tune_{family}.log"
            _run(_hdril(*run), log, threads=threads)
            _run(_hdril(*best), log, threads=1)
            self._done(f"tune {family}")

    def recipe_space(self, family: str) -> Path:
        return resolve_shipped(f"sweeps/{self.conf_task}/recipe/{family}.yaml")

    def check_prior(self, source: Path) -> None:
        """``--tune-prior``: a recipe for each family, each a point of that family's space."""
        from hdril.sweep.recipes import read_recipe
        from hdril.sweep.space import load_space

        for family, recipe in self._recipe_files(source, "--tune-prior").items():
            try:
                read_recipe(recipe, load_space(self.recipe_space(family)))
            except HdrilError as exc:
                raise HdrilError(f"--tune-prior: {exc}") from None

    def _recipe_files(self, source: Path, option: str) -> dict[str, Path]:
        """Each family's recipe in a run's ``tuned/`` folder, or an error naming those missing."""
        files = {family: source / f"{family}.yaml" for family in self.families()}
        missing = [family for family, path in files.items() if not path.is_file()]
        if missing:
            raise HdrilError(
                f"{option} {source}: no recipe for {', '.join(missing)} "
                f"(expected {', '.join(f'{f}.yaml' for f in missing)}, as a run's tuned/ holds)"
            )
        return files

    def reuse_recipes(self, source: Path) -> None:
        """``--recipes``: each family's recipe as another run tuned it (e.g. on a related task),
        copied into ``tuned/`` so this run's folder says what its fits used."""
        for family, recipe in self._recipe_files(source, "--recipes").items():
            target = self.tuned_config(family)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(f"# Reused by --recipes from {recipe}\n{recipe.read_text()}")
            self.say(f"recipe: {family} from {recipe} (not tuned here)")

    # -- training ------------------------------------------------------------------------------
    def order_choosers(self) -> tuple[str, ...]:
        """Where the task's expert runs several primitive orders: the planner's closed-form
        baseline, so every Multi row is evaluated a second time choosing its order by the
        nearest training start instead of being given the true one (HDR-IL's planner is
        measured against that rule). None on a task of one order: there is nothing to choose."""
        if not self.several_orders or self.request.baselines == ():
            return ()
        configured = (self.conf / self.conf_task / f"{NEAREST_ORDER}.yaml").is_file()
        return (NEAREST_ORDER,) if configured else ()

    def is_baseline(self, name: str) -> bool:
        """Closed-form: fitted once, with the data seed, from its own config only."""
        return name in self.baselines or name in self.choosers

    def fit_args(self, name: str, seed: int | None = None) -> list[str]:
        """``hdril fit`` arguments of model ``name`` trained with ``seed`` (default ``--seed``).

        Baselines: their own config only (no scale overlay, no budget, no ``--model`` extra
        arguments, which name learned models' options), fitted once with the data seed.
        """
        req = self.request
        seed = req.seed if seed is None or self.is_baseline(name) else seed
        model = _model(name)
        args = ["-c", str(self.conf / self.conf_task / f"{model}.yaml")]
        extra = list(req.extra_fit_args)
        if self.is_baseline(name):
            extra = [a for a in extra if not a.startswith("--model")]
        else:
            family = self.family_of(name)
            assert family is not None, name  # every learned model is of a tuned family
            args += self.overlay_args(family)
            if req.tune is not None or req.recipes is not None:
                args += ["-c", str(self.tuned_config(family))]
            for key, value in pinned(model):  # after the overlays and the recipe they override
                args += [f"--{key}", value]
            # a retrained model gets its model's budget: the two differ in their options only
            budget = (
                req.budgets.get(model) or self.scale.budgets.get(model) or self.scale.default_budget
            )
            steps = req.steps_of(model, seed)
            if steps is not None:  # e.g. the step count another machine's timed fit reached
                args += ["--trainer.max_steps", str(steps), "--trainer.max_time", "null"]
            elif budget:
                args += ["--trainer.max_time", budget]
        if name in RETRAINED:
            args += RETRAINED[name].args
        args += [
            "--data.train_path", str(self.train_path),
            "--data.test_path", str(self.test_path),
            "--run_root", str(self.out / "runs"),
            "--run_name", _run_name(name, seed),
            "--seed_everything", str(seed),
            *extra,
        ]  # fmt: skip
        return args

    def run_dir(self, name: str, seed: int | None = None) -> Path:
        seed = self.request.seed if seed is None or self.is_baseline(name) else seed
        return run_dirs.training_run(
            self.out / "runs", self.request.task, _model(name), _run_name(name, seed)
        )

    def fits(self) -> list[tuple[str, int]]:
        """(model, training seed) of every fit: per seed HDR-IL's parts first (the longest
        budgets, and what matters most), then the other variants, then the baselines once
        (seconds each, so they fill the slots the budgets leave)."""
        learned = self._fit_order()
        out = [(name, seed) for seed in self.request.train_seeds for name in learned]
        return out + [(name, self.request.seed) for name in (*self.baselines, *self.choosers)]

    def _fit(self, name: str, threads: int, seed: int | None = None) -> None:
        run = self.run_dir(name, seed)
        several = self.request.seeds is not None and not self.is_baseline(name)
        log = self.out / "logs" / (f"fit_{name}-seed{seed}.log" if several else f"fit_{name}.log")
        done = run / run_dirs.FINISHED_FILE
        if done.is_file():
            self.say(f"fit: {name} already trained ({run})")
            self._done(f"fit {name}")
            return
        args = ["fit", *self.fit_args(name, seed)]
        if run_dirs.checkpoint(run, "last").is_file():
            args += ["--ckpt_path", "last"]  # resume an interrupted fit
        elif run_dirs.is_taken(run):
            aside = run_dirs.set_aside_incomplete(run)  # died before its first checkpoint
            self.say(f"fit: {name}: moved an incomplete run aside to {aside}")
        started = time.perf_counter()
        self.say(f"fit: {name} ...")
        _run(_hdril(*args), log, threads)
        done.write_text(f"{time.perf_counter() - started:.1f} s\n")
        self.say(f"fit: {name} done in {time.perf_counter() - started:.0f} s")
        self._done(f"fit {name}")

    def pending_checkpoints(self) -> set[str]:
        """Every argument of the evaluations not yet recorded (their checkpoints among them)."""
        return {
            arg
            for directory, args, _, _ in self.evaluation_units()
            if not results.is_evaluation_dir(self.out / "eval" / directory)
            for arg in args
        }

    def needed(self, name: str, seed: int | None, pending: set[str] | None = None) -> bool:
        """Whether an evaluation still to run reads this fit's checkpoint. A fit whose every
        evaluation is recorded is not repeated, so records copied from another machine (or
        kept after the checkpoints were deleted) complete a run without retraining."""
        pending = self.pending_checkpoints() if pending is None else pending
        return str(run_dirs.checkpoint(self.run_dir(name, seed))) in pending

    def _needed_fits(self) -> list[tuple[str, int]]:
        """The fits still to run (each fit's command recorded; skipped ones counted done)."""
        fits = self.fits()
        for name, seed in fits:
            self.commands.append(shlex.join(["hdril", "fit", *self.fit_args(name, seed)]))
        pending = self.pending_checkpoints()
        for name, seed in [f for f in fits if not self.needed(*f, pending)]:
            self.say(
                f"fit: {name} not needed (every evaluation of {self.run_dir(name, seed)} "
                "is recorded)"
            )
            self._done(f"fit {name}")
        return [f for f in fits if self.needed(*f, pending)]

    def train_and_evaluate(self) -> list[tuple[str, int | None, results.EvalRun]]:
        """Every needed fit and every evaluation in ``--jobs`` slots, each evaluation as soon
        as the fits whose checkpoints it reads have ended: a slot freed by a short fit
        evaluates what is ready while a long one still trains. Fits are queued first, so no
        evaluation delays a fit. (row, training seed, record) of each evaluation, in
        ``evaluation_units`` order.

        An evaluation beside a fit shares the machine with it as another fit would; under time
        budgets the fair protocol's one model at a time is ``--jobs 1``, where nothing overlaps.
        """
        fits = self._needed_fits()
        units = self.evaluation_units()
        for unit in units:
            self.commands.append(shlex.join(["hdril", *self._evaluate_command(unit)[3:]]))
        todo = [u for u in units if not results.is_evaluation_dir(self.out / "eval" / u[0])]
        jobs = max(1, min(self.request.jobs, len(fits) + len(todo)))
        threads = threads_per_process(jobs)
        fit_of_checkpoint = {str(run_dirs.checkpoint(self.run_dir(*f))): f for f in fits}
        pool = ThreadPoolExecutor(jobs)
        try:
            with _sigterm_stops():
                trained = {f: pool.submit(self._fit, f[0], threads, f[1]) for f in fits}
                evaluated = [
                    _after(
                        pool,
                        [trained[fit_of_checkpoint[a]] for a in unit[1] if a in fit_of_checkpoint],
                        self._evaluate_unit,
                        unit,
                    )
                    for unit in units
                ]
                for future in trained.values():
                    future.result()  # a failed fit is reported as such, not by its evaluations
                return [future.result() for future in evaluated]
        except Exception:
            # A unit failed: nothing queued starts; what runs ends first, its work kept.
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        except BaseException:
            # Ctrl-C or SIGTERM: nothing queued starts, and what runs is stopped (a fit keeps its
            # checkpoints and is resumed by the next run of this command).
            pool.shutdown(wait=False, cancel_futures=True)
            stopped = stop_children()
            if stopped:
                self.say(f"stopped {stopped} running command(s); run the same command to resume")
            raise
        finally:
            pool.shutdown(wait=True)

    # -- evaluation ----------------------------------------------------------------------------
    def evaluations(self) -> list[tuple[str, list[str]]]:
        """(directory name, evaluate arguments) of every evaluation of the comparison."""
        return [(directory, args) for directory, args, _, _ in self.evaluation_units()]

    def evaluation_units(self) -> list[tuple[str, list[str], str, int | None]]:
        """(directory name, evaluate arguments, row, training seed or None) of every evaluation:
        the expert, HDR-IL and each variant per training seed, then the baselines once."""
        req = self.request

        def common(seed: int) -> list[str]:
            repeated = [] if req.executions == 1 else ["--executions", str(req.executions)]
            return [
                "--test", str(self.test_path),
                "--workers", str(req.workers),
                "--samples", str(req.samples),
                "--seed", str(seed),
                "--gifs", str(req.gifs),
                *repeated,
            ]  # fmt: skip

        def best(name: str, seed: int | None = None) -> str:
            return str(run_dirs.checkpoint(self.run_dir(name, seed)))

        dynamics = _hdr_il_dynamics()
        units: list[tuple[str, list[str], str, int | None]] = [
            (EXPERT, ["--expert", *common(req.seed)], EXPERT, None)
        ]

        def suffix_of(seed: int) -> str:
            return "" if req.seeds is None else f"-{run_dirs.seed_name(seed)}"

        for seed in req.train_seeds:
            suffix = suffix_of(seed)
            hdr_il = ["--ckpt", best(dynamics, seed), "--planner", best(PLANNER, seed)]
            if self.has_hdr_il:
                units.append((HDR_IL + suffix, [*hdr_il, *common(seed)], HDR_IL, seed))
            # the planner kept to the declared orders, beside its own
            if self.has_hdr_il and self.several_orders:
                declared = [*hdr_il, "--planner-orders", "declared", *common(seed)]
                units.append((HDR_IL_DECLARED + suffix, declared, HDR_IL_DECLARED, seed))
            if req.progress_planner:
                told = ["--ckpt", best(dynamics, seed), "--planner", best(PROGRESS_PLANNER, seed)]
                units.append((HDR_IL_PROGRESS + suffix, [*told, *common(seed)], HDR_IL_PROGRESS,
                              seed))  # fmt: skip
            units += [
                (name + suffix, ["--ckpt", best(name, seed), *common(seed)], name, seed)
                for name in self.variants
            ]
        units += [
            (name, ["--ckpt", best(name), *common(req.seed)], name, None) for name in self.baselines
        ]
        multi = [name for name in self.variants if self.family_of(name) == "multi"]
        for chooser in self.choosers:  # every Multi row again, its order chosen, not given
            plan = ["--planner", best(chooser)]
            for seed in req.train_seeds:
                suffix = suffix_of(seed)
                units += [
                    (f"{name}+{chooser}{suffix}",
                     ["--ckpt", best(name, seed), *plan, *common(seed)], f"{name}+{chooser}", seed)
                    for name in multi
                ]  # fmt: skip
            units += [
                (f"{name}+{chooser}", ["--ckpt", best(name), *plan, *common(req.seed)],
                 f"{name}+{chooser}", None)
                for name in self.baselines if name.endswith("_multi")
            ]  # fmt: skip
        if req.pushes is not None:
            push = ["--pushes", str(req.pushes)]
            units += [(d + PUSHED, [*a, *push], row + PUSHED, s) for d, a, row, s in units]
        return units

    def _evaluate_command(self, unit: tuple[str, list[str], str, int | None]) -> list[str]:
        name, args, _, _ = unit
        out = self.out / "eval" / name
        return _hdril("evaluate", "--task", self.request.task, *args, "--out", str(out))

    def _evaluate_unit(
        self, unit: tuple[str, list[str], str, int | None]
    ) -> tuple[str, int | None, results.EvalRun]:
        """Run one evaluation unless it is recorded; (row, training seed, its record)."""
        name, _, row, seed = unit
        out = self.out / "eval" / name
        if not results.is_evaluation_dir(out):
            self.say(f"evaluate: {name} ...")
            threads = threads_per_process(self.request.workers)
            _run(self._evaluate_command(unit), self.out / "logs" / f"evaluate_{name}.log", threads)
        self._done(f"evaluate {name}")
        return row, seed, results.load_run(out)

    def recorded_units(
        self,
    ) -> tuple[list[tuple[str, int | None, results.EvalRun]], list[str], list[str]]:
        """``--compare-only``: (row, training seed, record) of every evaluation already
        recorded, in ``evaluation_units`` order, their directories, and the directory names of
        those not recorded; nothing runs. Each record's own command goes into ``commands``."""
        units, dirs, missing = [], [], []
        for name, _, row, seed in self.evaluation_units():
            out = self.out / "eval" / name
            if not results.is_evaluation_dir(out):
                missing.append(name)
                continue
            run = results.load_run(out)
            units.append((row, seed, run))
            dirs.append(str(out))
            command = run.raw.get("command")
            self.commands.append(command if isinstance(command, str) else f"# {out}: no command")
        if not units:
            raise HdrilError(
                f"--compare-only: no evaluation of this request is recorded under "
                f"{self.out / 'eval'} (expected e.g. {self.out / 'eval' / EXPERT})"
            )
        for name in missing:
            self.say(f"evaluate: {name} not recorded; left out of the comparison")
        return units, dirs, missing

    def missing_section(self, missing: list[str]) -> list[str]:
        """``--compare-only``: the evaluations left out, and the commands that would make them
        (first the fits an unrecorded evaluation reads whose checkpoint is missing)."""
        if not missing:
            return []
        pending = self.pending_checkpoints()
        fits = [
            shlex.join(["hdril", "fit", *self.fit_args(name, seed)])
            for name, seed in self.fits()
            if self.needed(name, seed, pending)
            and not run_dirs.checkpoint(self.run_dir(name, seed)).is_file()
        ]
        wanted = set(missing)
        evaluations = [
            shlex.join(["hdril", *self._evaluate_command(u)[3:]])
            for u in self.evaluation_units()
            if u[0] in wanted
        ]
        return [
            "## Not recorded",
            "",
            f"{len(missing)} evaluation(s) of this request have no record under "
            f"`{self.out / 'eval'}` and are left out of every table above: "
            + ", ".join(f"`{name}`" for name in missing)
            + ". The commands that make them (fits whose checkpoint is missing first):",
            "",
            "```bash",
            *fits,
            *evaluations,
            "```",
            "",
        ]

    # -- comparison ---------------------------------------------------------------------------
    def paired_with_hdr_il(
        self, units: list[tuple[str, int | None, results.EvalRun]]
    ) -> dict[str, list[dict[str, Any]]]:
        """Every row against HDR-IL start by start (``hdril.eval.paired``), pooled over the
        training seeds: undisturbed rows against HDR-IL, pushed ones against HDR-IL pushed."""
        from hdril.eval.paired import against_reference

        references = [HDR_IL] + ([HDR_IL + PUSHED] if self.request.pushes is not None else [])
        return {ref: against_reference(ref, units) for ref in references}

    def fits_section(self) -> list[str]:
        """The training each learned fit did: its optimiser steps (``fit.json``) and the wall
        time ``hdril reproduce`` measured (``FINISHED``); the fair protocol reports both."""
        rows = []
        for name, seed in self.fits():
            if self.is_baseline(name):
                continue
            run = self.run_dir(name, seed)
            steps = run_dirs.optimiser_steps(run)
            finished = run / run_dirs.FINISHED_FILE
            wall = finished.read_text().strip() if finished.is_file() else "—"
            rows.append(
                f"| {name} | {seed} | {'—' if steps is None else f'{steps:,}'} | {wall} | `{run}` |"
            )
        if not rows:
            return []
        return [
            "## Fits",
            "",
            "Optimiser steps each fit ran (— where its run predates `fit.json`) and the wall "
            "time of its `hdril fit` (not a speed where fits shared the machine).",
            "",
            "| model | training seed | optimiser steps | wall time | run |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]

    def paired_section(
        self,
        units: list[tuple[str, int | None, results.EvalRun]],
        paired: dict[str, list[dict[str, Any]]],
    ) -> list[str]:
        from hdril.eval.paired import against_reference_table

        if not any(paired.values()):
            return []
        labels = {row: run.label for row, _, run in units}
        lines = [
            f"## {label(HDR_IL)} against every row, start by start",
            "",
            "Each row's rollouts paired with HDR-IL's on the same starts (a row trained per seed "
            "with HDR-IL of that seed; one evaluated once with each), pooled over the seeds: "
            "the starts only HDR-IL (A) or only the row (B) succeeds on, the difference of "
            "success with Newcombe's paired 95 % interval, the exact McNemar p. The pooled "
            "figures count every seed's starts as independent trials (`hdril paired`).",
            "",
        ]
        for ref, rows in paired.items():
            if rows:
                lines += [against_reference_table(labels.get(ref, ref), rows, labels), ""]
        return lines

    # -- all ---------------------------------------------------------------------------------
    def run(self) -> Path:
        started = time.perf_counter()
        missing: list[str] = []
        if self.request.compare_only:
            units, dirs, missing = self.recorded_units()
        else:
            self.out.mkdir(parents=True, exist_ok=True)
            # a generation or study running when it comes is ended by ``_run``, the fits and
            # evaluations by ``train_and_evaluate``
            with _sigterm_stops():
                self.generate()
                self.tune()
                units = self.train_and_evaluate()
            dirs = [str(self.out / "eval" / name) for name, _ in self.evaluations()]
        from hdril.eval.seeds import SeedResult, aggregate, seed_table

        req = self.request
        several = req.seeds is not None
        runs = [
            dataclasses.replace(run, label=f"{run.label} (seed {seed})")
            if several and seed is not None
            else run
            for _, seed, run in units
        ]
        table = results.comparison_table(runs)
        group_by = next((r.errors.group_by for r in runs if r.errors is not None), "primitive")
        over_seeds = aggregate(
            [SeedResult(row, seed, run.raw, d) for (row, seed, run), d in zip(units, dirs)]
        )
        paired = self.paired_with_hdr_il(units)
        summary = {
            "task": req.task,
            "scale": req.scale,
            "seed": req.seed,
            "train_path": str(self.train_path),
            "test_path": str(self.test_path),
            "evaluations": dirs,
            "not_recorded": missing,
            "data_seed": req.seed,
            "train_seeds": list(req.train_seeds),
            "over_seeds": over_seeds,
            "paired_with_hdr_il": paired,
            "command": req.command_line(),
            "commands": self.commands,
            "versions": results.package_versions(),
            "wall_s": round(time.perf_counter() - started, 1),
        }
        write_json(self.out / results.COMPARISON_FILE, summary)
        seeds = ", ".join(str(s) for s in req.train_seeds)
        title = (
            f"seed {req.seed}" if not several else f"data seed {req.seed}, training seeds {seeds}"
        )
        lines = [
            f"# {req.task}: variants compared ({req.scale} scale, {title})",
            "",
            f"{runs[0].num_starts} held-out starts from `{self.test_path}`; error per "
            f"{group_by} in cm (mean ± one s.d. over predicted ticks); "
            "success = the task's own check after IK execution, 95 % Wilson interval.",
            "",
        ]
        if several:
            lines += [
                f"## Over training seeds ({seeds})",
                "",
                "Each figure: mean ± sample s.d. over the training seeds of that seed's value "
                "(closed-form baselines and the expert do not depend on the seed: one value). "
                "Per-seed values are in `comparison.json` (`over_seeds`).",
                "",
                seed_table(over_seeds),
                "## Every evaluation",
                "",
            ]
        lines.append(table)
        hands = results.hand_error_markdown(runs)
        if hands:
            lines += [
                "## Error between the hands",
                "",
                f"Per {group_by}: {results.HAND_ERROR_MEANING}.",
                "",
                hands,
            ]
        repeated = results.repeated_markdown(runs)
        if repeated:
            lines += [
                "## Success over repeated executions",
                "",
                f"Per row: {results.REPEATED_MEANING}.",
                "",
                repeated,
            ]
        orders = results.order_markdown(runs)
        if orders:
            lines += [
                "## Primitive orders run",
                "",
                f"Per row: {results.ORDER_MEANING}.",
                "",
                orders,
            ]
        failures = results.failure_markdown(runs)
        if failures:
            lines += [
                "## Why executions failed",
                "",
                f"Per row: {results.FAILURE_MEANING}.",
                "",
                failures,
            ]
        lines += self.fits_section()
        lines += self.paired_section(units, paired)
        lines += self.missing_section(missing)
        ran = "# the recorded evaluations' own commands:" if req.compare_only else "# which ran:"
        lines += [
            "## Commands",
            "",
            "```bash",
            req.command_line(),
            ran,
            *self.commands,
            "```",
            "",
            "## Versions",
            "",
            *(f"- {k} {v}" for k, v in summary["versions"].items()),
            "",
        ]
        report = self.out / results.COMPARISON_REPORT
        report.write_text("\n".join(lines))
        self.say(table)
        self.say(f"comparison: {report}")
        return report
