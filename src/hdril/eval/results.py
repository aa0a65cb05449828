"""The evaluation directory: its files, their schema, the typed records, writer and reader.

``hdril evaluate`` writes one directory per variant through :func:`write_evaluation`:
``evaluation.json`` (schema :data:`SCHEMA`), ``evaluation.md`` (the table), ``projections.npz``
(demonstrated and projected trajectories with the spread of the latent samples) and
``rollouts/<index>.gif``; the training run it points back to is ``hdril.run_dirs``'s. Reports,
notebooks, the wandb export and ``hdril reproduce`` read them through :func:`load_run` /
:func:`load_runs`, so the checks on the files (schema number, required fields, array shapes) are
made once and a bad file is named in one :class:`~hdril.errors.HdrilError` line instead of
surfacing later as a KeyError inside a plot. :func:`comparison_table` is the one Markdown
rendering of evaluations. Torch-free.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from hdril.errors import HdrilError
from hdril.eval.failures import FailureKinds, ranked_kinds
from hdril.eval.order_agreement import OrderAgreement
from hdril.eval.stats import Rate, RepeatedRate, wilson_interval
from hdril.jsonsafe import number_or_nan, write_json
from hdril.models.catalog import is_reference
from hdril.run_dirs import Curves, has_curves, load_curves, seed_name, train_seed

SCHEMA = 1
EVALUATION_FILE = "evaluation.json"
REPORT_FILE = "evaluation.md"
PROJECTIONS_FILE = "projections.npz"
ROLLOUTS_DIR = "rollouts"
COMPARISON_FILE = "comparison.json"  # what ``hdril reproduce`` writes beside its evaluations
COMPARISON_REPORT = "comparison.md"
_PROJECTION_KEYS = (
    "index",
    "demo",
    "mean",
    "std",
    "primitive",
    "true_primitive",
    "feature_names",
    "primitive_names",
)


# -- records ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ErrorTable:
    """Trajectory error in cm per primitive (or per phase for peg-in-hole): mean and one s.d."""

    group_by: str
    names: tuple[str, ...]
    mean_cm: tuple[float, ...]
    std_cm: tuple[float, ...]
    all_mean_cm: float
    all_std_cm: float

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``name -> (mean, std)``, with ``"all"`` last."""
        out = {n: (m, s) for n, m, s in zip(self.names, self.mean_cm, self.std_cm)}
        out["all"] = (self.all_mean_cm, self.all_std_cm)
        return out


@dataclass(frozen=True)
class SuccessRate:
    """Closed-loop task successes over trials, with a 95 % interval for the rate."""

    successes: int
    trials: int
    rate: float
    ci95: tuple[float, float]


@dataclass(frozen=True)
class Rollout:
    """One simulated execution of a test start; ``gif`` is resolved (None when not recorded)."""

    index: int
    success: bool
    reason: str
    replanned_success: bool | None
    gif: Path | None
    # every execution's outcome (``--executions``), the first being ``success``; None: one
    executions: tuple[bool, ...] | None = None
    replanned_executions: tuple[bool, ...] | None = None
    # primitive orders by name: the start's own, the one run open loop, the one run re-planned
    # (None where not recorded, e.g. no re-planned execution)
    true_sequence: tuple[str, ...] | None = None
    sequence: tuple[str, ...] | None = None
    replanned_sequence: tuple[str, ...] | None = None
    replanned_reason: str | None = None


@dataclass(frozen=True)
class Confusion:
    """Planner confusion matrix: ``matrix[i][j]`` ticks of true label i predicted as j."""

    labels: tuple[str, ...]
    matrix: np.ndarray


@dataclass(frozen=True)
class Projections:
    """Predicted vs demonstrated trajectories of the test starts (``projections.npz``)."""

    index: np.ndarray  # (N,) demo indices
    demo: np.ndarray  # (N, T, F) demonstrated states
    mean: np.ndarray  # (N, T, F) predicted mean (observed first state copied in)
    std: np.ndarray  # (N, T, F) spread over latent samples (zeros when deterministic)
    primitive: np.ndarray  # (N, T) predicted primitive id per tick, -1 past the predicted end
    true_primitive: np.ndarray  # (N, T) each demo's primitive per tick, -1 past its end
    feature_names: tuple[str, ...]
    primitive_names: tuple[str, ...]

    @property
    def num_ticks(self) -> int:
        return int(self.demo.shape[1])

    def feature_index(self, name: str) -> int:
        try:
            return self.feature_names.index(name)
        except ValueError:
            raise HdrilError(
                f"no feature {name!r}; the projections have {list(self.feature_names)}"
            ) from None

    def boundaries(self, demo: int = 0) -> list[tuple[int, int, str]]:
        """``(start, end, name)`` of each run of equal ``true_primitive`` ticks of ``demo``."""
        out: list[tuple[int, int, str]] = []
        start = 0
        tp = self.true_primitive[demo]
        for t in range(1, len(tp) + 1):
            if t == len(tp) or tp[t] != tp[start]:
                p = int(tp[start])
                if p >= 0:  # not a shorter order's padding
                    name = self.primitive_names[p] if p < len(self.primitive_names) else str(p)
                    out.append((start, t, name))
                start = t
        return out


