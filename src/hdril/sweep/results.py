"""Results of a study: the best trial as a ready config, and a summary table.

The exported config is the base config the study was made from (its text is stored with the
study, so export works on any machine that can reach the storage) with the best trial's values
written in. The search-only settings (``trial_configs``, ``trial_args``, ``--set``) are left out
on purpose: they made trials cheap, the export is for training for real. Before anything is
written, the config is parsed with ``hdril fit``'s schema, and an existing file is never replaced
without ``--overwrite``.
"""

from __future__ import annotations

import datetime as dt
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState

from hdril.errors import HdrilError
from hdril.sweep import study as S


def best_trial(study: Study, number: int | None = None) -> FrozenTrial:
    """The best complete trial, or trial ``number`` (which must be complete)."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if number is not None:
        found = [t for t in complete if t.number == number]
        if not found:
            raise HdrilError(f"study {study.study_name!r} has no complete trial {number}")
        return found[0]
    if not complete:
        raise HdrilError(f"study {study.study_name!r} has no complete trial yet")
    return study.best_trial


def _set_key(config: dict[str, Any], key: str, value: Any) -> None:
    node = config
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise HdrilError(f"cannot write {key}: {'.'.join(parts[: i + 1])} is not a mapping")
        node = child
    node[parts[-1]] = value


def best_config(
    study: Study, trial: FrozenTrial, params_only: bool = False
) -> tuple[dict[str, Any], str]:
    """(config, header comment) of ``trial``: the study's base config with its values, or, with
    ``params_only``, the searched values alone (an overlay for ``-c`` after another config)."""
    import yaml

    space = study.user_attrs.get(S.SPACE_ATTR)
    if not space:
        raise HdrilError(f"study {study.study_name!r} was not made by hdril sweep")
    config: dict[str, Any] = {}
    if not params_only:
        text = study.user_attrs.get(S.BASE_TEXT_ATTR)
        if text is None:
            base = Path(space["base"])
            if not base.is_file():
                raise HdrilError(f"the study's base config {base} is not here and not stored")
            text = base.read_text()
        config = yaml.safe_load(text) or {}
    for key, value in trial.params.items():
        if params_only and key.startswith("model.") and not key.startswith("model.init_args."):
            key = "model.init_args." + key[len("model.") :]  # an overlay names the full key
        _set_key(config, key, value)
    direction = study.direction.name.lower()
    lines = [
        f"Best trial of study {study.study_name} ({direction} {space['metric']}):",
        f"trial {trial.number}, {space['metric']} = {trial.value:.6g}"
        + (f" (score {space['score']})." if "score" in space else "."),
        (
            "Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):"
            if params_only
            else f"Base: {space['base']}, with the searched values:"
        ),
        *[f"  {k}: {v!r}" for k, v in trial.params.items()],
        "Search-only settings (trial_configs, trial_args, --set) are not included.",
    ]
    if trial.user_attrs.get(S.RUN_DIR):
        run_dir = Path(trial.user_attrs[S.RUN_DIR])
        if run_dir.is_relative_to(Path.cwd()):  # a committed overlay names no machine's paths
            run_dir = run_dir.relative_to(Path.cwd())
        lines.append(f"Trial run: {run_dir}")
    return config, "".join(f"# {line}\n" for line in lines)


def export_best(
    study: Study,
    out: str | Path,
    number: int | None = None,
    overwrite: bool = False,
    params_only: bool = False,
) -> Path:
    """Write the best (or ``number``) trial as a config ``hdril fit -c OUT`` accepts, or with
    ``params_only`` as an overlay of its searched values, checked on top of the study's base."""
    import yaml

    from hdril.sweep.space import parse_fit_args

    out = Path(out)
    if out.exists() and not overwrite:
        raise HdrilError(f"{out} exists; pass --overwrite to replace it")
    trial = best_trial(study, number)
    config, header = best_config(study, trial, params_only)
    base = study.user_attrs[S.SPACE_ATTR]["base"]
    header += f"# Train: hdril fit -c {base + ' -c ' if params_only else ''}{out}\n"
    body = yaml.safe_dump(config, sort_keys=False, default_flow_style=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = out.with_name(f".{out.name}.{os.getpid()}.tmp.yaml")
    scratch.write_text(header + body)
    try:
        checked = ["-c", base, "-c", str(scratch)] if params_only else ["-c", str(scratch)]
        problem = parse_fit_args(checked) if not params_only or Path(base).is_file() else None
        if problem:
            raise HdrilError(f"the exported config would not be accepted by hdril fit: {problem}")
        os.replace(scratch, out)
    finally:
        scratch.unlink(missing_ok=True)
    return out


# -- summary ----------------------------------------------------------------------------------
@dataclass
class StudySummary:
    study: str
    direction: str
    metric: str
    counts: dict[str, int]
    score: str = "best"  # how a trial's validations became its value (hdril.sweep.score)
    best_number: int | None = None
    best_value: float | None = None
    best_params: dict[str, Any] = field(default_factory=dict)
    best_run_dir: str | None = None
    importances: dict[str, float] | None = None
    importance_note: str = ""
    trials_per_hour: float | None = None


def _state(trial: FrozenTrial) -> str:
    if trial.state == TrialState.COMPLETE:
        return "complete"
    if trial.state == TrialState.PRUNED:
        return "pruned"
    if trial.state == TrialState.RUNNING:
        return "running"
    if trial.state == TrialState.WAITING:
        return "waiting"
    if trial.state == TrialState.FAIL and trial.user_attrs.get(S.FAILURE):
        return "failed"
    return "not counted"  # interrupted, killed, surplus start, or an error that stopped a worker


def _trials_per_hour(trials: list[FrozenTrial]) -> float | None:
    done = [t for t in trials if t.datetime_start and t.datetime_complete and S.counts(t)]
    if len(done) < 2:
        return None
    start = min(t.datetime_start for t in done if t.datetime_start)
    end = max(t.datetime_complete for t in done if t.datetime_complete)
    hours = (end - start) / dt.timedelta(hours=1)
    return len(done) / hours if hours > 0 else None


def importances(study: Study) -> tuple[dict[str, float] | None, str]:
    """PED-ANOVA importances (in Optuna, no scikit-learn needed) over the complete trials."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 3:
        return None, f"needs 3 complete trials, has {len(complete)}"
    import warnings

    from optuna.importance import PedAnovaImportanceEvaluator

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            values = optuna.importance.get_param_importances(
                study, evaluator=PedAnovaImportanceEvaluator()
            )
    except (RuntimeError, ValueError) as exc:
        return None, str(exc)
    return dict(values), "PED-ANOVA over complete trials"


def summarize(study: Study) -> StudySummary:
    trials = study.get_trials(deepcopy=False)
    counts = dict.fromkeys(("complete", "pruned", "failed", "running", "waiting", "not counted"), 0)
    for trial in trials:
        counts[_state(trial)] += 1
    space: Mapping[str, Any] = study.user_attrs.get(S.SPACE_ATTR) or {}
    summary = StudySummary(
        study=study.study_name,
        direction=study.direction.name.lower(),
        metric=str(space.get("metric", "value")),
        score=str(space.get("score", "best")),
        counts=counts,
        trials_per_hour=_trials_per_hour(trials),
    )
    if counts["complete"]:
        best = study.best_trial
        summary.best_number = best.number
        summary.best_value = best.value
        summary.best_params = dict(best.params)
        summary.best_run_dir = best.user_attrs.get(S.RUN_DIR)
    summary.importances, summary.importance_note = importances(study)
    return summary


def render_summary(summary: StudySummary) -> Any:
    """A rich renderable: the counts, the best trial and the parameter importances."""
    from rich.console import Group
    from rich.table import Table

    head = Table(title=f"study {summary.study}", show_header=False, title_justify="left")
    head.add_column("field", style="bold")
    head.add_column("value")
    head.add_row("objective", f"{summary.direction} {summary.metric} (score {summary.score})")
    head.add_row("trials", ", ".join(f"{n} {state}" for state, n in summary.counts.items()))
    if summary.best_number is not None:
        head.add_row("best value", f"{summary.best_value:.6g} (trial {summary.best_number})")
        if summary.best_run_dir:
            head.add_row("best run", summary.best_run_dir)
    else:
        head.add_row("best value", "- (no complete trial)")
    if summary.trials_per_hour is not None:
        head.add_row("throughput", f"{summary.trials_per_hour:.1f} trials/hour")
    params = Table(title="best parameters and importances", title_justify="left")
    params.add_column("parameter")
    params.add_column("best value", justify="right")
    params.add_column("importance", justify="right")
    keys = list(summary.best_params) or list(summary.importances or {})
    for key in keys:
        value = summary.best_params.get(key)
        shown = (
            "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
        )
        importance = (summary.importances or {}).get(key)
        params.add_row(key, shown, "-" if importance is None else f"{importance:.3f}")
    if summary.importances is None:
        params.caption = f"importances: {summary.importance_note}"
    return Group(head, params)
