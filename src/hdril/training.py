"""Training runs: ``hdril fit / validate / test / predict``, LightningCLI over the dataset
DataModule and the models, with run directories, resumption and loggers set up the same way
every time.

A run directory is ``<run_root>/<task>/<variant>/<run_name>`` (``run_name`` defaults to
``seed<seed>``, suffixed ``-2``, ``-3``... when that is taken; the layout is
``hdril.run_dirs``'s). ``fit`` writes there the resolved
``config.yaml``, ``checkpoints/best.ckpt`` and ``checkpoints/last.ckpt`` (the newest state),
``hparams.yaml`` and ``metrics.csv`` (plus TensorBoard events or an offline wandb run with
``--log_to``).
``--ckpt_path last`` (or ``best``) finds that run's checkpoint again; ``fit --ckpt_path last``
resumes in the same directory, keeping the earlier ``metrics.csv`` as ``metrics.partN.csv``
(and, as in Lightning, starts a new run when there is none yet).
``validate``/``test``/``predict`` log into a subdirectory of the run their checkpoint belongs to.

The data's layout and normalisation (``DemoDataModule.spec_dict``) are linked into the model's
``data`` argument at instantiation, so they are saved with the model and never written by hand.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import Any, Literal, NoReturn

import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter, Callback, ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
from lightning.pytorch.utilities.exceptions import SIGTERMException
from lightning.pytorch.utilities.rank_zero import rank_zero_info, rank_zero_warn

from hdril import run_dirs
from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models.catalog import variant_of
from hdril.models.loading import read_checkpoint

LogTo = Literal["csv", "tensorboard", "wandb"]
_RUN_DIR_ENV = "HDRIL_RUN_DIR"
_CKPT_ENV = "HDRIL_CKPT_PATH"
MAX_SEED = 2**32 - 1  # numpy's and Lightning's seed range
# (kept, original) names of a resumed run's metrics.csv, to undo the rename if the run fails
_renamed_metrics: list[tuple[Path, Path]] = []


class HdrilArgumentParser(LightningArgumentParser):
    """Reports a mistyped option in one line instead of the whole schema's usage (~700 lines)."""

    def error(self, message: str, ex: Exception | None = None) -> NoReturn:
        if not self.exit_on_error or os.environ.get("JSONARGPARSE_DEBUG"):
            super().error(message, ex)
        parser = getattr(ex, "subcommand_parser", None) or self
        prog = parser.prog.replace(" [options]", "")
        line = " ".join(message.split())
        if len(line) > 400:
            line = line[:400] + " ..."
        print(f"{prog}: error: {line} (see {prog} --help)", file=sys.stderr)
        sys.exit(2)


class FiniteGuard(Callback):
    """Stops a run whose loss or logged metrics turn NaN/inf: a diverged model must not end
    with exit status 0 and a ``best.ckpt``, nor a test with NaN errors."""

    def on_train_batch_end(
        self, trainer: Trainer, pl_module: LightningModule, outputs: Any, batch: Any, index: int
    ) -> None:
        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        if isinstance(loss, torch.Tensor) and not torch.isfinite(loss).all():
            raise HdrilError(
                f"training loss is {loss.item()} at epoch {trainer.current_epoch}, step "
                f"{trainer.global_step}: the run diverged (lower the learning rate, or clip "
                "gradients with --trainer.gradient_clip_val); stopped"
            )

    def _check_metrics(self, trainer: Trainer, stage: str) -> None:
        if trainer.sanity_checking:
            return
        bad = sorted(
            name
            for name, value in trainer.callback_metrics.items()
            if name.startswith(f"{stage}/")
            and isinstance(value, torch.Tensor)
            and not torch.isfinite(value).all()
        )
        if bad:
            raise HdrilError(
                f"{stage} metrics are NaN or infinite ({', '.join(bad[:4])}"
                f"{', ...' if len(bad) > 4 else ''}): a diverged model or bad data; stopped"
            )

    def on_validation_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._check_metrics(trainer, "val")

    def on_test_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._check_metrics(trainer, "test")


class StepLimitValidation(Callback):
    """Validates a fit that ends on ``trainer.max_steps`` at its last step, as Lightning does for
    one stopped by ``max_time``: a step limit reached mid-epoch otherwise ends the fit without a
    validation, so its ``best.ckpt`` never considers the steps after the epoch's last check, and
    a fit given another machine's step count (``hdril reproduce --steps``) would be selected on
    fewer validations than the timed fit it is compared with."""

    def on_train_batch_end(
        self, trainer: Trainer, pl_module: LightningModule, outputs: Any, batch: Any, index: int
    ) -> None:
        if 0 < trainer.max_steps <= trainer.global_step:  # max_steps is -1 when unset
            trainer.should_stop = True  # Lightning validates before a requested stop


