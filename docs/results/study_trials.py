"""Every trial of a run's recipe studies, beside the closed-form baselines' validation error.

    python docs/results/study_trials.py RUN_DIR [--baselines NAME ...] [--baseline-run DIR]
        [--storage URL] [--rescore SPEC ...]

A study's best value means little alone: a recipe that reaches 1.8 cm in a 5-minute trial has
learned something only if the average trajectory, the nearest demo and ridge regression do
worse on the same validation split. RUN_DIR is an ``hdril reproduce`` output folder: its
studies are read from ``RUN_DIR/tuning/optuna.db``, and each baseline's ``val/err_cm/all`` from
its fit's ``metrics.csv`` (``RUN_DIR/runs/<task>/<baseline>/seed0``, or ``--baseline-run``'s
where the run reused another run's baseline evaluations), so the trials and the baselines are
measured on the split the printed seeds name. The seeds that make a trial
reproducible (its sampler stream, its training seed, the data split) are printed with it, read
from the trial's own ``config.yaml``. ``--storage`` reads the studies from another storage (a
study run by ``hdril sweep run`` outside ``hdril reproduce``, or on PostgreSQL).

``--rescore best median:3 ...`` adds, per score (``hdril.sweep.score``), the value each trial
would have had under it and which trial that score chooses. It is computed from the values the
trial reported at each validation (its intermediate values, one per epoch), so it can be asked
of a finished study without training anything again.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import optuna
import yaml

from hdril.errors import HdrilError
from hdril.run_dirs import optimiser_steps
from hdril.sweep.recipes import ENQUEUED_FROM
from hdril.sweep.score import TrialScore, parse_score
from hdril.sweep.storage import normalize_url, open_storage, storage_file
from hdril.sweep.study import RUN_DIR, SEARCH_ATTR, SPACE_ATTR, trial_seed

METRIC = "val/err_cm/all"


def _baseline_errors(run: Path, names: list[str]) -> list[tuple[str, float, dict]]:
    """(name, last validation error, data section of its config) of each baseline's fit."""
    found = []
    for name in names:
        fits = sorted(run.glob(f"runs/*/{name}/seed*"))
        if not fits:
            sys.exit(f"{run}: no fit of baseline {name!r} under runs/<task>/{name}/")
        rows = [r for r in csv.DictReader((fits[0] / "metrics.csv").open()) if r.get(METRIC)]
        if not rows:
            sys.exit(f"{fits[0]}/metrics.csv: no {METRIC}")
        data = yaml.safe_load((fits[0] / "config.yaml").read_text())["data"]
        found.append((name, float(rows[-1][METRIC]), data))
    return found


def _trial_seeds(trial: optuna.trial.FrozenTrial) -> str:
    """``seed_everything / data.split_seed`` of the config the trial's fit ran with."""
    config = Path(trial.user_attrs.get("config", ""))
    if not config.is_file():
        return "—"
    loaded = yaml.safe_load(config.read_text())
    data = loaded.get("data", {})
    return f"{loaded.get('seed_everything')} / {data.get('split_seed')}"


def _steps(trial: optuna.trial.FrozenTrial) -> str:
    """The optimiser steps the trial's fit ran in its budget (its run's ``fit.json``)."""
    run = trial.user_attrs.get(RUN_DIR)
    steps = optimiser_steps(Path(run)) if run else None
    return "—" if steps is None else str(steps)


def _history(trial: optuna.trial.FrozenTrial) -> list[float]:
    """The trial's validation values, oldest first."""
    return [trial.intermediate_values[step] for step in sorted(trial.intermediate_values)]


