"""Search-space files: the committed ones are Table 1's ranges, and bad ones fail clearly."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from hdril.errors import HdrilError
from hdril.sweep.space import (
    check_config_keys,
    format_value,
    load_space,
    normalize_key,
    parse_assignments,
    parse_space,
)

ROOT = Path(__file__).resolve().parents[2]
SPACES = sorted((ROOT / "sweeps").glob("*/*.yaml"))
RECIPE_SPACES = sorted((ROOT / "sweeps").glob("*/recipe/*.yaml"))
LR = "model.init_args.encoder_lr"

# The paper's appendix, Table 1, "Parameters Searched" column, transcribed: one range per task
# (it applies to the planning, single and multi models alike). The table-lift block has no GAT
# heads row; the issue and design §5.1 search heads {1, 2} for both tasks.
TABLE_1: dict[str, dict[str, dict[str, Any]]] = {
    "table_lift": {
        "model.init_args.encoder_lr": {"type": "float", "low": 1e-5, "high": 2e-4, "log": True},
        "model.init_args.decoder_lr": {"type": "float", "low": 1e-5, "high": 2e-4, "log": True},
        "model.init_args.hidden_size": {"type": "int", "low": 100, "high": 1024},
        "model.init_args.encoder_fc_layers": {"type": "int", "low": 3, "high": 18},
        "model.init_args.decoder_fc_layers": {"type": "int", "low": 3, "high": 19},
        "model.init_args.gat_layers": {"type": "categorical", "choices": [1, 2]},
        "model.init_args.gat_heads": {"type": "categorical", "choices": [1, 2]},
    },
    "peg_in_hole": {
        "model.init_args.encoder_lr": {"type": "float", "low": 1e-5, "high": 2e-4, "log": True},
        "model.init_args.decoder_lr": {"type": "float", "low": 8e-7, "high": 2e-4, "log": True},
        "model.init_args.hidden_size": {"type": "int", "low": 100, "high": 1024},
        "model.init_args.encoder_fc_layers": {"type": "int", "low": 3, "high": 20},
        "model.init_args.decoder_fc_layers": {"type": "int", "low": 3, "high": 21},
        "model.init_args.gat_layers": {"type": "categorical", "choices": [1, 2]},
        "model.init_args.gat_heads": {"type": "categorical", "choices": [1, 2]},
    },
}
MODELS = {
    "planner": ("hdril.models.planner.Planner", "val/loss"),
    "single": ("hdril.models.variants.ResInt", "val/err_cm/all"),
    "multi": ("hdril.models.variants.ResIntMulti", "val/err_cm/all"),
}


def test_a_planning_single_and_multi_space_per_task() -> None:
    assert {(p.parent.name, p.stem) for p in SPACES} == {
        (task, model) for task in TABLE_1 for model in MODELS
    }


@pytest.mark.parametrize("path", SPACES, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_space_file_has_table_1_ranges(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # space paths are relative to where hdril runs
    space = load_space(path.relative_to(ROOT))
    assert {p.key: p.as_dict() for p in space.params} == TABLE_1[path.parent.name]
    model_class, metric = MODELS[path.stem]
    base = yaml.safe_load((ROOT / space.base).read_text())
    assert space.base == f"conf/{path.parent.name}/{Path(space.base).name}"
    assert base["model"]["class_path"] == model_class
    assert space.metric == metric and space.direction == "minimize"
    assert space.default_study_name() == f"{path.parent.name}-{path.stem}"
    # Every searched key is a real argument of the model, at both ends of its range.
    check_config_keys(space)


@pytest.mark.parametrize("path", RECIPE_SPACES, ids=lambda p: f"{p.parents[1].name}/{p.stem}")
def test_recipe_space_searches_arguments_fit_accepts(
    path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)
    space = load_space(path.relative_to(ROOT))
    task = path.parents[1].name
    assert space.base == f"conf/{task}/{Path(space.base).name}"
    assert space.study is not None and space.study.startswith(f"{task}-recipe-")
    check_config_keys(space)


def _recipe_params(name: str) -> dict[str, dict[str, Any]]:
    """Table lift's recipe space NAME (run from the repository root), by parameter key."""
    space = load_space(f"sweeps/table_lift/recipe/{name}.yaml")
    return {p.key: p.as_dict() for p in space.params}


FC_DEPTHS = {f"model.init_args.{k}_fc_layers" for k in ("encoder", "decoder")}


@pytest.mark.parametrize(
    ("name", "dropped", "added"),
    [
        # ODE has no recurrent input to choose, and a solver step of its own
        ("ode", {"model.init_args.decoder_input"}, FC_DEPTHS | {"model.init_args.ode_step_size"}),
        ("single_depth", set(), FC_DEPTHS),
    ],
)
def test_a_variant_space_is_the_single_one_with_its_own_parts(
    monkeypatch: pytest.MonkeyPatch, name: str, dropped: set[str], added: set[str]
) -> None:
    monkeypatch.chdir(ROOT)
    single, space = _recipe_params("single"), _recipe_params(name)
    assert single.keys() - space.keys() == dropped
    assert space.keys() - single.keys() == added
    assert all(space[k] == single[k] for k in single.keys() & space.keys())