class BestAndLatestCheckpoint(ModelCheckpoint):
    """``best.ckpt`` as configured, and ``last.ckpt`` the newest state: after every validation and
    when training ends. Lightning writes ``last.ckpt`` only in a step that also writes a top-k
    checkpoint, so with ``save_top_k: 1`` it is a copy of ``best.ckpt``; an interrupted fit then
    resumed from its best validation instead of where it stopped, and the weights a fit ended
    with were never written."""

    def on_train_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        if self._should_save_on_train_epoch_end(trainer):
            self._save_latest(trainer)

    def on_validation_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        if not self._should_save_on_train_epoch_end(trainer):
            self._save_latest(trainer)

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        super().on_train_end(trainer, pl_module)
        self._save_latest(trainer)

    def _save_latest(self, trainer: Trainer) -> None:
        # "link" keeps Lightning's meaning; the skip covers a step already written
        if self.save_last is True and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


def _is_launched_child() -> bool:
    """A process Lightning's DDP launcher started: it must reuse the parent's decisions."""
    return int(os.environ.get("LOCAL_RANK", "0")) > 0 and _RUN_DIR_ENV in os.environ


def _launched_externally() -> bool:
    """torchrun / SLURM started every process at once: none can tell the others a directory."""
    return _RUN_DIR_ENV not in os.environ and int(os.environ.get("WORLD_SIZE", "1")) > 1


def _free_dir(base: Path, name: str) -> Path:
    """The first free ``base/name[-N]`` (see ``run_dirs.free_dir``).

    Processes started together by an external launcher would race for the suffix, so there every
    process takes ``base/name`` as it is (pass ``--run_name`` to keep runs apart).
    """
    return base / name if _launched_externally() else run_dirs.free_dir(base, name)


def _find_hdril_error(exc: BaseException) -> HdrilError | None:
    """The HdrilError behind ``exc``, if any.

    jsonargparse folds an exception raised in a class's ``__init__`` into a ValueError listing
    every Union alternative it tried; the original error is only in its frames' locals.
    """
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, HdrilError):
            return current
        seen.add(id(current))
        tb = current.__traceback__
        while tb is not None:
            for value in tb.tb_frame.f_locals.values():
                if isinstance(value, HdrilError):
                    return value
                if isinstance(value, list):
                    found = [v for v in value if isinstance(v, HdrilError)]
                    if found:
                        return found[0]
            tb = tb.tb_next
        current = current.__cause__ or current.__context__
    return None


class PredictionWriter(BasePredictionWriter):
    """Writes every predicted trajectory (raw states, metres) to ``predictions.pt``."""

    def __init__(self, path: Path) -> None:
        super().__init__(write_interval="epoch")
        self.path = path

    def write_on_epoch_end(
        self,
        trainer: Trainer,
        pl_module: LightningModule,
        predictions: Any,
        batch_indices: Any,
    ) -> None:
        index = torch.cat([p["index"] for p in predictions])
        states = torch.cat([p["states"] for p in predictions])
        path = (
            self.path
            if trainer.world_size == 1
            else self.path.with_suffix(f".rank{trainer.global_rank}.pt")
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"index": index, "states": states}, path)