@dataclass
class EvalRun:
    """One evaluation directory, checked and resolved; what every report is drawn from."""

    path: Path
    task: str
    label: str
    variant: str
    uses_planner: bool
    checkpoint: Path | None
    planner_checkpoint: Path | None
    train_run: Path | None
    planner_run: Path | None
    test_path: str | None
    num_starts: int
    samples: int
    seed: int
    errors: ErrorTable | None
    open_loop: SuccessRate | None
    replanned: SuccessRate | None
    planner_accuracy: float | None
    planner_confusion: Confusion | None
    rollouts: list[Rollout]
    command: str
    versions: dict[str, str]
    created: str
    wall_s: float | None
    study: str
    train_seed: int | None = None
    push_seed: int | None = None  # the --pushes seed that disturbed the rollouts; None: none
    # ``hdril.eval.evaluate.data_digest`` of the held-out demonstrations; None in older records
    test_digest: str | None = None
    # the error of one gripper's position relative to the other's (``hdril.eval.hands``);
    # None in records written before it was measured, or for a state without two grippers
    hand_errors: ErrorTable | None = None
    # each start's success fraction over jittered executions (``--executions``); None: one each
    repeated_open_loop: RepeatedRate | None = None
    repeated_replanned: RepeatedRate | None = None
    projections: Projections | None = None
    curves: Curves | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def seed_tag(self) -> str:
        """``seed<k>``: the training seed when the training run is known, else the eval seed."""
        return seed_name(self.train_seed if self.train_seed is not None else self.seed)

    @property
    def is_reference(self) -> bool:
        """The scripted expert: shown for reference, never "best" in a comparison."""
        return is_reference(self.variant)


