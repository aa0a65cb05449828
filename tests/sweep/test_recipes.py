"""Recipes enqueued as trials (``hdril sweep run --enqueue``): read and checked against the
space, enqueued once, measured like any trial, and written back by ``hdril sweep best``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from hdril.cli import main as hdril_main
from hdril.errors import HdrilError
from hdril.sweep import study as S
from hdril.sweep.recipes import ENQUEUED_FROM, Recipe, enqueue_recipes, holds, read_recipe
from hdril.sweep.results import export_best
from hdril.sweep.space import SearchSpace, load_space, parse_space
from hdril.sweep.storage import open_storage

PARAMS: dict[str, Any] = {
    "model.init_args.encoder_lr": {"type": "float", "low": 1.0e-4, "high": 3.0e-3, "log": True},
    "model.init_args.lr_patience": {"type": "categorical", "choices": [1, 2, 4, 8]},
    "model.init_args.decoder_input": {
        "type": "categorical",
        "choices": ["fc_output", "gru_output"],
    },
    "model.init_args.hidden_size": {"type": "int", "low": 8, "high": 64, "step": 8},
    "data.batch_size": {"type": "categorical", "choices": [16, 32, 64]},
}
GOOD: dict[str, Any] = {
    "model": {
        "init_args": {
            "encoder_lr": 9.4e-4,
            "lr_patience": 8,
            "decoder_input": "gru_output",
            "hidden_size": 32,
        }
    },
    "data": {"batch_size": 64},
}


def _space() -> SearchSpace:
    return parse_space({"base": "base.yaml", "params": PARAMS}, "recipe-space.yaml")


def _write(tmp_path: Path, data: Any, name: str = "recipe.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _objective(trial: optuna.Trial) -> float:
    for param in _space().params:
        param.suggest(trial)
    return float(trial.params["model.init_args.encoder_lr"])


def _in_memory_study() -> optuna.Study:
    return optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))


def test_a_recipe_is_read_as_dotted_keys_with_the_spaces_types(tmp_path: Path) -> None:
    # ``model.x`` and ``model.init_args.x`` are one key, as everywhere in a space
    data = {**GOOD, "model": {"init_args": {**GOOD["model"]["init_args"]}}}
    data["model"]["init_args"].pop("hidden_size")
    data["model"]["hidden_size"] = 32.0  # an integer written as a float is that integer
    recipe = read_recipe(_write(tmp_path, data), _space())
    assert recipe.params == {
        "model.init_args.encoder_lr": 9.4e-4,
        "model.init_args.lr_patience": 8,
        "model.init_args.decoder_input": "gru_output",
        "model.init_args.hidden_size": 32,
        "data.batch_size": 64,
    }
    assert type(recipe.params["model.init_args.hidden_size"]) is int
    # PyYAML reads ``1e-3`` (no dot) as a string; a space file accepts it, so a recipe does too
    data["model"]["init_args"]["encoder_lr"] = "1e-3"
    reread = read_recipe(_write(tmp_path, data), _space())
    assert reread.params["model.init_args.encoder_lr"] == 1e-3


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"trainer": {"max_time": "00:00:05:00"}}, r"trainer\.max_time not searched by"),
        ({"data": {}}, r"no value for data\.batch_size"),
        ({"data": {"batch_size": 48}}, r"data\.batch_size: 48 is not one of the space's choices"),
        ({"data": {"batch_size": "64"}}, r"'64' is not one of the space's choices"),
        ({"model": {"init_args": {"encoder_lr": 0.1}}}, r"0\.1 is outside the space's \[0\.0001"),
        ({"model": {"init_args": {"encoder_lr": "fast"}}}, "expected a number, got 'fast'"),
        ({"model": {"init_args": {"hidden_size": 12}}}, r"12 is off the space's grid \(step 8"),
        ({"model": {"init_args": {"hidden_size": 16.5}}}, "expected an integer, got 16.5"),
        ({"model": {"init_args": {"lr_patience": True}}}, "True is not one of the space's choices"),
    ],
)
def test_a_recipe_outside_the_space_is_refused_by_name(
    tmp_path: Path, change: dict[str, Any], message: str
) -> None:
    data = {"model": {"init_args": dict(GOOD["model"]["init_args"])}, "data": dict(GOOD["data"])}
    for section, values in change.items():
        if section == "model":
            data["model"]["init_args"].update(values["init_args"])
        elif values:
            data.setdefault(section, {}).update(values)
        else:
            data[section] = {}
    with pytest.raises(HdrilError, match=message):
        read_recipe(_write(tmp_path, data), _space())


def test_a_missing_or_unreadable_recipe_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(HdrilError, match=r"nothing\.yaml: no such file"):
        read_recipe(tmp_path / "nothing.yaml", _space())
    with pytest.raises(HdrilError, match="invalid YAML"):
        read_recipe(_write(tmp_path, "model: [unclosed"), _space())
    with pytest.raises(HdrilError, match="expected a mapping of config keys"):
        read_recipe(_write(tmp_path, "- 1\n- 2\n"), _space())


def test_a_recipe_is_enqueued_once_and_measured_as_the_next_trial(tmp_path: Path) -> None:
    recipe = read_recipe(_write(tmp_path, GOOD), _space())
    study = _in_memory_study()
    study.optimize(_objective, n_trials=2)
    said = enqueue_recipes(study, [recipe], trials=4)
    assert said == [f"{recipe.source}: enqueued as trial 2"]
    # waiting, it is already there: a second call (another worker's, a resume) adds nothing
    assert enqueue_recipes(study, [recipe], trials=4) == [
        f"{recipe.source}: already trial 2, not enqueued again"
    ]
    study.optimize(_objective, n_trials=2)
    enqueued = study.trials[2]
    assert enqueued.params == recipe.params and enqueued.value == pytest.approx(9.4e-4)
    assert enqueued.user_attrs[ENQUEUED_FROM] == recipe.source
    assert ENQUEUED_FROM not in study.trials[3].user_attrs and not holds(study.trials[3], recipe)
    assert "already trial 2" in enqueue_recipes(study, [recipe], trials=8)[0]


def test_a_recipe_a_sampled_trial_already_holds_is_not_run_twice() -> None:
    study = _in_memory_study()
    study.optimize(_objective, n_trials=3)
    drawn = Recipe("drawn.yaml", dict(study.trials[1].params))
    assert enqueue_recipes(study, [drawn], trials=5) == [
        "drawn.yaml: already trial 1, not enqueued again"
    ]
    assert not [t for t in study.trials if t.state == TrialState.WAITING]


def test_no_recipe_is_enqueued_past_the_trial_budget(tmp_path: Path) -> None:
    recipe = read_recipe(_write(tmp_path, GOOD), _space())
    study = _in_memory_study()
    study.optimize(_objective, n_trials=2)
    said = enqueue_recipes(study, [recipe], trials=2)
    assert "not enqueued, the study's 2 trials are all taken (raise --trials" in said[0]
    assert len(study.trials) == 2
    # two recipes, room for one: the first is enqueued, the second named as left out
    other = Recipe("other.yaml", {**recipe.params, "data.batch_size": 16})
    said = enqueue_recipes(study, [recipe, other], trials=3)
    assert "enqueued as trial 2" in said[0] and "all taken" in said[1]


def test_an_enqueued_trial_that_was_interrupted_is_enqueued_again(tmp_path: Path) -> None:
    recipe = read_recipe(_write(tmp_path, GOOD), _space())
    study = _in_memory_study()
    enqueue_recipes(study, [recipe], trials=2)
    trial = study.ask()  # the waiting trial, taken by a worker that is then killed
    study.tell(trial, state=TrialState.FAIL)
    assert not S.counts(study.trials[0])
    assert enqueue_recipes(study, [recipe], trials=2) == [f"{recipe.source}: enqueued as trial 1"]


def test_sweep_run_enqueue_trains_the_recipe_and_exports_it_back(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    """Through ``hdril sweep run --enqueue`` with real tiny fits: trial 0 trains the recipe's
    values, a resume with more trials does not repeat it, and ``hdril sweep best
    --params-only`` of that trial is a recipe equal to the one enqueued."""
    space = write_space()  # hidden_size int 8..16, encoder_lr log float
    recipe = _write(tmp_path, {"model": {"init_args": {"hidden_size": 12, "encoder_lr": 2e-3}}})
    storage = str(tmp_path / "s.db")
    args = ["sweep", "run", str(space), "--storage", storage, "--study", "e"]
    args += ["--run-root", str(tmp_path / "runs"), "--enqueue", str(recipe)]
    assert hdril_main([*args, "--trials", "1"]) == 0
    assert hdril_main([*args, "--trials", "2"]) == 0
    study = optuna.load_study(study_name="e", storage=open_storage(storage, heartbeat=False))
    first, second = study.trials
    assert first.state == second.state == TrialState.COMPLETE
    assert first.params == {"model.init_args.hidden_size": 12, "model.init_args.encoder_lr": 2e-3}
    assert first.user_attrs[ENQUEUED_FROM] == str(recipe) and ENQUEUED_FROM not in second.user_attrs
    trained = yaml.safe_load((Path(first.user_attrs[S.RUN_DIR]) / "config.yaml").read_text())
    assert trained["model"]["init_args"]["hidden_size"] == 12
    assert trained["model"]["init_args"]["encoder_lr"] == pytest.approx(2e-3)
    exported = export_best(study, tmp_path / "back.yaml", number=0, params_only=True)
    assert read_recipe(exported, load_space(space)).params == first.params


def test_sweep_run_names_a_bad_recipe_before_any_trial(
    write_space: Callable[..., Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    space = write_space()
    recipe = _write(tmp_path, {"model": {"init_args": {"hidden_size": 99, "encoder_lr": 2e-3}}})
    storage = tmp_path / "s.db"
    code = hdril_main(["sweep", "run", str(space), "--trials", "1", "--storage", str(storage),
                       "--run-root", str(tmp_path / "runs"), "--enqueue", str(recipe)])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert "model.init_args.hidden_size: 99 is outside the space's [8, 16]" in err
    assert not storage.exists()  # checked before the study was made
