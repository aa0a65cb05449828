"""Load any hdril checkpoint without knowing its class in advance.

Evaluation, reports and sweeps are handed checkpoint files; the class that wrote one is stored in
it (``hdril_class``, written by :class:`CheckpointClassMixin`), so callers never have to repeat
the variant. Checkpoints from before that field fall back to the ``model.class_path`` of the
run's ``config.yaml`` next to the ``checkpoints/`` folder.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import lightning as L
import torch

from hdril.errors import HdrilError
from hdril.run_dirs import config_class_path, run_of

CLASS_KEY = "hdril_class"


class CheckpointClassMixin:
    """Writes the LightningModule's import path into every checkpoint it saves."""

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        cls = type(self)
        checkpoint[CLASS_KEY] = f"{cls.__module__}.{cls.__qualname__}"


def _import(class_path: str) -> type[L.LightningModule]:
    module_name, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError):
        message = f"checkpoint names class {class_path!r}, which cannot be imported"
        raise HdrilError(message) from None
    if not (isinstance(cls, type) and issubclass(cls, L.LightningModule)):
        raise HdrilError(f"checkpoint names {class_path!r}, which is not a LightningModule")
    return cls


def checkpoint_class(path: str | Path) -> type[L.LightningModule]:
    """The class that wrote checkpoint ``path``."""
    path = Path(path)
    if not path.is_file():
        raise HdrilError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        why = f"{type(exc).__name__}: {exc}"
        raise HdrilError(f"{path}: not a readable checkpoint ({why})") from None
    class_path = ckpt.get(CLASS_KEY) if isinstance(ckpt, dict) else None
    class_path = class_path or config_class_path(run_of(path))
    if not class_path:
        raise HdrilError(
            f"{path}: the checkpoint does not say which model wrote it and no config.yaml "
            "with model.class_path lies beside its run"
        )
    return _import(class_path)


def load_checkpoint(path: str | Path) -> L.LightningModule:
    """The model of checkpoint ``path``, on the CPU, in eval mode."""
    cls = checkpoint_class(path)
    model = cls.load_from_checkpoint(Path(path), map_location="cpu", weights_only=True)
    model.eval()
    return model
