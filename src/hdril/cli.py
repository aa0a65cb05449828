"""The hdril command: data, training, evaluation, sweeps and reports for HDR-IL.

Each sub-command is a thin layer over a library function; errors in the user's input surface as
one ``hdril: error: ...`` line and exit status 2 (1 for a dataset that fails validation).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from hdril.errors import HdrilError, WriteFailed
from hdril.orders import PLANNER_ORDERS
from hdril.paths import check_output_path, path_arg

MAX_PIXELS = 4096  # the tiny renderer aborts the process on frames it cannot allocate
ALLOW_HELP = (
    "also load checkpoints of this model class (pkg.mod.Class or pkg.mod.*) that is not "
    "hdril's own; only for files you trust (also: HDRIL_ALLOW_CLASS)"
)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _load_yaml(path: Path) -> dict[str, Any]:
    from hdril.yaml_file import read_yaml

    data = read_yaml(path, str(path), missing="no such config file") or {}
    if not isinstance(data, dict):
        raise HdrilError(f"{path}: expected a mapping with task_config / physics / rig")
    unknown = sorted(set(data) - {"task_config", "physics", "rig"})
    if unknown:
        raise HdrilError(f"{path}: unknown section(s) {', '.join(unknown)}")
    return data


# -- generate ---------------------------------------------------------------------------------
class OneLineErrorParser(argparse.ArgumentParser):
    """A usage mistake is one line naming it and where to look, not the whole usage text."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def cmd_generate(args: argparse.Namespace) -> int:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from hdril.data.generate import (
        GenerateRequest,
        GeneratorSpec,
        check_request,
        generate,
        parse_shard,
    )

    config = _load_yaml(Path(args.config)) if args.config else {}
    rig = dict(config.get("rig", {}))
    if args.grasp_mode:
        rig["grasp_mode"] = args.grasp_mode
    spec = GeneratorSpec(args.task, config.get("task_config", {}), config.get("physics", {}), rig)
    request = GenerateRequest(
        spec=spec,
        split=args.split,
        demos=args.demos,
        out=Path(args.out),
        seed=args.seed,
        workers=args.workers,
        shard=parse_shard(args.shard),
        max_attempts=args.max_attempts,
        overwrite=args.overwrite,
    )
    check_request(request)
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("success {task.fields[rate]}"),
        TextColumn("{task.fields[speed]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    progress = Progress(*columns, disable=args.quiet, transient=False)
    bar = progress.add_task(f"{args.task}/{args.split}", total=None, rate="-", speed="-")
    started = time.perf_counter()
    first_done: list[int] = []

    def report(done: int, total: int, attempts: int, successes: int) -> None:
        if not first_done:
            first_done.append(done)
        elapsed = time.perf_counter() - started
        made = done - first_done[0]
        speed = f"{made / elapsed:.2f} demos/s" if made and elapsed > 0 else "-"
        rate = f"{100 * successes / attempts:.1f}%" if attempts else "-"
        progress.update(bar, completed=done, total=total, rate=rate, speed=speed)

    def notice(text: str) -> None:
        print(f"hdril: note: {text}", file=sys.stderr)

    try:
        with progress:
            result = generate(request, report, notice)
    except KeyboardInterrupt:
        print(
            f"interrupted: {request.out} keeps every demo written so far; run the same "
            "command again to finish it",
            file=sys.stderr,
        )
        return 130
    print(
        f"{result.path}: wrote {result.written} demos ({result.total_demos} in file) in "
        f"{result.seconds:.1f} s; {result.attempts} attempts, expert success "
        f"{100 * result.success_rate:.1f}%"
        if result.written
        else f"{result.path}: already complete ({result.total_demos} demos), nothing to do"
    )
    return 0


# -- dataset ----------------------------------------------------------------------------------
def cmd_info(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from hdril.data.reader import DemoDataset

    console = Console()
    for path in args.paths:
        ds = DemoDataset(path)
        m = ds.meta
        arrays = ds.load(("parameters", "sequence"))
        table = Table(title=str(path), show_header=False, title_justify="left")
        table.add_column("field", style="bold")
        table.add_column("value")
        k, n = m.shard
        shard = f" (shard {k}/{n})" if n > 1 else ""
        physics = m.generator_config["physics"]
        rows = [
            ("task / split", f"{m.task} / {m.split}"),
            ("demos", f"{m.num_demos} of {m.target_demos}{shard}"),
            ("expert attempts", f"{m.attempts} ({100 * m.success_rate():.1f}% succeeded)"),
            ("root seed", str(m.root_seed)),
            ("ticks x features", f"{m.num_ticks} x {m.num_features}"),
            ("entities", ", ".join(m.entity_names)),
            (
                "primitives",
                ", ".join(f"{p}:{t}" for p, t in zip(m.primitive_names, m.primitive_ticks)),
            ),
            *(
                [
                    (
                        "primitive orders",
                        "\n".join(
                            f"{name} ({int((arrays.sequence == s).sum())} demos)"
                            for s, name in enumerate(m.order_names())
                        ),
                    )
                ]
                if len(m.primitive_sequences) > 1
                else []
            ),
            ("phases", ", ".join(m.phase_names)),
            ("grasp mode", str(m.generator_config["rig"]["grasp_mode"])),
            (
                "tick",
                f"{physics['substeps']} x {physics['time_step']} s",
            ),
            ("format / code", f"v{m.format_version} / {m.code_version}"),
            ("file size", f"{Path(path).stat().st_size / 1e6:.1f} MB"),
        ]
        for name, value in rows:
            table.add_row(name, value)
        if len(arrays):
            for j, name in enumerate(m.parameter_names):
                column = arrays.parameters[:, j]
                table.add_row(f"  {name}", f"{column.min():+.4f} .. {column.max():+.4f}")
        console.print(table)
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from hdril.data.reader import validate_dataset

    status = 0
    for path in args.paths:
        meta, problems = validate_dataset(path)
        if problems:
            status = 1
            for problem in problems:
                print(f"{path}: {problem}", file=sys.stderr)
        else:
            print(f"{path}: ok ({meta.num_demos} demos of {meta.task}/{meta.split})")
    return status


def cmd_merge(args: argparse.Namespace) -> int:
    from hdril.data.merge import merge_datasets

    check_output_path(args.out, "--out", suffixes=(".h5", ".hdf5"))
    meta = merge_datasets(
        [Path(p) for p in args.shards], Path(args.out), allow_incomplete=args.allow_incomplete
    )
    print(f"{args.out}: {meta.num_demos} demos merged from {len(args.shards)} files")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from hdril.data.replay import resimulate

    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise HdrilError(f"--tolerance must be a finite number >= 0, got {args.tolerance}")
    result = resimulate(Path(args.path), args.demo)
    verdict = "identical" if result.max_abs_difference == 0.0 else "DIFFERENT"
    print(
        f"{args.path} demo {args.demo} (index {result.index}, attempt {result.attempt}): "
        f"re-simulated states {verdict} (max |difference| {result.max_abs_difference:.3g})"
    )
    return 0 if result.max_abs_difference <= args.tolerance else 1


def cmd_export(args: argparse.Namespace) -> int:
    from hdril.data.export import export_dataset

    out = export_dataset(
        Path(args.dataset),
        args.format,
        Path(args.out),
        val_fraction=args.val_fraction,
        split_seed=args.split_seed,
        overwrite=args.overwrite,
    )
    print(f"{out}: {args.format} export of {args.dataset}")
    return 0


# -- pictures ---------------------------------------------------------------------------------
def cmd_render(args: argparse.Namespace) -> int:
    from hdril.data.replay import render_demo
    from hdril.sim.render import Camera

    for option, value in (("--width", args.width), ("--height", args.height)):
        if not 16 <= value <= MAX_PIXELS:
            raise HdrilError(f"{option} must be between 16 and {MAX_PIXELS} pixels, got {value}")
    if not (math.isfinite(args.fps) and 0 < args.fps <= 100):
        raise HdrilError(f"--fps must be a number in (0, 100], got {args.fps}")
    out = check_output_path(args.out, "--out", overwrite=True, suffixes=(".gif",))
    if Path(args.dataset).exists() and out.resolve() == Path(args.dataset).resolve():
        raise HdrilError(f"--out {out} is the dataset itself; give a .gif path")
    camera = Camera(width=args.width, height=args.height)
    out = render_demo(Path(args.dataset), args.demo, Path(args.out), camera=camera, fps=args.fps)
    print(f"{out}: wrote GIF of demo {args.demo}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from hdril.data.reader import DemoDataset
    from hdril.report.plots import plot_demo_trajectories

    out = check_output_path(args.out, "--out", overwrite=True, suffixes=PLOT_SUFFIXES)
    ds = DemoDataset(args.dataset)
    demo = ds.demo(args.demo)
    title = f"{ds.meta.task} {ds.meta.split} demo {args.demo} (index {int(demo['index'])})"
    end = ds.meta.sequence_ticks(int(demo["sequence"]))  # the padding after it holds still
    out = plot_demo_trajectories(
        ds.meta, demo["states"][:end], out, primitive=demo["primitive"][:end], title=title
    )
    print(f"{out}: wrote trajectory plot of demo {args.demo}")
    return 0


# -- evaluation -------------------------------------------------------------------------------
def cmd_evaluate(args: argparse.Namespace) -> int:
    from hdril.control.jitter import DEFAULT_JITTER_M
    from hdril.eval.evaluate import EvaluationRequest, evaluate
    from hdril.eval.results import (
        EVALUATION_FILE,
        PROJECTIONS_FILE,
        REPORT_FILE,
        markdown_report,
        parse_run,
    )
    from hdril.models.loading import allow_classes

    allow_classes(args.allow_class)
    if args.expert == bool(args.ckpt):
        raise HdrilError("give either --ckpt (a trained model) or --expert")
    ckpt = Path(args.ckpt) if args.ckpt else None
    if args.out:
        out = Path(args.out)
    elif ckpt is not None:
        from hdril.run_dirs import evaluation_dir, run_of

        out = evaluation_dir(run_of(ckpt))
    else:
        raise HdrilError("--expert needs --out (there is no run directory to write into)")
    check_output_path(out, "--out", directory=True)
    if ckpt is not None and not ckpt.is_file():
        raise HdrilError(f"--ckpt {ckpt}: no such checkpoint file")
    if args.planner and not Path(args.planner).is_file():
        raise HdrilError(f"--planner {args.planner}: no such checkpoint file")
    request = EvaluationRequest(
        test_path=Path(args.test),
        out=out,
        checkpoint=ckpt,
        planner=Path(args.planner) if args.planner else None,
        label=args.label,
        samples=args.samples,
        seed=args.seed,
        workers=args.workers,
        replan=not args.no_replan,
        gifs=args.gifs,
        max_starts=args.max_starts,
        task=args.task,
        pushes=args.pushes,
        planner_orders=args.planner_orders,
        executions=args.executions,
        jitter_m=DEFAULT_JITTER_M if args.jitter is None else args.jitter,
    )
    request.check()
    with _stage_bars(quiet=args.quiet) as progress:
        result = evaluate(request, overwrite=args.overwrite, progress=progress)
    print(markdown_report([parse_run(result, out)]))
    print(f"{out}: {EVALUATION_FILE}, {REPORT_FILE}, {PROJECTIONS_FILE}")
    return 0


def cmd_paired(args: argparse.Namespace) -> int:
    from hdril.eval.paired import MODES, compare_dirs, comparison_markdown
    from hdril.jsonsafe import write_json

    if args.json:
        check_output_path(args.json, "--json", overwrite=args.overwrite, suffixes=(".json",))
    modes = MODES if args.mode == "both" else (args.mode,)
    comparison = compare_dirs(args.a, args.b, modes)
    print(comparison_markdown(comparison), end="")
    if args.json:
        write_json(Path(args.json), comparison)
        print(f"{args.json}: the counts, intervals and p-values")
    return 0


def cmd_planner_states(args: argparse.Namespace) -> int:
    from hdril.eval.planner_states import planner_states
    from hdril.jsonsafe import write_json

    if args.json:
        check_output_path(args.json, "--json", overwrite=args.overwrite, suffixes=(".json",))
    if args.limit is not None and args.limit < 1:
        raise HdrilError(f"--limit must be >= 1 start, got {args.limit}")
    if args.workers < 1:
        raise HdrilError(f"--workers must be >= 1, got {args.workers}")
    test, planner = Path(args.test), Path(args.planner)
    found = planner_states(test, planner, workers=args.workers, limit=args.limit)
    print(found.markdown(), end="")
    if args.json:
        write_json(Path(args.json), found.to_json(test, planner))
        print(f"{args.json}: the choices per boundary")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from hdril.reproduce import ReproduceRequest, Reproduction, Stopped

    out = Path(args.out) if args.out else Path("runs/reproduce") / f"{args.task}-{args.scale}"
    budgets = {}
    for item in args.budget:
        name, sep, value = item.partition("=")
        if not sep or value.count(":") != 3:
            raise HdrilError(f"--budget {item!r}: expected NAME=DD:HH:MM:SS")
        budgets[name] = value
    steps = {}
    for item in args.steps:
        name, sep, value = item.partition("=")
        counts = value.split(",")
        if not sep or not all(c.isdigit() for c in counts):
            raise HdrilError(
                f"--steps {item!r}: expected NAME=STEPS or NAME=STEPS,STEPS,... (one count per "
                "--seeds entry), e.g. resint_multi=911 or resint_multi=1333,1153,1150"
            )
        steps[name] = int(value) if len(counts) == 1 else tuple(int(c) for c in counts)
    family_configs: dict[str, tuple[Path, ...]] = {}
    for item in args.family_config:
        family, sep, value = item.partition("=")
        if not sep or not value:
            raise HdrilError(
                f"--family-config {item!r}: expected FAMILY=CONFIG, e.g. "
                "single=conf/size/single_at_multi_size.yaml"
            )
        family_configs[family] = (*family_configs.get(family, ()), Path(value))
    request = ReproduceRequest(
        task=args.task,
        scale=args.scale,
        out=out,
        conf_dir=Path(args.conf_dir) if args.conf_dir else None,
        data_dir=Path(args.data_dir) if args.data_dir else None,
        seed=args.seed,
        workers=args.workers,
        jobs=args.jobs,
        variants=tuple(args.variants) if args.variants else None,
        samples=args.samples,
        gifs=args.gifs,
        extra_fit_args=tuple(args.fit_arg),
        family_configs=family_configs,
        tune=args.tune,
        tune_budget=args.tune_budget,
        tune_storage=args.tune_storage,
        tune_workers=args.tune_workers,
        tune_prior=Path(args.tune_prior) if args.tune_prior else None,
        tune_score=args.tune_score,
        pushes=args.pushes,
        recipes=Path(args.recipes) if args.recipes else None,
        progress_planner=args.progress_planner,
        executions=args.executions,
        compare_only=args.compare_only,
        budgets=budgets,
        steps=steps,
        seeds=tuple(args.seeds) if args.seeds is not None else None,
        baselines=() if args.no_baselines else (tuple(args.baselines) if args.baselines else None),
    )
    request.check()
    from rich.progress import Progress

    with Progress(*_bar_columns(), disable=args.quiet, transient=False) as progress:
        bar = progress.add_task("reproduce", total=None)

        def step(done: int, total: int, label: str) -> None:
            progress.update(bar, completed=done, total=total, description=f"reproduce: {label}")

        try:
            Reproduction(request, step=step).run()  # print() goes above the live bar
        except (KeyboardInterrupt, Stopped) as exc:
            progress.stop()
            print(
                f"interrupted: {request.out} keeps every finished fit and evaluation, and each "
                "stopped fit its checkpoints; run the same command to resume",
                file=sys.stderr,
            )
            return exc.code if isinstance(exc, Stopped) else 130
    return 0


def _bar_columns() -> tuple:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )


class _stage_bars:
    """One progress bar per evaluation stage (projections, rollouts...), with ETA, on stderr."""

    def __init__(self, quiet: bool) -> None:
        from rich.console import Console
        from rich.progress import Progress

        self._progress = Progress(
            *_bar_columns(), disable=quiet, transient=False, console=Console(stderr=True)
        )
        self._bars: dict[str, Any] = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage not in self._bars:
            self._bars[stage] = self._progress.add_task(stage, total=total)
        self._progress.update(self._bars[stage], completed=done, total=total)

    def __enter__(self) -> _stage_bars:
        self._progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._progress.__exit__(*exc)


# -- report -----------------------------------------------------------------------------------
def cmd_report(args: argparse.Namespace) -> int:
    from hdril.eval.results import load_runs
    from hdril.models.loading import allow_classes
    from hdril.report.dashboard import ReportOptions, write_report

    allow_classes(args.allow_class)
    check_output_path(args.out, "--out", directory=True)
    if args.wandb:
        from hdril.optional import require

        require("wandb", "wandb", "--wandb")
    runs = load_runs(args.runs, study=args.study)
    options = ReportOptions(
        max_gifs=args.max_gifs,
        trajectory_demo=args.demo,
        attention=not args.no_attention,
        attention_primitive=args.attention_primitive,
        attention_step=args.attention_step,
        attention_layer=args.attention_layer,
        attention_threshold=args.attention_threshold,
        paired_reference=args.paired_reference,
    )
    if args.title:
        options.title = args.title
    report = write_report(runs, Path(args.out), options)
    if args.wandb:
        from hdril.report.wandb_log import log_to_wandb

        folders = log_to_wandb(runs, Path(args.out), report, max_videos=args.max_gifs)
        if folders:
            where = folders[0].parent
            print(f"wandb: {len(folders)} runs under {where} (upload: wandb sync {where}/*run-*)")
        else:
            print("wandb: disabled by WANDB_MODE, nothing logged")
    print(f"dashboard of {len(runs)} runs: {report.path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from hdril import __version__
    from hdril.models.catalog import learned_names
    from hdril.reproduce import SCALES
    from hdril.sim.scene import GraspMode
    from hdril.sim.seeding import SPLITS
    from hdril.sim.tasks import TASKS

    parser = OneLineErrorParser(
        prog="hdril",
        description=__doc__.splitlines()[0],
        epilog="hdril COMMAND --help describes each command; fit/validate/test/predict take "
        "LightningCLI's options (-c CONFIG.yaml, --trainer.*, --model.*, --data.*).",
    )
    parser.add_argument("--version", action="version", version=f"hdril {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, text in LIGHTNING_HELP.items():
        sub.add_parser(name, help=text, add_help=False)  # listed here; LightningCLI parses them

    g = sub.add_parser("generate", help="simulate seeded expert demonstrations into a dataset")
    g.add_argument("--task", required=True, choices=sorted(TASKS))
    g.add_argument("--split", required=True, choices=list(SPLITS))
    g.add_argument("--demos", type=int, required=True, help="demos in the split (all shards)")
    g.add_argument(
        "--out", type=path_arg, required=True, help="dataset file (.h5); resumed if it exists"
    )
    g.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    g.add_argument("--workers", type=int, default=1, help="simulator processes (default 1)")
    g.add_argument("--shard", default="1/1", help="K/N: generate the K-th of N disjoint shares")
    g.add_argument("--grasp-mode", choices=[m.value for m in GraspMode], default=None)
    g.add_argument(
        "--config", type=path_arg, help="YAML with task_config / physics / rig overrides"
    )
    g.add_argument("--max-attempts", type=int, default=25, help="per demo before giving up")
    g.add_argument("--overwrite", action="store_true", help="replace an existing, different file")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_generate)

    d = sub.add_parser("dataset", help="inspect, check, merge and re-simulate dataset files")
    dsub = d.add_subparsers(dest="dataset_command", required=True, metavar="ACTION")
    info = dsub.add_parser("info", help="summary table of one or more files")
    info.add_argument("paths", type=path_arg, nargs="+")
    info.set_defaults(func=cmd_info)
    val = dsub.add_parser("validate", help="check layout, counts and every demo")
    val.add_argument("paths", type=path_arg, nargs="+")
    val.set_defaults(func=cmd_validate)
    merge = dsub.add_parser("merge", help="join shard files into one dataset")
    merge.add_argument("shards", type=path_arg, nargs="+")
    merge.add_argument("--out", type=path_arg, required=True)
    merge.add_argument("--allow-incomplete", action="store_true")
    merge.set_defaults(func=cmd_merge)
    replay = dsub.add_parser("replay", help="re-simulate one demo from its seed and compare")
    replay.add_argument("path", type=path_arg)
    replay.add_argument("--demo", type=int, default=0, help="position in index order")
    replay.add_argument("--tolerance", type=float, default=0.0)
    replay.set_defaults(func=cmd_replay)
    export = dsub.add_parser(
        "export", help="write a dataset in robomimic's or LeRobot's layout, for their trainers"
    )
    export.add_argument("dataset", type=path_arg, help="hdril dataset file (.h5)")
    export.add_argument("--format", required=True, choices=("robomimic", "lerobot"))
    export.add_argument(
        "--out", type=path_arg, required=True, help="robomimic: a .hdf5 file; lerobot: a folder"
    )
    export.add_argument(
        "--val-fraction",
        type=float,
        default=0.1,
        help="share of a training file's demos in the valid split (the DataModule's default)",
    )
    export.add_argument(
        "--split-seed", type=int, default=0, help="seed of that split (data.split_seed)"
    )
    export.add_argument("--overwrite", action="store_true", help="replace an existing export")
    export.set_defaults(func=cmd_export)

    r = sub.add_parser("render", help="GIF of a stored demo (tiny renderer, headless)")
    r.add_argument("--dataset", type=path_arg, required=True)
    r.add_argument("--demo", type=int, default=0, help="position in index order")
    r.add_argument("--out", type=path_arg, required=True)
    r.add_argument("--fps", type=float, default=10.0)
    r.add_argument("--width", type=int, default=320)
    r.add_argument("--height", type=int, default=240)
    r.set_defaults(func=cmd_render)

    p = sub.add_parser("plot", help="PNG of one demo's state trajectories")
    p.add_argument("--dataset", type=path_arg, required=True)
    p.add_argument("--demo", type=int, default=0)
    p.add_argument("--out", type=path_arg, required=True)
    p.set_defaults(func=cmd_plot)

    from hdril.sweep.command import add_sweep_parser

    add_sweep_parser(sub)

    rpt = sub.add_parser("report", help="HTML dashboard (and wandb runs) comparing evaluations")
    rpt.add_argument(
        "runs", type=path_arg, nargs="+", help="evaluation dirs, or folders whose subfolders are"
    )
    rpt.add_argument(
        "--out", type=path_arg, required=True, help="folder for index.html (nothing goes outside)"
    )
    rpt.add_argument("--wandb", action="store_true", help="also log to wandb (offline default)")
    rpt.add_argument("--study", help="study name for grouping (default: the runs' folder name)")
    rpt.add_argument("--title", help="page title")
    rpt.add_argument("--attention-primitive", help="primitive of the attention picture (first)")
    rpt.add_argument(
        "--attention-step",
        type=int,
        default=None,
        help="step in its window (default 1, or 0 where the encoder reads only the start state)",
    )
    rpt.add_argument("--attention-layer", type=int, default=-1, help="GAT layer (-1: last)")
    rpt.add_argument("--attention-threshold", type=float, default=0.08, help="edges drawn above")
    rpt.add_argument("--no-attention", action="store_true", help="skip loading checkpoints")
    rpt.add_argument(
        "--paired-reference",
        default="HDR-IL",
        metavar="LABEL",
        help="the row every other is paired with start by start (default HDR-IL)",
    )
    rpt.add_argument("--max-gifs", type=int, default=6, help="rollout GIFs embedded per run")
    rpt.add_argument("--demo", type=int, default=0, help="test demo of the trajectory plots")
    rpt.add_argument("--allow-class", action="append", default=[], metavar="CLASS", help=ALLOW_HELP)
    rpt.set_defaults(func=cmd_report)

    e = sub.add_parser(
        "evaluate", help="trajectory errors and closed-loop success of a model on a test file"
    )
    e.add_argument("--task", choices=sorted(TASKS), help="checked against the test file's task")
    e.add_argument("--ckpt", type=path_arg, help="dynamics-model checkpoint (single or Multi)")
    e.add_argument(
        "--planner", type=path_arg, help="planner checkpoint: with a Multi model, that is HDR-IL"
    )
    e.add_argument("--expert", action="store_true", help="execute the demonstrations themselves")
    e.add_argument("--test", type=path_arg, required=True, help="held-out dataset file (.h5)")
    e.add_argument(
        "--out", type=path_arg, help="evaluation directory (default: <run>/evaluation[-N])"
    )
    e.add_argument("--label", help="row name in tables (default from the variant)")
    e.add_argument("--samples", type=int, default=8, help="latent samples averaged (default 8)")
    e.add_argument("--seed", type=int, default=0, help="seed of the latent samples")
    e.add_argument("--workers", type=int, default=1, help="simulator processes (default 1)")
    e.add_argument("--no-replan", action="store_true", help="skip the re-planned rollouts")
    e.add_argument("--gifs", type=int, default=0, help="render the first N rollouts as GIFs")
    e.add_argument("--max-starts", type=int, help="evaluate only the first N test starts")
    e.add_argument(
        "--pushes",
        type=int,
        metavar="SEED",
        help="disturb every rollout by the task's push rule, drawn from SEED (default: none)",
    )
    e.add_argument(
        "--planner-orders",
        choices=PLANNER_ORDERS,
        default="free",
        help="free (the paper's): the planner's choice, whatever it is; declared: its best "
        "choice that keeps the run one of the orders the data declares (default free)",
    )
    e.add_argument(
        "--executions",
        type=int,
        default=1,
        metavar="K",
        help="execute every start K times, the first as predicted, the others jittered "
        "(--jitter): each start's success fraction, beside the single execution's (default 1)",
    )
    e.add_argument(
        "--jitter",
        type=float,
        metavar="METRES",
        help="s.d. of the seeded normal draw added to every commanded gripper position in the "
        "repeated executions (default 1e-6: a micrometre)",
    )
    e.add_argument("--overwrite", action="store_true", help="replace an existing evaluation")
    e.add_argument("--quiet", action="store_true", help="no progress bars")
    e.add_argument("--allow-class", action="append", default=[], metavar="CLASS", help=ALLOW_HELP)
    e.set_defaults(func=cmd_evaluate)

    pr = sub.add_parser(
        "paired",
        help="two rows' success compared start by start (paired interval, McNemar test)",
        description="Pairs evaluation A[i] with B[i] (e.g. one pair per training seed): the "
        "starts each succeeds on and the other fails, the difference of success with "
        "Newcombe's paired 95 %% interval and the exact McNemar p, per pair and pooled.",
    )
    pr.add_argument("--a", nargs="+", required=True, type=path_arg, metavar="DIR",
                    help="evaluation directories of row A")  # fmt: skip
    pr.add_argument("--b", nargs="+", required=True, type=path_arg, metavar="DIR",
                    help="evaluation directories of row B, in the same order")  # fmt: skip
    pr.add_argument(
        "--mode",
        choices=("open_loop", "replanned", "both"),
        default="both",
        help="which success (default both; re-planned only where every pair has it)",
    )
    pr.add_argument("--json", type=path_arg, help="also write the figures to this .json file")
    pr.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    pr.set_defaults(func=cmd_paired)

    ps = sub.add_parser(
        "planner-states",
        help="a planner's choices on the demonstrations' states and on the tracked ones",
        description="Replays each held-out demonstration through the tracking controller and "
        "asks PLANNER at every boundary of its true order what comes next, once reading the "
        "demonstration's states and once the states the tracker reached: the share of right "
        "choices per boundary and the commonest wrong one.",
    )
    ps.add_argument("test", type=path_arg, help="held-out demonstrations (.h5)")
    ps.add_argument("planner", type=path_arg, help="planner checkpoint (.ckpt)")
    ps.add_argument("--workers", type=int, default=1, help="simulator processes")
    ps.add_argument("--limit", type=int, help="only the first LIMIT starts (a quick check)")
    ps.add_argument("--json", type=path_arg, help="also write the counts to this .json file")
    ps.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    ps.set_defaults(func=cmd_planner_states)

    rp = sub.add_parser(
        "reproduce",
        help="generate, train every Table 2 variant and HDR-IL, fit baselines, evaluate, compare",
    )
    rp.add_argument("--task", required=True, choices=sorted(TASKS))
    rp.add_argument("--scale", required=True, choices=list(SCALES))
    rp.add_argument(
        "--out", type=path_arg, help="output folder (default runs/reproduce/<task>-<scale>)"
    )
    rp.add_argument(
        "--data-dir", type=path_arg, help="where the train/test files live (default <out>/data)"
    )
    rp.add_argument("--seed", type=int, default=0, help="data seed (alone: also training seed)")
    rp.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        help="training seeds: each learned model once per seed on the same data; mean ± s.d.",
    )
    bl = rp.add_mutually_exclusive_group()
    bl.add_argument(
        "--baselines", nargs="+", help="closed-form baselines (default: average nearest ridge)"
    )
    bl.add_argument("--no-baselines", action="store_true", help="no baseline rows")
    rp.add_argument("--workers", type=int, default=2, help="simulator processes")
    rp.add_argument(
        "--jobs",
        type=int,
        default=2,
        help="trainings run at once; each gets the cores divided by JOBS as torch threads, "
        "at most OMP_NUM_THREADS where that is set (evaluations: the cores divided by --workers)",
    )
    rp.add_argument(
        "--variants",
        nargs="+",
        choices=learned_names(),
        metavar="VARIANT",
        help="Table 2 variants (default: all configured)",
    )
    rp.add_argument("--samples", type=int, default=8)
    rp.add_argument("--gifs", type=int, default=1, help="rollout GIFs per variant")
    rp.add_argument("--fit-arg", action="append", default=[], help="extra hdril fit argument")
    rp.add_argument(
        "--family-config",
        action="append",
        default=[],
        metavar="FAMILY=CONFIG",
        help="another config for every fit and tuning trial of one family (single, multi, "
        "planner), after the scale's overlays and before its recipe: e.g. the single models at "
        "another network size, tuned and trained at that size",
    )
    rp.add_argument(
        "--conf-dir",
        type=path_arg,
        help="variant configs to use (default: ./conf, else the installed copy)",
    )
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp.add_argument(
        "--budget",
        action="append",
        default=[],
        metavar="NAME=DD:HH:MM:SS",
        help="training time of one model (planner, a variant), overriding the scale's",
    )
    rp.add_argument(
        "--steps",
        action="append",
        default=[],
        metavar="NAME=STEPS[,STEPS...]",
        help="train a model for this many optimiser steps with no time limit, instead of the "
        "scale's time budget: e.g. the step count its timed fit reached on another machine, so "
        "seeds trained on machines of different speeds get the same training; one count per "
        "training seed (in --seeds order) gives each seed its own",
    )
    rp.add_argument(
        "--tune",
        type=int,
        metavar="TRIALS",
        help="first tune each family's recipe (single, Multi, planner): an Optuna study of "
        "TRIALS trials over sweeps/<task>/recipe/<family>.yaml; its best values go into every "
        "fit of that family",
    )
    rp.add_argument(
        "--tune-budget",
        metavar="DD:HH:MM:SS",
        help="training time of one tuning trial (default: the scale's)",
    )
    rp.add_argument(
        "--tune-storage",
        help="Optuna storage of the studies, e.g. a PostgreSQL URL shared by several machines "
        "(default: <out>/tuning/optuna.db)",
    )
    rp.add_argument(
        "--tune-workers",
        type=int,
        metavar="N",
        help="trials run at once, each with cores / N threads (default: --jobs). Timed trials "
        "side by side get what the others leave, so their values depend on each other's load; "
        "the fair protocol runs them one at a time, as the final fits run "
        "(docs/results/README.md)",
    )
    rp.add_argument(
        "--tune-prior",
        metavar="DIR",
        help="with --tune, each family's study also tries the recipe another run tuned (its "
        "tuned/ folder, e.g. a related task's) as one of its TRIALS trials, so the study's best "
        "is at least as good on its metric (hdril sweep run --enqueue)",
    )
    rp.add_argument(
        "--tune-score",
        metavar="SPEC",
        help="with --tune, how a trial's validations become its value: best (the default), "
        "mean:K or median:K of its last K validations (hdril sweep run --score); a score other "
        "than best names its own studies",
    )
    rp.add_argument(
        "--recipes",
        metavar="DIR",
        help="instead of --tune, reuse the recipes another run tuned (its tuned/ folder: "
        "single.yaml, multi.yaml, planner.yaml), e.g. a related task's; copied into <out>/tuned",
    )
    rp.add_argument(
        "--pushes",
        type=int,
        metavar="SEED",
        help="evaluate every row a second time with the task's pushes drawn from SEED "
        "(hdril evaluate --pushes); rows and directories gain -pushed",
    )
    rp.add_argument(
        "--progress-planner",
        action="store_true",
        help="also train each seed's planner with progress_input (told the primitives run so "
        "far; same recipe and budget) into planner/seed<N>-progress, and evaluate HDR-IL again "
        "with it (rows hdr_il+progress)",
    )
    rp.add_argument(
        "--executions",
        type=int,
        default=1,
        metavar="K",
        help="execute every start K times in every evaluation, the others jittered by a "
        "micrometre (hdril evaluate --executions): each row's mean success fraction (default 1)",
    )
    rp.add_argument(
        "--compare-only",
        action="store_true",
        help="run no generation, fit or evaluation: write the comparison from the evaluations "
        "already recorded under OUT/eval (e.g. units run on other machines), naming those "
        "missing and the commands that make them",
    )
    rp.set_defaults(func=cmd_reproduce)
    return parser


LIGHTNING_HELP = {
    "fit": "train a model: hdril fit -c conf/<task>/<variant>.yaml (LightningCLI)",
    "validate": "validation metrics of a checkpoint (--ckpt_path)",
    "test": "test-set errors per primitive of a checkpoint (--ckpt_path)",
    "predict": "predicted trajectories of a checkpoint into the run directory",
}
LIGHTNING_COMMANDS = tuple(LIGHTNING_HELP)


def _run_lightning(argv: list[str]) -> int:
    try:
        from hdril.training import main as lightning_main
    except ImportError as exc:
        raise HdrilError(f"training commands are unavailable: {exc}") from None
    return int(lightning_main(argv) or 0)


def _report(exc: HdrilError, own_process: bool) -> int:
    print(f"hdril: error: {exc}", file=sys.stderr)
    if isinstance(exc, WriteFailed) and own_process:
        # HDF5 retries the failed buffers while the interpreter shuts down (pages of errors,
        # sometimes a crash); the committed demos are on disk already, so leave at once.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(2)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    own_process = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sweep"]:
        from hdril.sweep.command import default_action

        argv = default_action(argv)  # hdril sweep SPACE.yaml == hdril sweep run SPACE.yaml
    if argv and argv[0] in LIGHTNING_COMMANDS:
        try:
            return _run_lightning(argv)
        except HdrilError as exc:
            print(f"hdril: error: {exc}", file=sys.stderr)
            return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except HdrilError as exc:
        return _report(exc, own_process)


if __name__ == "__main__":
    sys.exit(main())
