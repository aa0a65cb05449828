"""Creating and resuming a study; its sampler and pruner; which trials use up the budget.

The trial budget (``--trials N``) is the number of trials the study should hold, shared by all
workers on all machines, so re-running the same command resumes it. A trial *counts* when it is
waiting, running, complete, pruned, or failed because of its hyperparameters (diverged, out of
memory: the ``failure`` user attr). It does not count when it failed for another reason (a
worker interrupted or killed; a bug) or was a surplus start (see ``SURPLUS``): then its place is
run again by a new trial.

Seeding: each trial's sampler is seeded from (space seed, trial number), not per worker or per
process, so trial *n* is sampled from the same seed whichever worker or machine runs it and a
resumed study never repeats a seed; there is no global random state.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState

from hdril.errors import HdrilError
from hdril.sweep.space import SearchSpace, check_study_name
from hdril.sweep.storage import describe

# User attrs hdril puts on trials (the dashboard shows them).
FAILURE = "failure"  # why a trial failed because of its hyperparameters
SURPLUS = "surplus"  # started past the budget by a worker that raced another one
RUN_DIR = "run_dir"
VARIANT = "variant"
TASK = "task"
CONFIG = "config"
FIT_ARGS = "fit_args"
WORKER = "worker"
SCORE = "score"  # how the value was reduced from the validations, where not the best one
SCORE_READ = "score_validations"  # how many validations that score read
# Study user attrs.
SPACE_ATTR = "hdril_space"
SEARCH_ATTR = "hdril_search"
SOURCE_ATTR = "hdril_space_file"
BASE_TEXT_ATTR = "hdril_base_config"

_LIVE = (TrialState.RUNNING, TrialState.WAITING)


def counts(trial: FrozenTrial) -> bool:
    """Whether ``trial`` uses up one of the study's ``--trials`` (see module docstring)."""
    if trial.state in (TrialState.COMPLETE, TrialState.PRUNED, *_LIVE):
        return not trial.user_attrs.get(SURPLUS, False)
    return trial.state == TrialState.FAIL and bool(trial.user_attrs.get(FAILURE))


def counted(study: Study) -> int:
    """Counted trials that have started: a worker runs another trial while this is below
    ``--trials`` (a waiting trial is run by the next ``ask``, it does not stop the loop)."""
    return sum(
        counts(t) and t.state != TrialState.WAITING for t in study.get_trials(deepcopy=False)
    )


def running(study: Study) -> int:
    return len(study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)))


def has_heartbeat(study: Study) -> bool:
    """Database storages have Optuna's heartbeat; journal files do not."""
    try:
        from optuna.storages._heartbeat import is_heartbeat_enabled
    except ImportError:  # moved in a later Optuna: then treat the storage as one without
        return False
    return is_heartbeat_enabled(study._storage)


def fail_stale(study: Study) -> None:
    """Mark FAIL the RUNNING trials whose worker stopped sending heartbeats (killed, lost)."""
    if has_heartbeat(study):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)


def counted_before(study: Study, number: int) -> int:
    """Counted trials numbered below ``number``: trial numbers are dense and assigned by the
    storage in creation order, so this decides exactly which racing start is past the budget."""
    return sum(counts(t) for t in study.get_trials(deepcopy=False) if t.number < number)


# -- sampler ----------------------------------------------------------------------------------
def trial_seed(seed: int, number: int) -> int:
    """The sampler seed of trial ``number``: independent streams, reproducible per trial."""
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