def test_the_variant_spaces_reach_table_1s_depths_and_the_multi_familys(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(ROOT)
    ode, depth = _recipe_params("ode"), _recipe_params("single_depth")
    # the read-out depths: Table 1's single (19), the Multi family's (5) and the shortest tried
    assert ode["model.init_args.decoder_fc_layers"]["choices"] == [2, 5, 19]
    assert {3, 18} <= set(depth["model.init_args.encoder_fc_layers"]["choices"])
    assert {5, 19} <= set(depth["model.init_args.decoder_fc_layers"]["choices"])


def _space(**fields: Any) -> dict[str, Any]:
    return {
        "base": "conf/table_lift/gru_gru.yaml",
        "params": {LR: {"type": "float", "low": 1e-5, "high": 2e-4, "log": True}},
        **fields,
    }


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"paramz": {}}, "unknown field(s) paramz"),
        ({"params": {}}, "'params' must map"),
        ({"params": {LR: {"type": "float", "low": 2e-4, "high": 1e-5}}}, "must be below"),
        ({"params": {LR: {"type": "float", "low": 0.0, "high": 1.0, "log": True}}}, "low > 0"),
        ({"params": {LR: {"type": "floaty", "low": 0, "high": 1}}}, "'type' must be"),
        ({"params": {LR: {"type": "float", "low": 1e-5}}}, "'high' is missing"),
        ({"params": {LR: {"type": "int", "low": 1.5, "high": 3}}}, "expected an integer"),
        ({"params": {LR: {"type": "categorical", "choices": []}}}, "non-empty list"),
        ({"params": {LR: {"type": "categorical", "choices": [1, 1]}}}, "duplicates"),
        ({"params": {LR: {"type": "float", "low": 0, "high": 1, "lo": 2}}}, "unknown field(s) lo"),
        (
            {
                "params": {
                    "model.encoder_lr": {"type": "float", "low": 0, "high": 1},
                    LR: {"type": "float", "low": 0, "high": 1},
                }
            },
            "given twice",
        ),
        ({"params": {"run_root": {"type": "categorical", "choices": ["a"]}}}, "set by the sweep"),
        ({"trial_args": {LR: 1e-4}}, "both searched and fixed"),
        ({"direction": "down"}, "'direction' must be"),
        ({"sampler": {"name": "grid"}}, "sampler.name"),
        ({"pruner": "sometimes"}, "pruner.name"),
        ({"study": "a b/c"}, "study name"),
    ],
)
def test_bad_space_is_a_clear_error(fields: dict[str, Any], message: str) -> None:
    with pytest.raises(HdrilError, match=r"space\.yaml") as info:
        parse_space(_space(**fields), "space.yaml")
    assert message in str(info.value)


def test_missing_base_config(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(_space(base=str(tmp_path / "nope.yaml"))))
    with pytest.raises(HdrilError, match=r"nope\.yaml not found"):
        load_space(path)


def test_unknown_config_key_names_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    params = {
        LR: {"type": "float", "low": 1e-5, "high": 2e-4},
        "model.init_args.hiden_size": {"type": "int", "low": 8, "high": 16},
    }
    space = parse_space(_space(params=params), "typo.yaml")
    with pytest.raises(HdrilError, match=r"params\.model\.init_args\.hiden_size") as info:
        check_config_keys(space)
    assert "hiden_size" in str(info.value) and "not accepted" in str(info.value)
    wrong_type = {"data.batch_size": {"type": "float", "low": 0.5, "high": 8.5}}
    with pytest.raises(HdrilError, match=r"params\.data\.batch_size"):
        check_config_keys(parse_space(_space(params=wrong_type), "type.yaml"))
    with pytest.raises(HdrilError, match=r"fixed key trainer\.max_epoch="):
        check_config_keys(
            replace(space, params=space.params[:1]), extra_args={"trainer.max_epoch": 3}
        )


def test_values_round_trip_through_the_command_line() -> None:
    assert format_value(1e-05) == "1.0e-05"
    assert format_value(2.5e-4) == "0.00025"
    assert format_value(True) == "true" and format_value(None) == "null"
    assert yaml.safe_load(format_value(8e-7)) == 8e-7
    assert normalize_key("model.hidden_size") == "model.init_args.hidden_size"
    assert normalize_key("data.batch_size") == "data.batch_size"
    assert parse_assignments(["trainer.max_epochs=3", "model.gat_skip=true"]) == {
        "trainer.max_epochs": 3,
        "model.init_args.gat_skip": True,
    }
    with pytest.raises(HdrilError, match="KEY=VALUE"):
        parse_assignments(["trainer.max_epochs"])


@pytest.mark.parametrize(
    ("metric", "ok"),
    [
        ("val/err_cm/all", True),
        ("val/loss", True),
        ("val/accuracy", True),
        ("val/err_cm_phase/phase_1", True),
        ("val/err_cm_al", False),
        ("val/eror_cm/all", False),
        ("valid/loss", False),
    ],
)
def test_a_metric_hdril_models_never_log_is_refused_up_front(
    tmp_path: Path, metric: str, ok: bool
) -> None:
    base = Path(__file__).resolve().parents[2] / "conf/table_lift/gru_gru.yaml"
    path = tmp_path / "space.yaml"
    path.write_text(yaml.safe_dump(_space(metric=metric, base=str(base))))
    if ok:
        assert load_space(path).metric == metric
    else:
        with pytest.raises(HdrilError, match="is not one hdril's models log"):
            load_space(path)