class HdrilCLI(LightningCLI):
    """LightningCLI with hdril's run directories, loggers and the data -> model link."""

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.link_arguments("data.spec_dict", "model.init_args.data", apply_on="instantiate")
        parser.add_argument("--run_root", type=str, default="runs", help="where run dirs go")
        parser.add_argument(
            "--run_name", type=str | None, default=None, help="run dir name (default seed<seed>)"
        )
        parser.add_argument(
            "--log_to",
            type=list[LogTo],
            default=["csv"],
            help="loggers when trainer.logger is not set: csv, tensorboard, wandb (offline)",
        )
        parser.add_lightning_class_args(BestAndLatestCheckpoint, "checkpoint")
        parser.set_defaults(
            {
                "checkpoint.monitor": "val/err_cm/all",
                "checkpoint.mode": "min",
                "checkpoint.save_top_k": 1,
                "checkpoint.save_last": True,
                "checkpoint.filename": "best",
            }
        )

    def parse_arguments(self, parser: LightningArgumentParser, args: Any) -> None:
        """Parse, then check what Lightning would otherwise trip over with a traceback before
        hdril sees it: the seed's range and a checkpoint file it reads hyperparameters from."""
        super().parse_arguments(parser, args)
        subcommand = self.config.get("subcommand")
        cfg = self.config[subcommand] if subcommand else self.config
        seed = cfg.get("seed_everything")
        if isinstance(seed, int) and not isinstance(seed, bool) and not 0 <= seed <= MAX_SEED:
            raise HdrilError(f"--seed_everything must be between 0 and {MAX_SEED}, got {seed}")
        ckpt = cfg.get("ckpt_path")
        if ckpt and ckpt not in ("last", "best", "hpc", "registry"):
            read_checkpoint(ckpt)  # missing, truncated or foreign: one line
        trainer = cfg.get("trainer")
        _check_logger_packages(trainer.get("logger") if trainer else None, cfg.get("log_to"))

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except (ValueError, TypeError) as exc:
            found = _find_hdril_error(exc)
            if found is None:
                raise
            raise HdrilError(str(found)) from None

    # -- run directory ---------------------------------------------------------------------
    def _resolve_run(self, cfg: Any) -> tuple[Path, Path | None]:
        """(directory the loggers write to, checkpoint path or None) for this subcommand."""
        subcommand = self.subcommand
        ckpt = cfg.get("ckpt_path")
        task = self.datamodule.meta.task
        base = run_dirs.variant_root(cfg.run_root, task, variant_of(self.model))
        name = cfg.run_name or run_dirs.seed_name(cfg.seed_everything)
        ckpt_path: Path | None = None
        if ckpt in ("last", "best"):
            try:
                ckpt_path = run_dirs.find_checkpoint(base, name, ckpt)
            except HdrilError:
                if not (ckpt == "last" and subcommand == "fit"):
                    raise
                # Lightning's convention: "last" before the first fit starts one (set and forget).
                rank_zero_warn(f"--ckpt_path last: no checkpoint of {base / name} yet, starting")
        elif ckpt:
            ckpt_path = Path(ckpt)
            if not ckpt_path.is_file():
                raise HdrilError(f"--ckpt_path {ckpt}: no such checkpoint file")
        if ckpt_path is not None:
            read_checkpoint(ckpt_path)  # "last"/"best" resolved: truncated or foreign, one line
        if subcommand == "fit":
            if ckpt_path is not None:
                run_dir = run_dirs.run_of(ckpt_path)
            elif cfg.run_name and not _launched_externally() and run_dirs.is_taken(base / name):
                raise HdrilError(
                    f"run directory {base / name} exists: resume with --ckpt_path last, "
                    "or choose another --run_name"
                )
            else:
                run_dir = _free_dir(base, name)
            return run_dir, ckpt_path
        owner = run_dirs.run_of(ckpt_path) if ckpt_path is not None else base / name
        return _free_dir(owner, subcommand), ckpt_path

    def _loggers(self, cfg: Any, log_dir: Path) -> list[Logger]:
        task = self.datamodule.meta.task
        variant = variant_of(self.model)
        loggers: list[Logger] = []
        for kind in dict.fromkeys(cfg.log_to):
            if kind == "csv":
                loggers.append(CSVLogger(save_dir=log_dir.parent, name="", version=log_dir.name))
            elif kind == "tensorboard":
                loggers.append(
                    TensorBoardLogger(save_dir=log_dir.parent, name="", version=log_dir.name)
                )
            elif kind == "wandb":
                from lightning.pytorch.loggers import WandbLogger

                os.environ.setdefault("WANDB_MODE", "offline")
                loggers.append(
                    WandbLogger(
                        project="hdril",
                        group=task,
                        name=f"{task}/{variant}/{log_dir.name}",
                        tags=[task, variant, run_dirs.seed_name(cfg.seed_everything)],
                        save_dir=str(log_dir),
                        offline=os.environ["WANDB_MODE"] == "offline",
                    )
                )
        return loggers

    def _placed_loggers(self, configured: Any, cfg: Any, log_dir: Path) -> list[Logger]:
        """The ``trainer.logger`` list (e.g. ``-c conf/logger/tensorboard.yaml``), built again
        with the run directory filled in wherever the config leaves the location at its
        default, so every logger writes next to the run's checkpoints."""
        from jsonargparse import Namespace

        task = self.datamodule.meta.task
        variant = getattr(type(self.model), "variant", type(self.model).__name__.lower())
        specs = configured if isinstance(configured, list) else [configured]
        loggers: list[Logger] = []
        for spec in specs:
            if not isinstance(spec, Namespace | dict) or "class_path" not in spec:
                loggers.append(spec)  # already a Logger object (a programmatic default)
                continue
            cls = _import_logger(str(spec["class_path"]))
            init = spec.get("init_args") or {}
            init = dict(init.as_dict() if isinstance(init, Namespace) else init)
            extra = spec.get("dict_kwargs") or {}
            init |= dict(extra.as_dict() if isinstance(extra, Namespace) else extra)
            if issubclass(cls, CSVLogger | TensorBoardLogger):
                if init.get("save_dir") in (None, "", "."):
                    init["save_dir"] = str(log_dir.parent)
                    if init.get("name") in (None, "lightning_logs"):
                        init["name"] = ""
                    if init.get("version") is None:
                        init["version"] = log_dir.name
            elif cls.__name__ == "WandbLogger":
                os.environ.setdefault("WANDB_MODE", "offline")
                if init.get("save_dir") in (None, "", "."):  # "." is WandbLogger's default
                    init["save_dir"] = str(log_dir)
                init["project"] = init.get("project") or "hdril"
                init["name"] = init.get("name") or f"{task}/{variant}/{log_dir.name}"
                init.setdefault("group", task)
                init.setdefault("tags", [task, variant, f"seed{cfg.seed_everything}"])
            loggers.append(cls(**init))
        return loggers

    def after_fit(self) -> None:
        """Record how much training the fit did (``run_dirs.FIT_FILE``), so step counts are read
        off the run instead of a metrics column whose step is the one being run."""
        if self.trainer.is_global_zero:
            run_dirs.write_fit_summary(
                self.run_dir,
                optimiser_steps=int(self.trainer.global_step),
                epochs=int(self.trainer.current_epoch),
                interrupted=bool(self.trainer.interrupted),
            )

    def instantiate_trainer(self, **kwargs: Any) -> Trainer:
        cfg = self.config[self.subcommand]
        if _is_launched_child():
            run_dir = Path(os.environ[_RUN_DIR_ENV])
            ckpt = os.environ.get(_CKPT_ENV) or None
            ckpt_path = Path(ckpt) if ckpt else None
        else:
            run_dir, ckpt_path = self._resolve_run(cfg)
            os.environ[_RUN_DIR_ENV] = str(run_dir)
            os.environ[_CKPT_ENV] = str(ckpt_path or "")
            if self.subcommand == "fit" and ckpt_path is not None:
                kept = run_dirs.set_aside_metrics(run_dir)  # CSVLogger would delete it
                if kept is not None:
                    _renamed_metrics.append((kept, run_dir / run_dirs.METRICS_FILE))
        run_dir.mkdir(parents=True, exist_ok=True)
        if ckpt_path is not None:
            self.config_init[self.subcommand]["ckpt_path"] = str(ckpt_path)
        elif self.config_init[self.subcommand].get("ckpt_path") in ("last", "best"):
            self.config_init[self.subcommand]["ckpt_path"] = None  # nothing to resume yet
        checkpoint = self.config_init[self.subcommand].get("checkpoint")
        if isinstance(checkpoint, ModelCheckpoint) and checkpoint.dirpath is None:
            checkpoint.dirpath = str(
                (run_dir if self.subcommand == "fit" else run_dir.parent) / run_dirs.CHECKPOINTS
            )
        configured = cfg.trainer.get("logger")
        if configured is None:
            kwargs["logger"] = self._loggers(cfg, run_dir)
        elif configured is not False and configured is not True:
            kwargs["logger"] = self._placed_loggers(configured, cfg, run_dir)
        if cfg.trainer.get("default_root_dir") is None:
            kwargs["default_root_dir"] = str(run_dir)
        if self.subcommand == "predict":
            extra = kwargs.setdefault("callbacks", [])
            extra.append(PredictionWriter(run_dir / "predictions.pt"))
        self.run_dir = run_dir
        rank_zero_info(f"hdril: run directory {run_dir}")
        return super().instantiate_trainer(**kwargs)


