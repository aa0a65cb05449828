"""Training runs: ``hdril fit / validate / test / predict``, LightningCLI over the dataset
DataModule and the models, with run directories, resumption and loggers set up the same way
every time.

A run directory is ``<run_root>/<task>/<variant>/<run_name>`` (``run_name`` defaults to
``seed<seed>``, suffixed ``-2``, ``-3``... when that is taken; the layout is
``hdril.run_dirs``'s). ``fit`` writes there the resolved
``config.yaml``, ``checkpoints/best.ckpt`` and ``checkpoints/last.ckpt``, ``hparams.yaml`` and
``metrics.csv`` (plus TensorBoard events or an offline wandb run with ``--log_to``).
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
from typing import Any, Literal

import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter, Callback, ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
from lightning.pytorch.utilities.rank_zero import rank_zero_info, rank_zero_warn

from hdril import run_dirs
from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models.catalog import variant_of

LogTo = Literal["csv", "tensorboard", "wandb"]
_RUN_DIR_ENV = "HDRIL_RUN_DIR"
_CKPT_ENV = "HDRIL_CKPT_PATH"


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
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults(
            {
                "checkpoint.monitor": "val/err_cm/all",
                "checkpoint.mode": "min",
                "checkpoint.save_top_k": 1,
                "checkpoint.save_last": True,
                "checkpoint.filename": "best",
            }
        )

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
                run_dirs.set_aside_metrics(run_dir)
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
        if cfg.trainer.get("logger") is None:
            kwargs["logger"] = self._loggers(cfg, run_dir)
        if cfg.trainer.get("default_root_dir") is None:
            kwargs["default_root_dir"] = str(run_dir)
        if self.subcommand == "predict":
            extra = kwargs.setdefault("callbacks", [])
            extra.append(PredictionWriter(run_dir / "predictions.pt"))
        self.run_dir = run_dir
        rank_zero_info(f"hdril: run directory {run_dir}")
        return super().instantiate_trainer(**kwargs)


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
    }


def run_cli(argv: list[str], callbacks: list[Callback] | None = None) -> HdrilCLI:
    """Run one ``fit|validate|test|predict`` in this process and return the finished CLI.

    For programs that drive training themselves (the Optuna sweep): unlike ``main`` every error
    propagates, and the returned CLI has ``run_dir``, ``trainer`` and ``model``. ``callbacks`` are
    added to the configured ones through LightningCLI's ``trainer_defaults`` (objects such as a
    pruning callback bound to a live trial cannot be written in a config file).
    """
    # LightningCLI warns when ``args`` and ``sys.argv`` both hold arguments, which is always the
    # case when a caller hands its own argv over.
    warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
    kwargs = cli_arguments(argv)
    if callbacks:
        kwargs["trainer_defaults"] = {"callbacks": list(callbacks)}
    return HdrilCLI(**kwargs)


def main(argv: list[str]) -> int:
    """Run ``fit|validate|test|predict`` with LightningCLI; returns the exit status.

    Problems with the user's input (bad config values, missing files) print one
    ``hdril: error: ...`` line and return 2; argument-parsing errors are reported by the parser.
    """
    try:
        run_cli(list(argv))
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    except HdrilError as exc:
        print(f"hdril: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if "Error(s) in loading state_dict" not in str(exc):
            raise
        first = str(exc).splitlines()[1:2] or [""]
        print(
            "hdril: error: the checkpoint does not fit the configured model (a different class "
            "or size?); pass the run's own config, -c <run>/config.yaml, with --ckpt_path. "
            f"{first[0].strip()}",
            file=sys.stderr,
        )
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