class TrialSeededSampler(BaseSampler):
    """Delegates to a fresh inner sampler per trial, seeded by :func:`trial_seed`.

    Optuna's samplers keep one random stream per sampler object, i.e. per worker process: two
    workers with the same seed would propose the same first trials, and a resumed process would
    replay the seeds of the first run. The history-based samplers used here (TPE, random) hold
    no other state between trials, so a new one per trial loses nothing.
    """

    def __init__(self, factory: Callable[[int], BaseSampler], seed: int) -> None:
        self._factory = factory
        self._seed = seed
        self._inner = factory(seed)

    def __str__(self) -> str:
        return f"TrialSeeded({self._inner})"

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        self._inner = self._factory(trial_seed(self._seed, trial.number))
        self._inner.before_trial(study, trial)

    def infer_relative_search_space(
        self, study: Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        return self._inner.infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        return self._inner.sample_relative(study, trial, search_space)

    def sample_independent(
        self,
        study: Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        return self._inner.sample_independent(study, trial, param_name, param_distribution)

    def after_trial(
        self,
        study: Study,
        trial: FrozenTrial,
        state: TrialState,
        values: Any,
    ) -> None:
        self._inner.after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        """Seeds come from trial numbers; Optuna's own reseeding (threads) is not needed."""


def make_sampler(spec: Mapping[str, Any], source: str = "sampler") -> BaseSampler:
    options = {k: v for k, v in spec.items() if k != "name"}
    seed = options.pop("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise HdrilError(f"{source}: sampler.seed must be an integer, got {seed!r}")
    name = spec.get("name", "tpe")
    classes = {"tpe": optuna.samplers.TPESampler, "random": optuna.samplers.RandomSampler}
    cls = classes[name]

    def factory(trial_seed_: int) -> BaseSampler:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return cls(seed=trial_seed_, **options)

    try:
        factory(seed)
    except TypeError as exc:
        raise HdrilError(f"{source}: sampler {name}: {exc}") from None
    return TrialSeededSampler(factory, seed)


def make_pruner(spec: Mapping[str, Any], source: str = "pruner") -> optuna.pruners.BasePruner:
    options = {k: v for k, v in spec.items() if k != "name"}
    name = spec.get("name", "median")
    classes: dict[str, type[optuna.pruners.BasePruner]] = {
        "median": optuna.pruners.MedianPruner,
        "percentile": optuna.pruners.PercentilePruner,
        "successive_halving": optuna.pruners.SuccessiveHalvingPruner,
        "hyperband": optuna.pruners.HyperbandPruner,
        "threshold": optuna.pruners.ThresholdPruner,
        "nop": optuna.pruners.NopPruner,
    }
    try:
        return classes[name](**options)
    except (TypeError, ValueError) as exc:
        raise HdrilError(f"{source}: pruner {name}: {exc}") from None


# -- studies ----------------------------------------------------------------------------------
def study_names(storage: Any) -> list[str]:
    return sorted(s.study_name for s in optuna.get_all_study_summaries(storage, False))


def open_study(
    storage: Any,
    name: str,
    space: SearchSpace,
    base_text: str | None = None,
) -> Study:
    """Create the study for ``space``, or load it to resume; refuse a changed space.

    Safe to call from several processes or machines at once (Optuna's ``load_if_exists``).
    """
    check_study_name(name)
    sampler = make_sampler(space.sampler, f"{space.source}: sampler")
    pruner = make_pruner(space.pruner, f"{space.source}: pruner")
    study = optuna.create_study(
        storage=storage,
        study_name=name,
        direction=space.direction,
        sampler=sampler,
        pruner=pruner,
        load_if_exists=True,
    )
    wanted = space.definition()
    stored = study.user_attrs.get(SPACE_ATTR)
    if stored is None:
        study.set_user_attr(SPACE_ATTR, wanted)
        study.set_user_attr(SEARCH_ATTR, space.search_settings())
        study.set_user_attr(SOURCE_ATTR, space.source)
        if base_text is not None:
            study.set_user_attr(BASE_TEXT_ATTR, base_text)
    elif stored != wanted:
        changed = sorted(k for k in {*wanted, *stored} if stored.get(k) != wanted.get(k))
        if changed == ["score"]:
            raise HdrilError(
                f"study {name!r} scores its trials by {stored.get('score', 'best')}, not "
                f"{wanted.get('score', 'best')}: its values would mix two measures; resume it "
                "with its own score, or pass another --study"
            )
        raise HdrilError(
            f"study {name!r} was made from a different space ({', '.join(changed)} differ "
            f"from {space.source}); resume it with the space it was made from, or pass another "
            "--study"
        )
    if study.direction.name.lower() != space.direction:
        raise HdrilError(f"study {name!r} is a {study.direction.name.lower()} study")
    return study


def load_existing(storage: Any, name: str | None, url: str) -> Study:
    """An existing study by name, or the only one in ``storage`` when no name is given."""
    names = study_names(storage)
    if name is None:
        if len(names) == 1:
            name = names[0]
        else:
            listed = ", ".join(names) if names else "none"
            raise HdrilError(f"--study is needed: {describe(url)} holds studies: {listed}")
    if name not in names:
        listed = ", ".join(names) if names else "no studies"
        raise HdrilError(f"no study {name!r} in {describe(url)} (it holds {listed})")
    return optuna.load_study(study_name=name, storage=storage)
