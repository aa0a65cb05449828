"""``hdril reproduce``: the paper's comparison, end to end, from one command.

Generates (or reuses) the train and test files, trains every variant of the paper's Table 2 and
the planner with the configs in ``conf/<task>/`` (each a real ``hdril fit`` in its own process),
evaluates all of them on the same held-out starts (HDR-IL = planner + ResInt Multi), adds the
expert's upper bound, and writes one comparison table with the exact commands, seeds and versions.

Scales: ``small`` (a few dozen demos, small networks, minutes: demos and tests) and ``paper``
(the paper's 2,500 / 4,700 training demos and 127 / 281 test starts, Table 1 sizes; hours).
Everything is resumable: finished data files, trained runs (their ``last.ckpt``) and finished
evaluations are kept and reused when the same command runs again.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from hdril import run_dirs
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.jsonsafe import write_json
from hdril.models.catalog import (
    EXPERT,
    HDR_IL,
    PLANNER,
    TABLE_2,
    entry,
    label,
    trainable_names,
)
from hdril.resources import conf_dir as find_conf_dir


@dataclass(frozen=True)
class Scale:
    """Data sizes, the overlay configs laid on each variant's config, and time budgets."""

    train_demos: dict[str, int]
    test_demos: dict[str, int]
    profile: str  # overlay of the dynamics variants' configs
    planner_profile: str  # overlay of the planner's config
    budgets: dict[str, str] = field(default_factory=dict)  # name -> trainer.max_time
    default_budget: str | None = None


SCALES = {
    "small": Scale(
        {"table_lift": 48, "peg_in_hole": 16},
        {"table_lift": 10, "peg_in_hole": 4},
        "scale/small.yaml",
        "scale/small.yaml",
    ),
    "paper": Scale(
        {"table_lift": 2500, "peg_in_hole": 4700},
        {"table_lift": 127, "peg_in_hole": 281},
        "scale/paper.yaml",
        "scale/paper_planner.yaml",
        # the goal: HDR-IL's dynamics models in 30 minutes; the other rows get less
        budgets={"resint_multi": "00:00:30:00", PLANNER: "00:00:08:00"},
        default_budget="00:00:10:00",
    ),
}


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
    budgets: dict[str, str] = field(default_factory=dict)  # overrides of the scale's budgets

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
        for name, budget in sorted(self.budgets.items()):
            args += ["--budget", f"{name}={budget}"]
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
        scale = SCALES[self.scale]
        if self.task not in scale.train_demos:
            raise HdrilError(f"--task must be one of {sorted(scale.train_demos)}, got {self.task}")
        for name, budget in self.budgets.items():
            parts = budget.split(":")
            if len(parts) != 4 or not all(p.isdigit() for p in parts) or not any(map(int, parts)):
                raise HdrilError(f"--budget {name}={budget}: expected a positive DD:HH:MM:SS")
            if name != PLANNER and name not in trainable_names():
                raise HdrilError(
                    f"--budget {name}=...: no such model; one of {PLANNER}, "
                    f"{', '.join(trainable_names())}"
                )
        if self.variants:
            unknown = [v for v in self.variants if v not in trainable_names()]
            if unknown:
                raise HdrilError(
                    f"--variants: unknown {', '.join(unknown)}; "
                    f"choose from {', '.join(trainable_names())}"
                )
        check_output_path(self.out, "--out", directory=True)
        if self.data_dir is not None:
            check_output_path(self.data_dir, "--data-dir", directory=True)


def _hdr_il_parts() -> tuple[str, ...]:
    """The models HDR-IL evaluates together (its dynamics model and the planner)."""
    hdr_il = entry(HDR_IL)
    assert hdr_il is not None
    return hdr_il.made_of


def available_variants(conf_dir: Path, task: str, wanted: tuple[str, ...] | None) -> list[str]:
    """Table 2 variants with a config for ``task`` (or exactly ``wanted``, each checked)."""
    names = list(wanted or [v for v in TABLE_2 if (conf_dir / task / f"{v}.yaml").is_file()])
    for name in names:
        if not (conf_dir / task / f"{name}.yaml").is_file():
            raise HdrilError(f"no config {conf_dir / task / name}.yaml for variant {name!r}")
    if not names:
        raise HdrilError(f"{conf_dir / task}: no variant configs (*.yaml) there; pass --conf-dir")
    dynamics = [part for part in _hdr_il_parts() if part != PLANNER]
    if not set(dynamics) <= set(names):
        raise HdrilError(f"{label(HDR_IL)} needs the {', '.join(dynamics)} variant")
    if not (conf_dir / task / f"{PLANNER}.yaml").is_file():
        raise HdrilError(f"no planner config {conf_dir / task / PLANNER}.yaml")
    return names


def _hdril(*args: str) -> list[str]:
    return [sys.executable, "-m", "hdril.cli", *args]


