"""``hdril sweep``: the command line over :mod:`hdril.sweep` (argument parsing and printing only).

    hdril sweep SPACE.yaml --trials N [--workers W] [--storage URL] [--study NAME]
    hdril sweep best    [--storage URL] [--study NAME] --out conf/best.yaml
    hdril sweep summary [--storage URL] [--study NAME]

``hdril sweep SPACE.yaml`` is short for ``hdril sweep run SPACE.yaml``. Imports of torch and Optuna
happen inside the commands, so building the ``hdril`` parser stays cheap.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from hdril.errors import HdrilError
from hdril.paths import path_arg

ACTIONS = ("run", "best", "summary")


def default_action(argv: Sequence[str]) -> list[str]:
    """``sweep X.yaml ...`` -> ``sweep run X.yaml ...``; anything else unchanged."""
    argv = list(argv)
    is_space = len(argv) >= 2 and argv[1].endswith((".yaml", ".yml"))
    if argv[:1] == ["sweep"] and is_space and argv[1] not in ACTIONS:
        argv.insert(1, "run")
    return argv


def _storage_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--storage",
        help="SQLAlchemy URL (postgresql+psycopg://user:pass@host/db), .db file or journal "
        ".log file (default: sqlite:///<run-root>/sweeps/optuna.db)",
    )
    p.add_argument("--study", help="study name (default: the space's, or the only one stored)")
    p.add_argument("--run-root", default="runs", help="where runs and the default storage go")


def add_sweep_parser(sub: Any) -> None:
    """Add ``sweep`` with its actions to the ``hdril`` sub-command parsers."""
    s = sub.add_parser("sweep", help="Optuna hyperparameter sweeps over a search-space file")
    ssub = s.add_subparsers(dest="sweep_command", required=True, metavar="ACTION")

    run = ssub.add_parser("run", help="run or resume a study (hdril sweep SPACE.yaml ...)")
    run.add_argument(
        "space", type=path_arg, help="search-space file, e.g. sweeps/table_lift/multi.yaml"
    )
    run.add_argument("--trials", type=int, required=True, help="trials the study should hold")
    run.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    run.add_argument("--threads", type=int, help="torch threads per worker (default cores/W)")
    run.add_argument(
        "-c",
        "--config",
        action="append",
        default=[],
        help="another config for every trial, after the space's (not exported)",
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="fixed override for every trial, e.g. trainer.max_epochs=3 (not exported)",
    )
    run.add_argument(
        "--enqueue",
        action="append",
        default=[],
        metavar="RECIPE.yaml",
        type=path_arg,
        help="a recipe to try as a trial before sampling (a value for every searched key, as "
        "hdril sweep best --params-only writes), e.g. the one a related task's study chose; "
        "not enqueued again once a trial holds it; repeatable",
    )
    run.add_argument(
        "--score",
        metavar="SPEC",
        help="how a trial's validations become its value, replacing the space file's: best "
        "(default), mean:K or median:K of its last K validations; another score than the "
        "study was made with is refused",
    )
    _storage_args(run)
    run.set_defaults(func=cmd_sweep_run)

    best = ssub.add_parser("best", help="write the best trial as a config for hdril fit")
    _storage_args(best)
    best.add_argument(
        "--out", type=path_arg, required=True, help="config file to write, e.g. conf/best.yaml"
    )
    best.add_argument("--trial", type=int, help="export this complete trial instead of the best")
    best.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    best.add_argument(
        "--params-only",
        action="store_true",
        help="write only the searched values, an overlay for -c after any model's config",
    )
    best.set_defaults(func=cmd_sweep_best)

    summary = ssub.add_parser("summary", help="best value, trial counts, parameter importances")
    _storage_args(summary)
    summary.set_defaults(func=cmd_sweep_summary)


def _print_summary(study: Any) -> None:
    from rich.console import Console

    from hdril.sweep.results import render_summary, summarize

    Console().print(render_summary(summarize(study)))


def _load(args: argparse.Namespace) -> Any:
    from hdril.sweep.storage import default_storage, normalize_url, open_storage, storage_file
    from hdril.sweep.study import load_existing

    url = normalize_url(
        args.storage if args.storage is not None else default_storage(args.run_root)
    )
    local = storage_file(url)
    if local is not None and not local.is_file():
        raise HdrilError(f"no study storage at {local} (pass --storage)")
    return load_existing(open_storage(url, heartbeat=False), args.study, url)


def cmd_sweep_run(args: argparse.Namespace) -> int:
    from hdril.sweep.space import parse_assignments
    from hdril.sweep.workers import SweepRequest, run_sweep

    request = SweepRequest(
        space=args.space,
        trials=args.trials,
        workers=args.workers,
        storage=args.storage,
        study=args.study,
        run_root=args.run_root,
        threads=args.threads,
        configs=tuple(args.config),
        overrides=parse_assignments(args.set),
        enqueue=tuple(args.enqueue),
        score=args.score,
    )
    try:
        outcome = run_sweep(request)
    except KeyboardInterrupt:
        print(
            "interrupted: the study keeps every finished trial; run the same command again to "
            "resume it",
            flush=True,
        )
        return 130
    args.study = outcome.study
    args.storage = request.storage_url
    print(
        f"study {outcome.study} in {outcome.storage}: {outcome.counted_after} of "
        f"{outcome.target} trials ({outcome.counted_after - outcome.counted_before} new)"
    )
    _print_summary(_load(args))
    return 0


def cmd_sweep_best(args: argparse.Namespace) -> int:
    from hdril.paths import check_output_path
    from hdril.sweep.results import export_best

    check_output_path(
        args.out, "--out", overwrite=True, suffixes=(".yaml", ".yml")
    )  # exists: below
    study = _load(args)
    out = export_best(
        study, args.out, number=args.trial, overwrite=args.overwrite, params_only=args.params_only
    )
    print(
        f"{out}: wrote trial {args.trial if args.trial is not None else study.best_trial.number}"
        f" of study {study.study_name}; train it with: hdril fit -c {out}"
    )
    return 0


def cmd_sweep_summary(args: argparse.Namespace) -> int:
    _print_summary(_load(args))
    return 0
