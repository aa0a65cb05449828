"""The dashboard's comparison, in Weights & Biases: one run per evaluation, one per comparison.

Runs are grouped ``<task>/<study>`` (the study is the folder the evaluations came from, e.g. a
``hdril reproduce`` output, or ``--study``) and tagged with task, study, variant and seed, so the
wandb UI can filter and compare them. Each evaluation run carries its training curves (replayed
from ``metrics.csv`` at their original steps), the per-primitive error table, success rates in
its summary, and its rollouts as wandb videos; the comparison run carries the cross-variant table
and the dashboard's figures.

Offline by default (``WANDB_MODE=offline``): nothing leaves the machine until ``wandb sync``. The
files go under ``<out>/wandb`` unless ``WANDB_DIR`` says otherwise, and wandb's cache and config
folders are pointed there too when unset, so a report writes nothing outside its output folder.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hdril.errors import HdrilError
from hdril.eval.results import EvalRun, display_names
from hdril.optional import require
from hdril.report.dashboard import Report, slug
from hdril.report.tables import comparison_tables, success_rows

PROJECT = "hdril"


@contextmanager
def _wandb_env(out: Path) -> Iterator[None]:
    """Offline mode, and wandb's folders in ``out`` unless the user set them (wandb puts its
    runs in ``$WANDB_DIR/wandb``); the environment is restored after."""
    own = out / "wandb"
    defaults = {
        "WANDB_MODE": "offline",
        "WANDB_DIR": str(out),
        "WANDB_CACHE_DIR": str(own / ".cache"),
        "WANDB_CONFIG_DIR": str(own / ".config"),
        "WANDB_DATA_DIR": str(own / ".data"),
        "WANDB_ARTIFACT_DIR": str(own / ".artifacts"),
    }
    before = {k: os.environ.get(k) for k in defaults}
    for key, value in defaults.items():
        os.environ.setdefault(key, value)
    try:
        yield
    finally:
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _tag(text: str) -> str:
    return text[:64]  # wandb's limit per tag


def _image(data: bytes | None) -> Any:
    if not data:
        return None
    wandb = require("wandb", "wandb", "logging to wandb")
    from PIL import Image

    return wandb.Image(Image.open(io.BytesIO(data)))


def _curves_by_step(run: EvalRun) -> list[tuple[int, dict[str, float]]]:
    """The training run's metrics regrouped as one dict per step, in step order."""
    if run.curves is None:
        return []
    steps: dict[int, dict[str, float]] = {}
    for name, series in run.curves.series.items():
        for step, epoch, value in zip(series.step, series.epoch, series.value):
            row = steps.setdefault(int(step), {})
            row[name] = float(value)
            row.setdefault("epoch", float(epoch))
    return sorted(steps.items())


def _config(run: EvalRun, name: str) -> dict[str, Any]:
    return {
        "name": name,
        "task": run.task,
        "study": run.study,
        "label": run.label,
        "variant": run.variant,
        "seed": run.seed_tag,
        "eval_seed": run.seed,
        "uses_planner": run.uses_planner,
        "num_starts": run.num_starts,
        "samples": run.samples,
        "checkpoint": str(run.checkpoint) if run.checkpoint else None,
        "train_run": str(run.train_run) if run.train_run else None,
        "evaluation_dir": str(run.path),
        "command": run.command,
        "versions": run.versions,
    }


def _summary(run: EvalRun) -> dict[str, float]:
    out: dict[str, float] = {}
    if run.errors is not None:
        for key, (mean, std) in run.errors.as_dict().items():
            out[f"eval/err_cm/{key}"] = mean
            out[f"eval/err_cm_std/{key}"] = std
    for key, rate in (("open_loop", run.open_loop), ("replanned", run.replanned)):
        if rate is not None:
            out[f"eval/success/{key}"] = rate.rate
            out[f"eval/success/{key}_ci_low"] = rate.ci95[0]
            out[f"eval/success/{key}_ci_high"] = rate.ci95[1]
    if run.planner_accuracy is not None:
        out["eval/planner_accuracy"] = run.planner_accuracy
    return out


def _init(**kwargs: Any) -> Any:
    wandb = require("wandb", "wandb", "logging to wandb")

    try:
        # The mode is passed explicitly: wandb reads the environment once per process (at its
        # first setup), so a later change of WANDB_MODE would otherwise be ignored.
        return wandb.init(
            project=PROJECT,
            mode=os.environ.get("WANDB_MODE", "offline"),
            reinit="create_new",
            settings=wandb.Settings(console="off", silent=True, x_disable_stats=True),
            **kwargs,
        )
    except Exception as exc:  # wandb raises its own error types for login/mode problems
        raise HdrilError(f"wandb: could not start a run ({type(exc).__name__}: {exc})") from None