def _run(cmd: list[str], log: Path, threads: int) -> None:
    """Run one command with its output in ``log``; a failure names the log."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    env.setdefault("WANDB_MODE", "offline")
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("a") as handle:
        handle.write(f"$ {shlex.join(cmd)}\n")
        handle.flush()
        code = subprocess.call(cmd, stdout=handle, stderr=subprocess.STDOUT, env=env)
    if code != 0:
        tail = log.read_text().splitlines()[-15:]
        raise HdrilError(f"command failed ({code}); see {log}:\n  " + "\n  ".join(tail))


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
        self.variants = available_variants(self.conf, request.task, request.variants)
        self.commands: list[str] = []
        self.total_steps = 2 + len(self._fit_order()) + len(self.evaluations())

    def _done(self, label: str) -> None:
        with self._lock:
            self._steps_done += 1
            if self._step:
                self._step(self._steps_done, self.total_steps, label)

    def _fit_order(self) -> list[str]:
        # HDR-IL's parts first: they have the longest budgets and matter most
        names = [n for n in _hdr_il_parts() if n in self.variants or n == PLANNER]
        return names + [n for n in self.variants if n not in names]

    # -- data --------------------------------------------------------------------------------
    def generate(self) -> None:
        req = self.request
        for split, path, demos in (
            ("train", self.train_path, self.scale.train_demos[req.task]),
            ("test", self.test_path, self.scale.test_demos[req.task]),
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

    # -- training ------------------------------------------------------------------------------
    def fit_args(self, name: str) -> list[str]:
        req = self.request
        profile = self.scale.planner_profile if name == PLANNER else self.scale.profile
        args = ["-c", str(self.conf / req.task / f"{name}.yaml")]
        args += ["-c", str(self.conf / profile)]
        budget = req.budgets.get(name) or self.scale.budgets.get(name) or self.scale.default_budget
        if budget:
            args += ["--trainer.max_time", budget]
        args += [
            "--data.train_path", str(self.train_path),
            "--data.test_path", str(self.test_path),
            "--run_root", str(self.out / "runs"),
            "--run_name", run_dirs.seed_name(req.seed),
            "--seed_everything", str(req.seed),
            *req.extra_fit_args,
        ]  # fmt: skip
        return args

    def run_dir(self, name: str) -> Path:
        req = self.request
        return run_dirs.training_run(
            self.out / "runs", req.task, name, run_dirs.seed_name(req.seed)
        )

    def _fit(self, name: str, threads: int) -> None:
        run = self.run_dir(name)
        log = self.out / "logs" / f"fit_{name}.log"
        done = run / run_dirs.FINISHED_FILE
        if done.is_file():
            self.say(f"fit: {name} already trained ({run})")
            self._done(f"fit {name}")
            return
        args = ["fit", *self.fit_args(name)]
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

    def train(self) -> None:
        names = self._fit_order()
        for name in names:
            self.commands.append(shlex.join(["hdril", "fit", *self.fit_args(name)]))
        jobs = min(self.request.jobs, len(names))
        threads = max(1, (os.cpu_count() or 1) // jobs)
        with ThreadPoolExecutor(jobs) as pool:
            for future in [pool.submit(self._fit, name, threads) for name in names]:
                future.result()

    # -- evaluation ----------------------------------------------------------------------------
    def evaluations(self) -> list[tuple[str, list[str]]]:
        """(directory name, evaluate arguments) of every row of the comparison."""
        req = self.request
        common = [
            "--test", str(self.test_path),
            "--workers", str(req.workers),
            "--samples", str(req.samples),
            "--seed", str(req.seed),
            "--gifs", str(req.gifs),
        ]  # fmt: skip
        best = {n: str(run_dirs.checkpoint(self.run_dir(n))) for n in self.variants}
        planner = str(run_dirs.checkpoint(self.run_dir(PLANNER)))
        (dynamics,) = [part for part in _hdr_il_parts() if part != PLANNER]
        rows = [(EXPERT, ["--expert", *common])]
        rows.append((HDR_IL, ["--ckpt", best[dynamics], "--planner", planner, *common]))
        rows += [(name, ["--ckpt", best[name], *common]) for name in self.variants]
        return rows

    def evaluate(self) -> list[results.EvalRun]:
        runs = []
        for name, args in self.evaluations():
            out = self.out / "eval" / name
            cmd = _hdril("evaluate", "--task", self.request.task, *args, "--out", str(out))
            self.commands.append(shlex.join(["hdril", *cmd[3:]]))
            if not results.is_evaluation_dir(out):
                self.say(f"evaluate: {name} ...")
                threads = max(1, (os.cpu_count() or 1) // self.request.workers)
                _run(cmd, self.out / "logs" / f"evaluate_{name}.log", threads)
            runs.append(results.load_run(out))
            self._done(f"evaluate {name}")
        return runs

    # -- all ---------------------------------------------------------------------------------
    def run(self) -> Path:
        started = time.perf_counter()
        self.out.mkdir(parents=True, exist_ok=True)
        self.generate()
        self.train()
        runs = self.evaluate()
        table = results.comparison_table(runs)
        req = self.request
        group_by = next((r.errors.group_by for r in runs if r.errors is not None), "primitive")
        summary = {
            "task": req.task,
            "scale": req.scale,
            "seed": req.seed,
            "train_path": str(self.train_path),
            "test_path": str(self.test_path),
            "evaluations": [str(self.out / "eval" / name) for name, _ in self.evaluations()],
            "command": req.command_line(),
            "commands": self.commands,
            "versions": results.package_versions(),
            "wall_s": round(time.perf_counter() - started, 1),
        }
        write_json(self.out / results.COMPARISON_FILE, summary)
        lines = [
            f"# {req.task}: variants compared ({req.scale} scale, seed {req.seed})",
            "",
            f"{runs[0].num_starts} held-out starts from `{self.test_path}`; error per "
            f"{group_by} in cm (mean ± one s.d. over predicted ticks); "
            "success = the task's own check after IK execution, 95 % Wilson interval.",
            "",
            table,
            "## Commands",
            "",
            "```bash",
            req.command_line(),
            "# which ran:",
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