# -- small helpers ------------------------------------------------------------------------------
def _need(data: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in data:
        raise HdrilError(f"{where}: missing field {key!r}")
    return data[key]


def _number(value: Any, where: str, key: str, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise HdrilError(f"{where}: field {key!r} must be a number, got {value!r}")
    return float(value)


def _resolve(base: Path, value: Any, where: str, key: str) -> Path | None:
    """A path from the file: relative ones point inside the evaluation dir when such a file is
    there, else they are taken as given (relative to where the command runs)."""
    if value is None or value == "":
        return None
    if not isinstance(value, str):
        raise HdrilError(f"{where}: field {key!r} must be a path string or null, got {value!r}")
    p = Path(value)
    if p.is_absolute():
        return p
    inside = base / p
    if inside.exists() or not p.exists():
        return inside
    return p


def _success(value: Any, where: str, key: str) -> SuccessRate | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise HdrilError(f"{where}: success.{key} must be an object or null")
    ctx = f"{where}: success.{key}"
    successes = int(_number(_need(value, "successes", ctx), ctx, "successes") or 0)
    trials = int(_number(_need(value, "trials", ctx), ctx, "trials") or 0)
    if trials < 0 or not 0 <= successes <= max(trials, 0):
        raise HdrilError(f"{ctx}: {successes} successes of {trials} trials is impossible")
    rate = value.get("rate")
    rate = successes / trials if rate is None and trials else float(rate or 0.0)
    ci = value.get("ci95")
    if ci is None:
        ci95 = wilson_interval(successes, trials)
    elif isinstance(ci, Sequence) and len(ci) == 2:
        ci95 = (float(ci[0]), float(ci[1]))
    else:
        raise HdrilError(f"{ctx}: ci95 must be [low, high], got {ci!r}")
    return SuccessRate(successes, trials, float(rate), ci95)


def _errors(value: Any, where: str, key: str = "errors") -> ErrorTable | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise HdrilError(f"{where}: {key!r} must be an object or null")
    ctx = f"{where}: {key}"
    names = tuple(str(n) for n in _need(value, "names", ctx))
    mean = tuple(number_or_nan(v) for v in _need(value, "mean_cm", ctx))
    std = tuple(number_or_nan(v) for v in _need(value, "std_cm", ctx))
    if not (len(names) == len(mean) == len(std)):
        raise HdrilError(
            f"{ctx}: names, mean_cm and std_cm differ in length "
            f"({len(names)}, {len(mean)}, {len(std)})"
        )
    return ErrorTable(
        group_by=str(value.get("group_by", "primitive")),
        names=names,
        mean_cm=mean,
        std_cm=std,
        all_mean_cm=number_or_nan(
            _number(_need(value, "all_mean_cm", ctx), ctx, "all_mean_cm", allow_none=True)
        ),
        all_std_cm=number_or_nan(
            _number(_need(value, "all_std_cm", ctx), ctx, "all_std_cm", allow_none=True)
        ),
    )


def _rollouts(value: Any, base: Path, where: str) -> list[Rollout]:
    if value is None:
        return []
    if not isinstance(value, list):
        raise HdrilError(f"{where}: 'rollouts' must be a list")
    out = []
    for k, item in enumerate(value):
        ctx = f"{where}: rollouts[{k}]"
        if not isinstance(item, Mapping):
            raise HdrilError(f"{ctx}: must be an object")
        replanned = item.get("replanned_success")
        out.append(
            Rollout(
                index=int(_number(_need(item, "index", ctx), ctx, "index") or 0),
                success=bool(_need(item, "success", ctx)),
                reason=str(item.get("reason") or ""),
                replanned_success=None if replanned is None else bool(replanned),
                replanned_reason=None
                if replanned is None
                else str(item.get("replanned_reason") or ""),
                gif=_resolve(base, item.get("gif"), ctx, "gif"),
                executions=_outcomes(item.get("executions"), ctx, "executions"),
                replanned_executions=_outcomes(
                    item.get("replanned_executions"), ctx, "replanned_executions"
                ),
                **{key: _names(item.get(key), ctx, key) for key in _ORDER_KEYS},
            )
        )
    return out


_ORDER_KEYS = ("true_sequence", "sequence", "replanned_sequence")


def _names(value: Any, where: str, key: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise HdrilError(f"{where}: {key!r} must be a list of primitive names")
    return tuple(value)


def _outcomes(value: Any, where: str, key: str) -> tuple[bool, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not value or not all(isinstance(v, bool) for v in value):
        raise HdrilError(f"{where}: {key!r} must be a non-empty list of true/false outcomes")
    return tuple(value)


def _repeated(value: Any, where: str, key: str) -> RepeatedRate | None:
    """One mode's ``repeated`` entry, checked; the interval is recomputed, not trusted."""
    if value is None:
        return None
    ctx = f"{where}: repeated.{key}"
    if not isinstance(value, Mapping):
        raise HdrilError(f"{ctx}: must be an object or null")
    counts = {
        name: int(_number(_need(value, name, ctx), ctx, name) or 0)
        for name in ("executions", "starts", "successes", "unsettled")
    }
    jitter = float(_number(_need(value, "jitter_m", ctx), ctx, "jitter_m") or 0.0)
    if counts["executions"] < 1 or counts["starts"] < 0:
        raise HdrilError(f"{ctx}: {counts['executions']} executions of {counts['starts']} starts")
    if not 0 <= counts["successes"] <= counts["executions"] * counts["starts"]:
        raise HdrilError(
            f"{ctx}: {counts['successes']} successes of {counts['executions']} executions of "
            f"{counts['starts']} starts is impossible"
        )
    if not 0 <= counts["unsettled"] <= counts["starts"]:
        raise HdrilError(f"{ctx}: {counts['unsettled']} unsettled of {counts['starts']} starts")
    return RepeatedRate(jitter_m=jitter, **counts)


def _confusion(value: Any, where: str) -> Confusion | None:
    if value is None:
        return None
    ctx = f"{where}: planner_confusion"
    if not isinstance(value, Mapping):
        raise HdrilError(f"{ctx}: must be an object or null")
    labels = tuple(str(v) for v in _need(value, "labels", ctx))
    try:
        matrix = np.asarray(_need(value, "matrix", ctx), dtype=float)
    except (TypeError, ValueError):
        raise HdrilError(f"{ctx}: matrix is not a rectangular list of numbers") from None
    if matrix.shape != (len(labels), len(labels)):
        raise HdrilError(f"{ctx}: matrix is {matrix.shape}, expected {len(labels)} x same")
    return Confusion(labels, matrix)


# -- projections --------------------------------------------------------------------------------
def load_projections(path: str | Path) -> Projections:
    """Read and shape-check ``projections.npz`` (no pickles: the arrays are plain)."""
    path = Path(path)
    if not path.is_file():
        raise HdrilError(f"{path}: no such projections file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            missing = [k for k in _PROJECTION_KEYS if k not in npz.files]
            if missing:
                raise HdrilError(f"{path}: missing array(s) {', '.join(missing)}")
            arrays = {k: npz[k] for k in _PROJECTION_KEYS}
    except HdrilError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise HdrilError(
            f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})"
        ) from None
    demo, mean, std = arrays["demo"], arrays["mean"], arrays["std"]
    if demo.ndim != 3:
        raise HdrilError(f"{path}: 'demo' must be (N, T, F), got shape {demo.shape}")
    n, t, f = demo.shape
    for key, want in (
        ("mean", (n, t, f)),
        ("std", (n, t, f)),
        ("index", (n,)),
        ("primitive", (n, t)),
        ("true_primitive", (n, t)),
        ("feature_names", (f,)),
    ):
        found = arrays[key].shape
        if key == "true_primitive" and found == (t,):  # written before orders varied per demo
            found = want
        if found != want:
            raise HdrilError(f"{path}: '{key}' has shape {arrays[key].shape}, expected {want}")
    if arrays["primitive_names"].ndim != 1:
        raise HdrilError(f"{path}: 'primitive_names' must be 1-D")
    return Projections(
        index=arrays["index"].astype(np.int64),
        demo=demo.astype(np.float32),
        mean=mean.astype(np.float32),
        std=std.astype(np.float32),
        primitive=arrays["primitive"].astype(np.int64),
        true_primitive=np.broadcast_to(arrays["true_primitive"].astype(np.int64), (n, t)).copy(),
        feature_names=tuple(str(v) for v in arrays["feature_names"]),
        primitive_names=tuple(str(v) for v in arrays["primitive_names"]),
    )


# -- evaluation directories ---------------------------------------------------------------------
def is_evaluation_dir(path: Path) -> bool:
    """A finished evaluation: ``evaluation.json`` is written last, after every other file."""
    return (path / EVALUATION_FILE).is_file()


def load_run(path: str | Path, study: str | None = None) -> EvalRun:
    """Load one evaluation directory (``evaluation.json`` + optional projections and curves)."""
    path = Path(path)
    if not path.exists():
        raise HdrilError(f"{path}: no such evaluation directory")
    if not path.is_dir():
        raise HdrilError(f"{path}: not a directory (expected an evaluation directory)")
    file = path / EVALUATION_FILE
    if not file.is_file():
        raise HdrilError(f"{path}: no {EVALUATION_FILE} (not an evaluation directory)")
    try:
        data = json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HdrilError(f"{file}: not valid JSON ({exc})") from None
    run = parse_run(data, path, study, where=str(file))
    projections = path / PROJECTIONS_FILE
    if projections.exists():
        run.projections = load_projections(projections)
    if run.train_run is not None and has_curves(run.train_run):
        run.curves = load_curves(run.train_run)
    return run


def parse_run(data: Any, path: Path, study: str | None = None, where: str | None = None) -> EvalRun:
    """The record of ``evaluation.json``'s content ``data``, paths resolved against ``path``
    (the evaluation directory); projections and curves are :func:`load_run`'s to add."""
    where = where or str(path / EVALUATION_FILE)
    if not isinstance(data, dict):
        raise HdrilError(f"{where}: expected a JSON object")
    schema = data.get("schema")
    if schema != SCHEMA:
        raise HdrilError(
            f"{where}: schema {schema!r} is not supported (this hdril reads schema {SCHEMA})"
        )
    success = data.get("success") or {}
    if not isinstance(success, Mapping):
        raise HdrilError(f"{where}: 'success' must be an object")
    repeated = data.get("repeated") or {}
    if not isinstance(repeated, Mapping):
        raise HdrilError(f"{where}: 'repeated' must be an object or null")
    accuracy = _number(data.get("planner_accuracy"), where, "planner_accuracy", allow_none=True)
    train_run = _resolve(path, data.get("train_run"), where, "train_run")
    return EvalRun(
        path=path,
        task=str(_need(data, "task", where)),
        label=str(data.get("label") or data.get("variant") or path.name),
        variant=str(_need(data, "variant", where)),
        uses_planner=bool(data.get("uses_planner", False)),
        checkpoint=_resolve(path, data.get("checkpoint"), where, "checkpoint"),
        planner_checkpoint=_resolve(
            path, data.get("planner_checkpoint"), where, "planner_checkpoint"
        ),
        train_run=train_run,
        planner_run=_resolve(path, data.get("planner_run"), where, "planner_run"),
        test_path=data.get("test_path"),
        num_starts=int(_number(data.get("num_starts", 0), where, "num_starts") or 0),
        samples=int(_number(data.get("samples", 1), where, "samples") or 0),
        seed=int(_number(data.get("seed", 0), where, "seed") or 0),
        errors=_errors(data.get("errors"), where),
        open_loop=_success(success.get("open_loop"), where, "open_loop"),
        replanned=_success(success.get("replanned"), where, "replanned"),
        planner_accuracy=accuracy,
        planner_confusion=_confusion(data.get("planner_confusion"), where),
        rollouts=_rollouts(data.get("rollouts"), path, where),
        command=str(data.get("command") or ""),
        versions={str(k): str(v) for k, v in (data.get("versions") or {}).items()},
        created=str(data.get("created") or ""),
        wall_s=_number(data.get("wall_s"), where, "wall_s", allow_none=True),
        study=study or path.parent.name or "runs",
        train_seed=train_seed(train_run),
        push_seed=_push_seed(data.get("pushes"), where),
        test_digest=_digest(data.get("test_digest"), where),
        hand_errors=_errors(data.get("errors_between_hands"), where, "errors_between_hands"),
        repeated_open_loop=_repeated(repeated.get("open_loop"), where, "open_loop"),
        repeated_replanned=_repeated(repeated.get("replanned"), where, "replanned"),
        raw=data,
    )


def _push_seed(value: Any, where: str) -> int | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or "seed" not in value:
        raise HdrilError(f"{where}: 'pushes' must be null or an object with a 'seed'")
    return int(_number(value["seed"], where, "pushes.seed") or 0)


def _digest(value: Any, where: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise HdrilError(f"{where}: 'test_digest' must be null or a non-empty string")
    return value


# -- writing ------------------------------------------------------------------------------------
def package_versions() -> dict[str, str]:
    """The versions an evaluation records (``versions``): what produced its numbers."""
    out = {}
    for package in (
        "hdril", "torch", "lightning", "torch-geometric", "pybullet", "gymnasium", "numpy",
    ):  # fmt: skip
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "unknown"
    return out


def gif_name(index: int) -> str:
    """Where the GIF of the rollout of test demo ``index`` goes, relative to the directory."""
    return f"{ROLLOUTS_DIR}/{index}.gif"


def save_projections(path: Path, projections: Projections) -> None:
    """``projections.npz``: plain arrays (no pickles), in the dtypes :func:`load_projections`
    gives back."""
    p = projections
    np.savez_compressed(
        path,
        index=np.asarray(p.index).astype(np.int64),
        demo=np.asarray(p.demo).astype(np.float32),
        mean=np.asarray(p.mean).astype(np.float32),
        std=np.asarray(p.std).astype(np.float32),
        primitive=np.asarray(p.primitive).astype(np.int64),
        true_primitive=np.asarray(p.true_primitive).astype(np.int64),
        feature_names=np.asarray(p.feature_names),
        primitive_names=np.asarray(p.primitive_names),
    )


def _write_gif(path: Path, frames: Sequence[np.ndarray], fps: float = 10.0) -> None:
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)


def write_evaluation(
    out: Path,
    record: dict[str, Any],
    projections: Projections,
    gifs: Mapping[int, Sequence[np.ndarray]] | None = None,
) -> None:
    """Write an evaluation directory: the rollout GIFs (``gifs``: test index -> frames, each
    named by :func:`gif_name` in ``record``'s rollouts), ``projections.npz``, then
    ``evaluation.json`` (``record``, schema :data:`SCHEMA`) and ``evaluation.md``.

    ``evaluation.json`` comes after the files it describes, so a directory holding it is
    complete (:func:`is_evaluation_dir`).
    """
    if record.get("schema") != SCHEMA:
        raise HdrilError(
            f"an evaluation record must have schema {SCHEMA}, got {record.get('schema')!r}"
        )
    out.mkdir(parents=True, exist_ok=True)
    for index, frames in (gifs or {}).items():
        _write_gif(out / gif_name(index), frames)
    save_projections(out / PROJECTIONS_FILE, projections)
    write_json(out / EVALUATION_FILE, record)
    (out / REPORT_FILE).write_text(markdown_report([parse_run(record, out)]))


# -- Markdown -----------------------------------------------------------------------------------
def markdown_table(head: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown table (no trailing newline): every table hdril prints or writes."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def error_cell(mean: float, std: float, digits: int = 2) -> str:
    """``mean ± std`` in cm; an em dash where the error was not measured (NaN)."""
    return "—" if math.isnan(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def success_cell(rate: SuccessRate | Rate | None) -> str:
    """``97 % [93, 99] (124/127)``: rate, 95 % Wilson interval, count; an em dash for none."""
    if rate is None:
        return "—"
    low, high = rate.ci95
    count = f"{rate.successes}/{rate.trials}"
    return f"{100 * rate.rate:.0f} % [{100 * low:.0f}, {100 * high:.0f}] ({count})"


EXECUTED_MARK = " †"


def executed_errors(run: EvalRun) -> bool:
    """Whether ``run``'s errors are of an executed trajectory (an outside policy acting in the
    environment, ``hdril.eval.policy``) rather than of a model's prediction."""
    return bool(run.raw.get("errors_of"))


def comparison_table(runs: Sequence[EvalRun]) -> str:
    """The paper's table (error per primitive or phase, cm) with success rates, as Markdown."""
    measured = [r.errors for r in runs if r.errors is not None]
    if not runs or not measured:
        return ""
    names, unit = list(measured[0].names), measured[0].group_by
    head = ["model", *names, "all", "success (open loop)", "success (re-planned)", "planner acc."]
    rows = []
    for r in runs:
        e = r.errors
        if e is not None and list(e.names) != names:
            raise HdrilError(f"{r.label}: its {unit}s differ from the first result's")
        if e is None:
            cells = ["—"] * (len(names) + 1)
        else:
            cells = [error_cell(m, s) for m, s in zip(e.mean_cm, e.std_cm)]
            cells.append(error_cell(e.all_mean_cm, e.all_std_cm))
        acc = r.planner_accuracy
        cells += [
            success_cell(r.open_loop),
            success_cell(r.replanned),
            "—" if acc is None else f"{100 * acc:.1f} %",
        ]
        rows.append([r.label + (EXECUTED_MARK if executed_errors(r) else ""), *cells])
    note = ""
    if any(executed_errors(r) for r in runs):
        note = (
            f"\n{EXECUTED_MARK} a policy acting in the environment: its errors are those of the "
            "trajectory it executed (closed loop), not of a prediction.\n"
        )
    return markdown_table(head, rows) + "\n" + note


# what the error between the hands is, as every report that shows it says
HAND_ERROR_MEANING = (
    "the error of one gripper's position relative to the other's (a shift both hands share "
    "does not count), mean ± one s.d. over predicted ticks, in cm"
)


def hand_error_markdown(runs: Sequence[EvalRun]) -> str:
    """The hand-offset error (``hdril.eval.hands``) of the runs that measured it, per primitive
    or phase, as Markdown; empty when none did."""
    measured = [(r, r.hand_errors) for r in runs if r.hand_errors is not None]
    if not measured:
        return ""
    names = list(measured[0][1].names)
    rows = []
    for r, e in measured:
        if list(e.names) != names:
            raise HdrilError(f"{r.label}: its hand-error groups differ from the first result's")
        cells = [error_cell(m, s) for m, s in zip(e.mean_cm, e.std_cm)]
        rows.append([r.label, *cells, error_cell(e.all_mean_cm, e.all_std_cm)])
    return markdown_table(["model", *names, "all"], rows) + "\n"


def repeated_cell(rate: RepeatedRate | None) -> str:
    """``62 % [56, 68], 31 unsettled``: the mean success fraction, its interval and the starts
    whose jittered executions disagree; an em dash where not measured."""
    if rate is None:
        return "—"
    low, high = rate.ci95
    return (
        f"{100 * rate.rate:.0f} % [{100 * low:.0f}, {100 * high:.0f}], {rate.unsettled} unsettled"
    )


REPEATED_HEAD = ("executions × starts", "open loop", "re-planned", "jitter (m)")


def repeated_cells(run: EvalRun) -> list[str] | None:
    """One run's cells under :data:`REPEATED_HEAD`; None where it executed each start once."""
    rate = run.repeated_open_loop
    if rate is None:
        return None
    return [
        f"{rate.executions} × {rate.starts}",
        repeated_cell(rate),
        repeated_cell(run.repeated_replanned),
        f"{rate.jitter_m:g}",
    ]


def rows_markdown(
    runs: Sequence[EvalRun], head: Sequence[str], cells_of: Callable[[EvalRun], list[str] | None]
) -> str:
    """A Markdown table of the runs ``cells_of`` has cells for, under ``head``; empty if none."""
    rows = [[r.label, *cells] for r in runs if (cells := cells_of(r)) is not None]
    if not rows:
        return ""
    return markdown_table(["model", *head], rows) + "\n"


def repeated_markdown(runs: Sequence[EvalRun]) -> str:
    """The success over repeated, jittered executions (``--executions``) of the runs that
    measured it, as Markdown; empty when none did."""
    return rows_markdown(runs, REPEATED_HEAD, repeated_cells)


REPEATED_MEANING = (
    "each start executed several times, the first as predicted and each other with every "
    "commanded gripper position moved by a seeded normal draw of the jitter; the mean over "
    "starts of each start's success fraction with a 95 % interval (Wilson's at the number of "
    "starts, conservative), and how many starts' executions disagree (unsettled)"
)


def order_agreement(run: EvalRun, replanned: bool) -> OrderAgreement | None:
    """How often ``run`` executed its starts' true primitive orders, open loop or re-planned;
    None where the mode recorded no order."""
    pairs = [
        (r.true_sequence, ran)
        for r in run.rollouts
        if r.true_sequence is not None
        and (ran := r.replanned_sequence if replanned else r.sequence) is not None
    ]
    return OrderAgreement.of(pairs)


def order_cell(agreement: OrderAgreement | None) -> str:
    """``7 of 281``: the starts that ran their true order; an em dash where not recorded."""
    return "—" if agreement is None else f"{agreement.kept} of {agreement.starts}"


ORDER_HEAD = (
    "true order, open loop",
    "true order, re-planned",
    "primitives run re-planned (true order's)",
    "most common first departure, re-planned",
)


def order_cells(run: EvalRun) -> list[str] | None:
    """One run's cells under :data:`ORDER_HEAD`; None where the order was given, not chosen."""
    if not run.uses_planner:
        return None
    open_loop, replanned = order_agreement(run, False), order_agreement(run, True)
    if open_loop is None and replanned is None:
        return None
    length = departure = "—"
    if replanned is not None:
        length = f"{replanned.mean_length:.1f} ({replanned.mean_true_length:.1f})"
        common = replanned.most_common(1)
        departure = f"{common[0][0]} ({common[0][1]} starts)" if common else "none"
    return [order_cell(open_loop), order_cell(replanned), length, departure]


def order_markdown(runs: Sequence[EvalRun]) -> str:
    """The primitive orders that the runs choosing theirs executed, as Markdown; empty when
    none chose one."""
    return rows_markdown(runs, ORDER_HEAD, order_cells)


ORDER_MEANING = (
    "the starts whose executed primitive order was their own demonstration's, open loop (the "
    "planner reading its own predicted states) and re-planned (reading the states the tracking "
    "controller reached); the mean number of primitives run re-planned beside the true orders' "
    "mean, and the commonest place where a re-planned order first left the true one (the "
    "primitive expected → the one run, at its 1-based position)"
)


def failure_kinds(run: EvalRun, replanned: bool) -> FailureKinds | None:
    """The kinds of ``run``'s failed executions, open loop or re-planned (first executions
    only); None where the mode was not executed."""
    if replanned:
        return FailureKinds.of(
            (r.replanned_success, r.replanned_reason or "")
            for r in run.rollouts
            if r.replanned_success is not None
        )
    return FailureKinds.of((r.success, r.reason) for r in run.rollouts)


FAILURE_MEANING = (
    "the failed executions of each row by the task's reason, every measured number in it "
    "written #, the commonest kinds over all rows in columns and the rest under other"
)


def failure_modes(run: EvalRun) -> list[tuple[str, FailureKinds]]:
    """Each execution mode ``run`` recorded (``open_loop``, then ``replanned``) with the kinds
    of its failures."""
    found = []
    for mode, replanned in (("open_loop", False), ("replanned", True)):
        tally = failure_kinds(run, replanned)
        if tally is not None:
            found.append((mode, tally))
    return found


def failure_table(
    runs: Sequence[EvalRun], names: Sequence[str], limit: int = 5
) -> tuple[list[str], list[list[str]]]:
    """(head, rows): each run's failed executions by kind, under its name in ``names``, open
    loop and (a second row) re-planned where executed, the ``limit`` commonest kinds over all
    runs as columns; no rows when no run failed."""
    tallies: list[tuple[str, FailureKinds]] = []
    for name, run in zip(names, runs, strict=True):
        for mode, tally in failure_modes(run):
            tallies.append((name if mode == "open_loop" else f"{name}, re-planned", tally))
    kinds = ranked_kinds((tally for _, tally in tallies), limit)
    head = ["failed", *(f"`{kind}`" for kind in kinds), "other"]
    if not any(tally.failures for _, tally in tallies):
        return head, []
    rows = []
    for name, tally in tallies:
        shown = [tally.kinds.get(kind, 0) for kind in kinds]
        failed = f"{tally.failures} of {tally.executions}"
        rows.append([name, failed, *(str(n) for n in shown), str(tally.failures - sum(shown))])
    return head, rows


def failure_markdown(runs: Sequence[EvalRun], limit: int = 5) -> str:
    """:func:`failure_table` under the runs' labels, as Markdown; empty when no run failed."""
    head, rows = failure_table(runs, [r.label for r in runs], limit)
    return markdown_table(["model", *head], rows) + "\n" if rows else ""


def markdown_report(runs: Sequence[EvalRun]) -> str:
    """``evaluation.md``: the table of ``runs`` on one test file with what it measures."""
    first = runs[0]
    unit = first.errors.group_by if first.errors is not None else "primitive"
    hands = hand_error_markdown(runs)
    if hands:
        hands = f"\nError between the hands per {unit}: {HAND_ERROR_MEANING}.\n\n" + hands
    repeated = repeated_markdown(runs)
    if repeated:
        repeated = f"\nSuccess over repeated executions: {REPEATED_MEANING}.\n\n" + repeated
    orders = order_markdown(runs)
    if orders:
        orders = f"\nPrimitive orders run: {ORDER_MEANING}.\n\n" + orders
    failures = failure_markdown(runs)
    if failures:
        failures = f"\nWhy executions failed: {FAILURE_MEANING}.\n\n" + failures
    return (
        f"# Evaluation: {first.task}, {first.num_starts} held-out starts\n\n"
        f"Trajectory error per {unit}: Euclidean distance of both grippers' positions, mean ± one "
        "s.d. over predicted ticks, in cm. Success: the task's own check after executing the "
        "projection with IK, with a 95 % Wilson interval.\n\n"
        + comparison_table(runs)
        + hands
        + repeated
        + orders
        + failures
        + "\n"
        + "\n".join(f"- {r.label}: `{r.command}`" for r in runs)
        + "\n"
    )


def _study_of(folder: Path) -> str:
    """The study a folder of evaluations belongs to: what its (or its parent's)
    ``comparison.json`` says (``study``, else ``<task>-<scale>`` of a ``hdril reproduce``
    output), else the folder's name, or its parent's for an ``eval`` folder."""
    folder = folder.resolve()
    for candidate in (folder, folder.parent):
        comparison = candidate / COMPARISON_FILE
        if comparison.is_file():
            data = _read_comparison(comparison)
            if isinstance(data.get("study"), str) and data["study"]:
                return data["study"]
            if data.get("task") and data.get("scale"):  # as reproduce names its default folder
                return f"{data['task']}-{data['scale']}"
    if folder.name == "eval" and folder.parent.name:
        return folder.parent.name
    return folder.name or "runs"


def _read_comparison(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        return {}
    return data if isinstance(data, dict) else {}


def _members(folder: Path) -> list[Path]:
    """Evaluation dirs inside ``folder``: those its ``comparison.json`` lists (a reproduce
    output), else its subfolders holding an ``evaluation.json``, else those of ``folder/eval``."""
    comparison = folder / COMPARISON_FILE
    if comparison.is_file():
        listed = _read_comparison(comparison).get("evaluations")
        if isinstance(listed, list) and listed:
            dirs = []
            for item in listed:
                d = _resolve(folder, item, str(comparison), "evaluations")
                if d is not None and not is_evaluation_dir(d):
                    # written relative to where reproduce ran; try inside the folder by name
                    d = folder / "eval" / Path(str(item)).name
                if d is not None and is_evaluation_dir(d):
                    dirs.append(d)
            if dirs:
                return dirs
    for base in (folder, folder / "eval"):
        if base.is_dir():
            dirs = sorted(d for d in base.iterdir() if d.is_dir() and is_evaluation_dir(d))
            if dirs:
                return dirs
    return []


def find_eval_dirs(paths: Iterable[str | Path]) -> list[tuple[Path, str]]:
    """``(evaluation dir, study)`` for each RUN: an evaluation dir, or a folder whose direct
    subfolders are (``runs/demo/eval``, a ``hdril reproduce`` output). Duplicates dropped."""
    found: list[tuple[Path, str]] = []
    seen: set[Path] = set()
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise HdrilError(f"{p}: no such run or folder")
        if not p.is_dir():
            raise HdrilError(f"{p}: not a directory (expected an evaluation directory)")
        if is_evaluation_dir(p):
            dirs, study = [p], _study_of(p.resolve().parent)
        else:
            dirs, study = _members(p), _study_of(p)
            if not dirs:
                raise HdrilError(
                    f"{p}: no {EVALUATION_FILE} in it or in its subfolders "
                    "(pass evaluation directories, or a folder of them)"
                )
        for d in dirs:
            key = d.resolve()
            if key not in seen:
                seen.add(key)
                found.append((d, study))
    if not found:
        raise HdrilError("no runs given")
    return found


def load_runs(paths: Iterable[str | Path], study: str | None = None) -> list[EvalRun]:
    """All evaluation directories named by ``paths`` (see :func:`find_eval_dirs`)."""
    return [load_run(d, study or s) for d, s in find_eval_dirs(paths)]


def display_names(runs: Sequence[EvalRun]) -> list[str]:
    """Unique row names: the label, with the seed (then the folder) added where labels repeat."""
    names = [r.label for r in runs]
    for label in {n for n in names if names.count(n) > 1}:
        idx = [k for k, n in enumerate(names) if n == label]
        tagged = [f"{label} ({runs[k].seed_tag})" for k in idx]
        if len(set(tagged)) < len(tagged):
            tagged = [f"{label} ({runs[k].path.name})" for k in idx]
        if len(set(tagged)) < len(tagged):
            tagged = [f"{label} #{j + 1}" for j in range(len(idx))]
        for k, name in zip(idx, tagged):
            names[k] = name
    return names


def group_by_task(runs: Sequence[EvalRun]) -> dict[str, list[EvalRun]]:
    """Runs per task, in the order given: a comparison only means something within one task."""
    out: dict[str, list[EvalRun]] = {}
    for run in runs:
        out.setdefault(run.task, []).append(run)
    return out
