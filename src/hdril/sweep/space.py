"""Search-space files: which config keys a sweep samples, in which ranges, on top of which config.

A space is a YAML file::

    base: conf/table_lift/resint_multi.yaml   # the config every trial modifies
    metric: val/err_cm/all                     # logged by the model each validation epoch
    direction: minimize
    score: best                                # or mean:K / median:K of the last K
                                               # validations (hdril.sweep.score)
    study: table_lift-multi                    # default study name (--study overrides)
    sampler: {name: tpe, seed: 0}              # tpe | random, other keys go to the sampler
    pruner: {name: median, n_warmup_steps: 3}  # median | percentile | successive_halving |
                                               # hyperband | threshold | nop
    trial_configs: []                          # more -c files, only while searching
    trial_args: {trainer.max_epochs: 15}       # fixed overrides, only while searching
    params:
      model.init_args.encoder_lr: {type: float, low: 1.0e-5, high: 2.0e-4, log: true}
      model.init_args.hidden_size: {type: int, low: 100, high: 1024}
      model.init_args.gat_layers: {type: categorical, choices: [1, 2]}

Any key ``hdril fit`` accepts can be searched (``data.batch_size``, ``trainer.gradient_clip_val``,
...); :func:`check_config_keys` parses the base config with every key at both ends of its range
through the same LightningCLI schema as ``hdril fit``, so a typo or a value of the wrong type is
reported before the first trial instead of failing every trial. Relative paths (``base``,
``trial_configs``) are relative to the directory hdril runs from, as the data paths inside the
configs are.

``trial_configs``/``trial_args`` are kept apart from ``base`` on purpose: they make a trial cheap
(fewer epochs, no progress bar) and are left out of the exported best config, which is meant to
be trained for real.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from hdril.errors import HdrilError
from hdril.sweep.score import TrialScore, parse_score

Kind = Literal["float", "int", "categorical"]
Direction = Literal["minimize", "maximize"]

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "percentile", "successive_halving", "hyperband", "threshold", "nop")
# Keys the sweep itself sets for every trial (its run directory); a space must not set them.
RESERVED_KEYS = ("run_root", "run_name", "trainer.default_root_dir", "ckpt_path")
_FIELDS = (
    "description",
    "base",
    "study",
    "metric",
    "direction",
    "score",
    "sampler",
    "pruner",
    "trial_configs",
    "trial_args",
    "params",
)
_PARAM_FIELDS = {
    "float": ("type", "low", "high", "log", "step"),
    "int": ("type", "low", "high", "log", "step"),
    "categorical": ("type", "choices"),
}
_STUDY_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Param:
    """One searched config key and its distribution."""

    key: str
    kind: Kind
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: Any) -> Any:
        """Sample this key's value for an Optuna trial; the param name is the config key."""
        if self.kind == "categorical":
            return trial.suggest_categorical(self.key, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(
                self.key, int(self.low), int(self.high), step=int(self.step or 1), log=self.log
            )
        return trial.suggest_float(
            self.key, float(self.low), float(self.high), step=self.step, log=self.log
        )

    def probe_values(self) -> list[Any]:
        """Values that exercise the config schema: both ends of the range, or every choice."""
        if self.kind == "categorical":
            return list(self.choices)
        return [self.low, self.high]

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form, stored with the study so a resume can tell a changed space."""
        if self.kind == "categorical":
            return {"type": self.kind, "choices": list(self.choices)}
        out: dict[str, Any] = {"type": self.kind, "low": self.low, "high": self.high}
        if self.log:
            out["log"] = True
        if self.step is not None:
            out["step"] = self.step
        return out


@dataclass(frozen=True)
class SearchSpace:
    """A parsed space file; see the module docstring for the fields."""

    source: str
    base: str
    params: tuple[Param, ...]
    metric: str = "val/err_cm/all"
    direction: Direction = "minimize"
    score: TrialScore = field(default_factory=TrialScore)
    study: str | None = None
    description: str = ""
    sampler: Mapping[str, Any] = field(default_factory=lambda: {"name": "tpe", "seed": 0})
    pruner: Mapping[str, Any] = field(default_factory=lambda: {"name": "median"})
    trial_configs: tuple[str, ...] = ()
    trial_args: Mapping[str, Any] = field(default_factory=dict)

    @property
    def base_path(self) -> Path:
        return Path(self.base)

    def default_study_name(self) -> str:
        """``study:`` from the file, else ``<folder>-<file stem>`` (``table_lift-multi``)."""
        if self.study:
            return self.study
        path = Path(self.source)
        return f"{path.parent.name}-{path.stem}" if path.parent.name else path.stem

    def definition(self) -> dict[str, Any]:
        """What makes two runs the same study: compared on resume, stored as a study attr.

        The score is left out when it is the default, so studies made before it existed still
        resume; any other score makes a different study (its trials' values mean another
        thing)."""
        out: dict[str, Any] = {
            "base": self.base,
            "metric": self.metric,
            "direction": self.direction,
            "params": {p.key: p.as_dict() for p in self.params},
        }
        if not self.score.is_default:
            out["score"] = self.score.spelling()
        return out

    def search_settings(self) -> dict[str, Any]:
        """Search-only settings (stored with the study; not part of the exported config)."""
        return {
            "trial_configs": list(self.trial_configs),
            "trial_args": dict(self.trial_args),
            "sampler": dict(self.sampler),
            "pruner": dict(self.pruner),
        }


def check_study_name(name: str) -> str:
    """Study names become directory names under the run root: keep them plain."""
    if not _STUDY_NAME.match(name):
        raise HdrilError(
            f"study name {name!r}: use letters, digits, '.', '_' and '-' (it names the "
            "directory of the study's runs)"
        )
    return name


def normalize_key(key: str) -> str:
    """``model.hidden_size`` -> ``model.init_args.hidden_size`` (jsonargparse accepts both).

    One spelling per key, so the export writes it at the right place in the YAML and two
    spellings of one key cannot both be searched.
    """
    parts = key.split(".")
    if len(parts) >= 2 and parts[0] == "model" and parts[1] not in ("class_path", "init_args"):
        return ".".join(["model", "init_args", *parts[1:]])
    return key


def parse_number(value: Any, where: str, integer: bool) -> float | int:
    """A number of a space or recipe file, or an error naming ``where``."""
    if isinstance(value, bool) or value is None:
        raise HdrilError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, str):
        # PyYAML reads ``1e-5`` (no dot) as a string; accept it rather than surprise anyone.
        try:
            value = float(value)
        except ValueError:
            raise HdrilError(f"{where}: expected a number, got {value!r}") from None
    if integer:
        if float(value) != int(value):
            raise HdrilError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if not math.isfinite(float(value)):
        raise HdrilError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse_param(key: str, spec: Any, source: str) -> Param:
    where = f"{source}: params.{key}"
    if not isinstance(spec, Mapping):
        raise HdrilError(f"{where}: expected a mapping with 'type' and its range")
    kind = spec.get("type")
    if kind not in _PARAM_FIELDS:
        raise HdrilError(f"{where}: 'type' must be float, int or categorical, got {kind!r}")
    unknown = sorted(set(spec) - set(_PARAM_FIELDS[kind]))
    if unknown:
        raise HdrilError(f"{where}: unknown field(s) {', '.join(unknown)} for type {kind}")
    if kind == "categorical":
        choices = spec.get("choices")
        if not isinstance(choices, list) or not choices:
            raise HdrilError(f"{where}: 'choices' must be a non-empty list")
        for choice in choices:
            if choice is not None and not isinstance(choice, bool | int | float | str):
                raise HdrilError(f"{where}: choice {choice!r} is not a number, string or bool")
        if len({repr(c) for c in choices}) != len(choices):
            raise HdrilError(f"{where}: 'choices' has duplicates")
        return Param(key, "categorical", choices=tuple(choices))
    for name in ("low", "high"):
        if name not in spec:
            raise HdrilError(f"{where}: '{name}' is missing")
    integer = kind == "int"
    low = parse_number(spec["low"], f"{where}.low", integer)
    high = parse_number(spec["high"], f"{where}.high", integer)
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise HdrilError(f"{where}.log: expected true or false, got {log!r}")
    step = spec.get("step")
    if step is not None:
        step = parse_number(step, f"{where}.step", integer)
        if step <= 0:
            raise HdrilError(f"{where}.step: must be positive, got {step}")
        if log:
            raise HdrilError(f"{where}: 'step' and 'log' cannot be combined")
    if not low < high:
        raise HdrilError(f"{where}: 'low' ({low}) must be below 'high' ({high})")
    if log and low <= 0:
        raise HdrilError(f"{where}: a log range needs low > 0, got {low}")
    return Param(key, kind, low=low, high=high, log=log, step=step)


def _named(spec: Any, where: str, names: Sequence[str], default: str) -> dict[str, Any]:
    if spec is None:
        return {"name": default}
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, Mapping):
        raise HdrilError(f"{where}: expected a mapping with 'name'")
    out = dict(spec)
    out.setdefault("name", default)
    if out["name"] not in names:
        raise HdrilError(f"{where}.name: must be one of {', '.join(names)}, got {out['name']!r}")
    return out


def _keys_mapping(spec: Any, where: str) -> dict[str, Any]:
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise HdrilError(f"{where}: expected a mapping of config keys")
    out: dict[str, Any] = {}
    for key, value in spec.items():
        if not isinstance(key, str) or not key:
            raise HdrilError(f"{where}: keys must be config keys such as trainer.max_epochs")
        normal = normalize_key(key)
        if normal in out:
            raise HdrilError(f"{where}: {key} is given twice")
        out[normal] = value
    return out


def _check_reserved(keys: Sequence[str], where: str) -> None:
    for key in keys:
        if key in RESERVED_KEYS or key.startswith("run_root") or key.startswith("run_name"):
            raise HdrilError(
                f"{where}: {key} is set by the sweep for every trial (its run directory); "
                "use hdril sweep --run-root instead"
            )


# What the dynamics models and the planner log (hdril.models.base, hdril.models.planner); a
# misspelt name would otherwise surface only after the first trial's first validation epoch.
LOGGED_METRIC = re.compile(
    r"(train|val)/(loss|recon|free_mse|accuracy)|val/err_cm(_std|_phase|_phase_std)?/\w+"
)


def parse_space(data: Any, source: str) -> SearchSpace:
    """Check a loaded space file's structure and ranges (not yet its keys: see below)."""
    if not isinstance(data, Mapping):
        raise HdrilError(f"{source}: expected a mapping with base / metric / params")
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise HdrilError(
            f"{source}: unknown field(s) {', '.join(map(str, unknown))}; "
            f"expected {', '.join(_FIELDS)}"
        )
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise HdrilError(f"{source}: 'base' must name the config the space modifies")
    metric = data.get("metric", "val/err_cm/all")
    if not isinstance(metric, str) or not metric:
        raise HdrilError(f"{source}: 'metric' must be a logged metric name such as val/loss")
    direction = data.get("direction", "minimize")
    if direction not in ("minimize", "maximize"):
        raise HdrilError(f"{source}: 'direction' must be minimize or maximize, got {direction!r}")
    score = parse_score(data.get("score"), f"{source}: score")
    study = data.get("study")
    if study is not None:
        if not isinstance(study, str):
            raise HdrilError(f"{source}: 'study' must be a name")
        try:
            check_study_name(study)
        except HdrilError as exc:
            raise HdrilError(f"{source}: {exc}") from None
    raw_params = data.get("params")
    if not isinstance(raw_params, Mapping) or not raw_params:
        raise HdrilError(f"{source}: 'params' must map config keys to ranges")
    params: dict[str, Param] = {}
    for key, spec in raw_params.items():
        if not isinstance(key, str) or not key:
            raise HdrilError(f"{source}: params keys must be config keys")
        normal = normalize_key(key)
        if normal in params:
            raise HdrilError(f"{source}: params.{key} is given twice")
        params[normal] = parse_param(normal, spec, source)
    trial_args = _keys_mapping(data.get("trial_args"), f"{source}: trial_args")
    both = sorted(set(params) & set(trial_args))
    if both:
        raise HdrilError(f"{source}: {', '.join(both)} both searched and fixed in trial_args")
    _check_reserved([*params, *trial_args], source)
    configs = data.get("trial_configs") or []
    if not isinstance(configs, list) or not all(isinstance(c, str) for c in configs):
        raise HdrilError(f"{source}: 'trial_configs' must be a list of config files")
    description = data.get("description") or ""
    return SearchSpace(
        source=source,
        base=base,
        params=tuple(params.values()),
        metric=metric,
        direction=direction,
        score=score,
        study=study,
        description=str(description),
        sampler=_named(data.get("sampler"), f"{source}: sampler", SAMPLERS, "tpe"),
        pruner=_named(data.get("pruner"), f"{source}: pruner", PRUNERS, "median"),
        trial_configs=tuple(configs),
        trial_args=trial_args,
    )


def load_space(path: str | Path) -> SearchSpace:
    """Read and check a space file; its base and trial configs must exist."""
    from hdril.resources import resolve_shipped
    from hdril.yaml_file import read_yaml

    path = resolve_shipped(path)  # sweeps/<task>/x.yaml is also found in an installed hdril
    data = read_yaml(path, str(path), missing="no such search-space file")
    space = parse_space(data, str(path))
    base, *trial_configs = (str(resolve_shipped(c)) for c in (space.base, *space.trial_configs))
    for config in (base, *trial_configs):
        if not Path(config).is_file():
            raise HdrilError(
                f"{path}: config {config} not found (paths in a space file are relative to the "
                "directory hdril runs from)"
            )
    if (base, tuple(trial_configs)) != (space.base, tuple(space.trial_configs)):
        space = replace(space, base=base, trial_configs=tuple(trial_configs))
    _check_metric(space, path)
    return space


def _check_metric(space: SearchSpace, path: Path) -> None:
    """For hdril's own models, a metric they never log is refused before the first trial (it
    would otherwise surface after the first validation epoch); other models are trusted."""
    import yaml

    try:
        model = (yaml.safe_load(Path(space.base).read_text()) or {}).get("model") or {}
    except (yaml.YAMLError, OSError, UnicodeDecodeError, AttributeError):
        return  # the config check that follows names the problem
    class_path = model.get("class_path", "") if isinstance(model, dict) else ""
    if str(class_path).startswith("hdril.") and not LOGGED_METRIC.fullmatch(space.metric):
        raise HdrilError(
            f"{path}: metric {space.metric!r} is not one hdril's models log; e.g. "
            "val/err_cm/all, val/loss, val/err_cm/<primitive>, val/accuracy (planner)"
        )


def parse_assignments(items: Sequence[str]) -> dict[str, Any]:
    """``["trainer.max_epochs=3", ...]`` (``hdril sweep --set``) -> ``{key: value}``.

    Values are read as YAML scalars (``3`` is an int, ``true`` a bool), as in a config file.
    """
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise HdrilError(f"--set {item!r}: expected KEY=VALUE, e.g. trainer.max_epochs=3")
        try:
            value = yaml.safe_load(text) if text else ""
        except yaml.YAMLError:
            value = text
        out[normalize_key(key.strip())] = value
    _check_reserved(list(out), "--set")
    return out


def format_value(value: Any) -> str:
    """A value as a command-line argument LightningCLI parses back to the same value."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:
            mantissa, exponent = text.split("e")
            text = f"{mantissa}.0e{exponent}"  # YAML 1.1 floats need the dot
        return text
    if isinstance(value, list | dict):
        import json

        return json.dumps(value)
    return str(value)


def override_args(values: Mapping[str, Any]) -> list[str]:
    """``{key: value}`` -> ``["--key", "value", ...]`` for LightningCLI."""
    args: list[str] = []
    for key, value in values.items():
        args += [f"--{key}", format_value(value)]
    return args


def config_args(space: SearchSpace, extra_configs: Sequence[str] = ()) -> list[str]:
    """``-c`` arguments of a trial: the base, the space's trial configs, then the caller's."""
    args: list[str] = []
    for config in (space.base, *space.trial_configs, *extra_configs):
        args += ["-c", str(config)]
    return args


# -- checking keys against the real config schema --------------------------------------------
class _Parsed(Exception):
    """Raised by the parse-only CLI once the arguments parsed: stops before seeding or building."""


def parse_fit_args(argv: list[str]) -> str | None:
    """Parse ``fit`` arguments with hdril's LightningCLI schema; the problem, or None if fine."""
    from hdril.training import HdrilCLI, cli_arguments

    class ParseOnly(HdrilCLI):
        def parse_arguments(self, parser: Any, args: Any) -> None:
            super().parse_arguments(parser, args)
            raise _Parsed

    kwargs = cli_arguments(["fit", *argv])
    # No abbreviations: argparse would quietly read a typo such as --trainer.max_epoch as
    # --trainer.max_epochs; in a space file that must be an error.
    kwargs["parser_kwargs"] = {"exit_on_error": False, "allow_abbrev": False}
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
    try:
        ParseOnly(**kwargs)
    except _Parsed:
        return None
    except SystemExit:
        return "rejected by the config parser"
    except Exception as exc:
        if isinstance(exc, HdrilError):
            raise
        return _clean_parser_message(str(exc))
    return None


def _clean_parser_message(text: str) -> str:
    """jsonargparse lists every Union alternative it tried; keep the lines that say what failed."""
    noise = (
        "Union subtypes",
        "Subtypes:",
        "Errors:",
        "NoneType",
        "Does not validate against",
        "Given value",
    )
    lines = [line.strip(" -").rstrip(":") for line in text.splitlines()]
    kept = [line for line in lines if line and not any(n in line for n in noise)]
    return ": ".join(kept) or text.strip()


def check_config_keys(
    space: SearchSpace,
    extra_configs: Sequence[str] = (),
    extra_args: Mapping[str, Any] | None = None,
) -> None:
    """Fail early, naming the key, when any searched or fixed key is not accepted by ``fit``.

    One parse with every key at its low end, one at its high end (categoricals cycle through
    their choices); only if one fails are the keys tried one by one to name the culprit.
    """
    fixed = {**dict(space.trial_args), **dict(extra_args or {})}
    base_args = config_args(space, extra_configs)
    rounds = max([2, *(len(p.probe_values()) for p in space.params)])
    problem = None
    for i in range(rounds):
        values = {p.key: p.probe_values()[i % len(p.probe_values())] for p in space.params}
        problem = parse_fit_args([*base_args, *override_args(fixed), *override_args(values)])
        if problem:
            break
    if problem is None:
        return
    alone = parse_fit_args(base_args)
    if alone:
        raise HdrilError(f"{space.source}: the configs {' '.join(base_args[1::2])}: {alone}")
    for key, value in fixed.items():
        found = parse_fit_args([*base_args, *override_args({key: value})])
        if found:
            raise HdrilError(f"{space.source}: fixed key {key}={value!r} is not accepted: {found}")
    for param in space.params:
        for value in param.probe_values():
            found = parse_fit_args([*base_args, *override_args({param.key: value})])
            if found:
                raise HdrilError(
                    f"{space.source}: params.{param.key} (value {value!r}) is not a config key "
                    f"of {space.base} or has the wrong type: {found}"
                )
    raise HdrilError(f"{space.source}: the searched keys together are not accepted: {problem}")