def _rescored(
    trials: list[optuna.trial.FrozenTrial], score: TrialScore, maximize: bool
) -> tuple[dict[int, float], int | None]:
    """Each complete trial's value under ``score``, and the trial it chooses."""
    values = {
        t.number: score.of(_history(t), maximize)
        for t in trials
        if t.state == optuna.trial.TrialState.COMPLETE and t.intermediate_values
    }
    if not values:
        return values, None
    pick = max if maximize else min
    return values, pick(values, key=lambda n: values[n])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--baselines", nargs="+", default=["average", "nearest", "ridge"])
    parser.add_argument("--baseline-run", type=Path, help="the run that fitted the baselines")
    parser.add_argument(
        "--storage", help="the studies' storage (default: sqlite:///RUN_DIR/tuning/optuna.db)"
    )
    parser.add_argument(
        "--rescore",
        nargs="+",
        default=[],
        metavar="SPEC",
        help="also each trial's value by these scores: best, mean:K, median:K",
    )
    args = parser.parse_args(argv)
    try:
        scores = [parse_score(spec, f"--rescore {spec}") for spec in args.rescore]
    except HdrilError as exc:
        sys.exit(str(exc))
    if args.storage is None:
        database = args.run / "tuning" / "optuna.db"
        if not database.is_file():
            sys.exit(f"{database}: no such study storage")
        storage = f"sqlite:///{database}"
    else:
        try:
            url = normalize_url(args.storage)
        except HdrilError as exc:
            sys.exit(str(exc))
        local = storage_file(url)
        if local is not None and not local.is_file():
            sys.exit(f"--storage {args.storage}: no such study storage")
        storage = open_storage(url, heartbeat=False)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    baselines = _baseline_errors(args.baseline_run or args.run, args.baselines)
    print(f"# Every trial of the recipe studies of `{args.storage or args.run}`\n")
    rescored = (
        " *by SPEC*: the trial's value had its study been scored by SPEC (`hdril.sweep.score`: "
        "`mean:K` / `median:K` of its last K validations), from the values it reported at each "
        "validation; *chooses* marks the trial each score would pick."
        if scores
        else ""
    )
    print(
        f"Value: the trial's best `{METRIC}` (cm; the planner's study: best `val/loss`) unless its "
        "study says another score, on the "
        "validation split of the run's data. Seeds: the sampler seed of trial *k* is "
        "`SeedSequence([sampler seed, k])` (`hdril.sweep.study.trial_seed`), the same in every "
        "study of that sampler seed (an *enqueued* trial's values come from the recipe file "
        "named, `hdril sweep run --enqueue`); *training / split seed* are the trial's "
        "`seed_everything` and `data.split_seed`; *steps*: the optimiser steps its fit ran in "
        "the trial's time (its `fit.json`)." + rescored + "\n"
    )
    print("Closed-form baselines on the same validation split (fitted once, no seed):\n")
    print("| baseline | `val/err_cm/all` | data.split_seed / val_fraction |\n|---|---|---|")
    for name, error, data in baselines:
        print(f"| {name} | {error:.3f} | {data.get('split_seed')} / {data.get('val_fraction')} |")
    print()
    for summary in sorted(optuna.get_all_study_summaries(storage), key=lambda s: s.study_name):
        study = optuna.load_study(study_name=summary.study_name, storage=storage)
        sampler_seed = study.user_attrs.get(SEARCH_ATTR, {}).get("sampler", {}).get("seed")
        trials = study.trials
        keys = list(trials[0].params)
        best = study.best_trial.number
        maximize = study.direction == optuna.study.StudyDirection.MAXIMIZE
        by_score = [_rescored(trials, score, maximize) for score in scores]
        own = (study.user_attrs.get(SPACE_ATTR) or {}).get("score", "best")
        print(f"## {summary.study_name} (sampler seed {sampler_seed}, score {own})\n")
        head = ["trial", "trial sampler seed", "training / split seed", "steps", "value"]
        head += [f"by {score.spelling()}" for score in scores]
        head += [k.split(".")[-1] for k in keys]
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for t in trials:
            cells = [f"{t.params[k]:.2g}" if isinstance(t.params[k], float) else str(t.params[k])
                     for k in keys]  # fmt: skip
            stream = "—" if sampler_seed is None else str(trial_seed(sampler_seed, t.number))
            if ENQUEUED_FROM in t.user_attrs:  # its values were fixed, not sampled
                stream = f"enqueued: `{t.user_attrs[ENQUEUED_FROM]}`"
            value = "—" if t.value is None else f"{t.value:.4g}"
            name = f"{t.number} **(best)**" if t.number == best else str(t.number)
            extra = []
            for values, chosen in by_score:
                text = f"{values[t.number]:.4g}" if t.number in values else "—"
                extra.append(f"{text} (chooses)" if t.number == chosen else text)
            row = [name, stream, _trial_seeds(t), _steps(t), value, *extra, *cells]
            print("| " + " | ".join(row) + " |")
        print()


if __name__ == "__main__":
    main()