_LOGGER_EXTRAS = {
    "WandbLogger": ("wandb", "wandb"),
    "TensorBoardLogger": ("tensorboard", "tensorboard"),
}


def _check_logger_packages(configured: Any, log_to: Any) -> None:
    """A logger whose package is an optional extra: one line saying which extra, up front."""
    import importlib.util

    names = [str(log) for log in (log_to or [])]
    specs = configured if isinstance(configured, list) else [configured]
    for spec in specs:
        if spec is not None and not isinstance(spec, bool) and "class_path" in spec:
            names.append(str(spec["class_path"]).rsplit(".", 1)[-1])
    for name in names:
        key = {"wandb": "WandbLogger", "tensorboard": "TensorBoardLogger"}.get(name, name)
        if key in _LOGGER_EXTRAS:
            module, extra = _LOGGER_EXTRAS[key]
            found = importlib.util.find_spec(module) is not None or (
                module == "tensorboard" and importlib.util.find_spec("tensorboardX") is not None
            )
            if not found:
                raise HdrilError(f"{key} needs {module}: pip install 'hdril[{extra}]'")


def _import_logger(class_path: str) -> type[Logger]:
    import importlib

    module_name, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError):
        raise HdrilError(f"trainer.logger: cannot import {class_path!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, Logger)):
        raise HdrilError(f"trainer.logger: {class_path!r} is not a Lightning logger")
    return cls


def cli_arguments(argv: list[str]) -> dict[str, Any]:
    """The LightningCLI arguments every hdril entry point uses, for ``argv``.

    One place, so ``main``, ``run_cli`` and tools that only parse a config (the sweep's config-key
    check) see exactly the same schema.
    """
    return {
        # Any LightningModule with a ``data`` init argument: dynamics models and the planner.
        "model_class": LightningModule,
        "datamodule_class": DemoDataModule,
        "subclass_mode_model": True,
        "seed_everything_default": 0,
        "save_config_kwargs": {"overwrite": True},
        "auto_configure_optimizers": False,
        "args": list(argv),
        "parser_class": HdrilArgumentParser,
        "parser_kwargs": {"prog": "hdril"},
    }


def run_cli(argv: list[str], callbacks: list[Callback] | None = None) -> HdrilCLI:
    """Run one ``fit|validate|test|predict`` in this process and return the finished CLI.

    For programs that drive training themselves (the Optuna sweep): unlike ``main`` every error
    propagates, and the returned CLI has ``run_dir``, ``trainer`` and ``model``. ``callbacks``,
    after ``StepLimitValidation``, are added to the configured ones through LightningCLI's
    ``trainer_defaults`` (objects such as a pruning callback bound to a live trial cannot be
    written in a config file).
    """
    # LightningCLI warns when ``args`` and ``sys.argv`` both hold arguments, which is always the
    # case when a caller hands its own argv over.
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
    kwargs = cli_arguments(argv)
    kwargs["trainer_defaults"] = {"callbacks": [StepLimitValidation(), *(callbacks or [])]}
    return HdrilCLI(**kwargs)


SIGTERM_STATUS = 128 + 15  # the shell's status of a process ended by SIGTERM


def main(argv: list[str]) -> int:
    """Run ``fit|validate|test|predict`` with LightningCLI; returns the exit status.

    Problems with the user's input (bad config values, missing files) print one
    ``hdril: error: ...`` line and return 2; argument-parsing errors are reported by the parser.
    """
    _renamed_metrics.clear()
    try:
        run_cli(list(argv), callbacks=[FiniteGuard()])
    except SIGTERMException:
        # Lightning stops a fit on SIGTERM by raising SystemExit with no code, which would
        # read as success: a job scheduler's pre-emption, or a kill, must not mark the run done.
        print(
            "hdril: error: stopped by SIGTERM before the fit ended; the same command with "
            "--ckpt_path last resumes it from its last checkpoint, if it wrote one",
            file=sys.stderr,
        )
        return SIGTERM_STATUS
    except SystemExit as exc:
        code = exc.code
        status = code if isinstance(code, int) else (0 if code is None else 2)
        if status:
            _restore_metrics()
        return status
    except HdrilError as exc:
        _restore_metrics()
        print(f"hdril: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if "Error(s) in loading state_dict" not in str(exc):
            raise
        _restore_metrics()
        first = str(exc).splitlines()[1:2] or [""]
        print(
            "hdril: error: the checkpoint does not fit the configured model (a different class "
            "or size?); pass the run's own config, -c <run>/config.yaml, with --ckpt_path. "
            f"{first[0].strip()}",
            file=sys.stderr,
        )
        return 2
    return 0


def _restore_metrics() -> None:
    """Undo a failed resume's rename of ``metrics.csv`` unless the new run wrote its own."""
    while _renamed_metrics:
        kept, original = _renamed_metrics.pop()
        if kept.is_file() and not original.exists():
            kept.rename(original)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
