"""Recipes a study tries as trials before it samples: a known point of the space enqueued.

A study of a few seeded trials is close to a random search; a recipe already known to be good
(the one a related task's study chose, the paper's) may be missing from its candidates, and the
study can then end on a recipe worse, by its own metric, than the one it would otherwise borrow.
Enqueued as a trial, that recipe is measured under the same conditions as every candidate, so
the study's best is at least as good as it on the study's metric. A recipe is the file
``hdril sweep best --params-only`` writes: a value for every searched key, nothing else.

Enqueueing is idempotent: a recipe whose values a counted or waiting trial already holds is not
enqueued again (the study has measured it; e.g. the related task's study chose a trial this one
also drew), and one enqueued trial interrupted before it ended is enqueued again on resume.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from optuna.study import Study
from optuna.trial import FrozenTrial

from hdril.errors import HdrilError
from hdril.sweep import study as S
from hdril.sweep.space import Param, SearchSpace, normalize_key, parse_number
from hdril.yaml_file import read_yaml

ENQUEUED_FROM = "enqueued_from"  # user attr of an enqueued trial: the recipe file it came from


@dataclass(frozen=True)
class Recipe:
    """One point of a study's space, read from a file."""

    source: str
    params: Mapping[str, Any]  # searched key -> value, every key of the space


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{dotted}."))
        else:
            out[normalize_key(dotted)] = value
    return out


def _checked_value(param: Param, value: Any, where: str) -> Any:
    """``value`` as the trial would hold it, or an error naming why the space cannot."""
    if param.kind == "categorical":
        for choice in param.choices:
            if type(choice) is type(value) and choice == value:
                return choice
        listed = ", ".join(repr(c) for c in param.choices)
        raise HdrilError(f"{where}: {value!r} is not one of the space's choices ({listed})")
    number = parse_number(value, where, integer=param.kind == "int")
    assert param.low is not None and param.high is not None
    if not param.low <= number <= param.high:
        raise HdrilError(f"{where}: {number!r} is outside the space's [{param.low}, {param.high}]")
    if param.step is not None:
        steps = (number - param.low) / param.step
        if not math.isclose(steps, round(steps), abs_tol=1e-9):
            raise HdrilError(f"{where}: {number!r} is off the space's grid (step {param.step})")
    return number


def read_recipe(path: str | Path, space: SearchSpace) -> Recipe:
    """Read and check a recipe file against ``space``: every searched key, each in range."""
    path = Path(path)
    where = f"recipe {path}"
    data = read_yaml(path, where)
    if not isinstance(data, Mapping):
        raise HdrilError(
            f"{where}: expected a mapping of config keys (hdril sweep best --params-only "
            "writes one)"
        )
    values = _flatten(data)
    searched = {p.key: p for p in space.params}
    unknown = sorted(set(values) - set(searched))
    if unknown:
        raise HdrilError(
            f"{where}: {', '.join(unknown)} not searched by {space.source}; a recipe holds only "
            "the searched keys (hdril sweep best --params-only)"
        )
    missing = sorted(set(searched) - set(values))
    if missing:
        raise HdrilError(f"{where}: no value for {', '.join(missing)} (searched by {space.source})")
    params = {key: _checked_value(p, values[key], f"{where}: {key}") for key, p in searched.items()}
    return Recipe(str(path), params)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0)
    return type(a) is type(b) and a == b


def holds(trial: FrozenTrial, recipe: Recipe) -> bool:
    """Whether ``trial`` has (or, waiting, will have) exactly the recipe's values."""
    values = trial.params if trial.params else trial.system_attrs.get("fixed_params", {})
    if set(values) != set(recipe.params):
        return False
    return all(_same(values[key], value) for key, value in recipe.params.items())


def enqueue_recipes(study: Study, recipes: Sequence[Recipe], trials: int) -> list[str]:
    """Enqueue each recipe no counted or waiting trial holds, while the budget has room;
    returns what was done with each, to be shown. Call before the workers start."""
    said: list[str] = []
    for recipe in recipes:
        present = study.get_trials(deepcopy=False)
        holder = next((t for t in present if S.counts(t) and holds(t, recipe)), None)
        if holder is not None:
            said.append(f"{recipe.source}: already trial {holder.number}, not enqueued again")
            continue
        if sum(S.counts(t) for t in present) >= trials:  # started or waiting
            said.append(
                f"{recipe.source}: not enqueued, the study's {trials} trials are all taken "
                "(raise --trials to try it)"
            )
            continue
        study.enqueue_trial(dict(recipe.params), user_attrs={ENQUEUED_FROM: recipe.source})
        said.append(f"{recipe.source}: enqueued as trial {len(present)}")
    return said