def _run_dir(run: Any) -> Path | None:
    """The run's folder on disk; None when wandb is disabled (``WANDB_MODE=disabled``), where
    ``run.dir`` names a folder that is never written."""
    if getattr(run, "disabled", False):
        return None
    directory = getattr(run, "dir", None)
    return Path(directory).parent if directory else None


def log_to_wandb(
    runs: Sequence[EvalRun], out: str | Path, report: Report | None = None, max_videos: int = 6
) -> list[Path]:
    """Log ``runs`` (and ``report``'s figures, when given) to wandb; returns the run folders."""
    wandb = require("wandb", "wandb", "logging to wandb")

    if not runs:
        raise HdrilError("no runs to log to wandb")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = report.figures.items if report is not None else {}
    names = display_names(runs)
    written: list[Path] = []
    with _wandb_env(out):
        wandb_dir = os.environ["WANDB_DIR"]
        Path(wandb_dir).mkdir(parents=True, exist_ok=True)
        for name, run in zip(names, runs):
            wb = _init(
                group=f"{run.task}/{run.study}",
                job_type="evaluation",
                name=f"{run.study}/{name}",
                tags=[_tag(t) for t in (run.task, run.study, run.variant, run.seed_tag)],
                config=_config(run, name),
                dir=wandb_dir,
            )
            for step, values in _curves_by_step(run):
                wb.log(values, step=step)
            media: dict[str, Any] = {}
            if run.errors is not None:
                media["eval/errors"] = wandb.Table(
                    columns=[run.errors.group_by, "mean_cm", "std_cm"],
                    data=[[k, m, s] for k, (m, s) in run.errors.as_dict().items()],
                )
            if run.rollouts:
                table = wandb.Table(
                    columns=["index", "success", "reason", "replanned_success", "video"]
                )
                videos = 0
                for r in run.rollouts:
                    video = None
                    if r.gif is not None and r.gif.is_file() and videos < max_videos:
                        video = wandb.Video(str(r.gif), format="gif")
                        media[f"rollouts/start_{r.index}"] = video
                        videos += 1
                    table.add_data(r.index, r.success, r.reason, r.replanned_success, video)
                media["eval/rollouts"] = table
            for key, fig in (
                ("eval/trajectories", f"trajectory_{slug(name)}"),
                ("eval/attention", f"attention_{slug(name)}"),
                ("eval/planner_confusion", f"confusion_{slug(name)}"),
            ):
                image = _image(figures.get(fig))
                if image is not None:
                    media[key] = image
            if media:
                wb.log(media)
            wb.summary.update(_summary(run))
            folder = _run_dir(wb)
            wb.finish()
            if folder is not None:
                written.append(folder)

        for table in comparison_tables(runs):
            members = [row.run for row in table.rows]
            studies = sorted({r.study for r in members})
            study = studies[0] if len(studies) == 1 else "+".join(studies)
            wb = _init(
                group=f"{table.task}/{study}",
                job_type="comparison",
                name=f"{study}/comparison",
                tags=[_tag(t) for t in (table.task, study, "comparison")],
                config={"task": table.task, "study": study, "runs": [r.name for r in table.rows]},
                dir=wandb_dir,
            )
            columns = ["run", "variant", "seed", *table.columns]
            data = [
                [row.name, row.run.variant, row.run.seed_tag]
                + [None if c is None else c.text() for c in row.cells]
                for row in table.rows
            ]
            success = wandb.Table(
                columns=["run", "variant", "open_loop", "ci_low", "ci_high", "replanned"]
            )
            for r in success_rows(members):
                success.add_data(
                    r.name,
                    r.run.variant,
                    None if r.open_loop is None else r.open_loop.rate,
                    None if r.open_loop is None else r.open_loop.ci95[0],
                    None if r.open_loop is None else r.open_loop.ci95[1],
                    None if r.replanned is None else r.replanned.rate,
                )
            media = {
                "comparison/errors": wandb.Table(columns=columns, data=data),
                "comparison/success": success,
            }
            for key, fig in (
                ("comparison/error_bars", f"errors_{table.task}"),
                ("comparison/success_rates", "success"),
                ("comparison/curves", f"curves_{table.task}"),
            ):
                image = _image(figures.get(fig))
                if image is not None:
                    media[key] = image
            wb.log(media)
            folder = _run_dir(wb)
            wb.finish()
            if folder is not None:
                written.append(folder)
        wandb.teardown()  # stop wandb's service process; the offline files are complete
    return written
