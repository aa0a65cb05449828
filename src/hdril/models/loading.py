"""Load any hdril checkpoint without knowing its class in advance.

Evaluation, reports and sweeps are handed checkpoint files; the class that wrote one is stored in
it (``hdril_class``, written by :class:`CheckpointClassMixin`), so callers never have to repeat
the variant. Checkpoints from before that field fall back to the ``model.class_path`` of the
run's ``config.yaml`` next to the ``checkpoints/`` folder.

That stored name comes from the file, so it is checked before anything is imported: only
classes in hdril's own modules load, plus those a user names explicitly (``--allow-class`` of
``hdril evaluate`` / ``hdril report``, or the ``HDRIL_ALLOW_CLASS`` environment variable, a
comma-separated list of class paths or ``package.module.*`` prefixes). A crafted checkpoint can
therefore not make hdril import an arbitrary installed module.
"""

from __future__ import annotations

import importlib
import os
import re
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import lightning as L
import torch

from hdril.errors import HdrilError
from hdril.run_dirs import CONFIG_FILE, config_class_path, run_of

CLASS_KEY = "hdril_class"
ALLOW_ENV = "HDRIL_ALLOW_CLASS"
_CLASS_PATH = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+")
_allowed: set[str] = set()


def allow_classes(patterns: Iterable[str]) -> None:
    """Also load checkpoints of these classes (``pkg.mod.Class``) or modules (``pkg.mod.*``)."""
    for pattern in patterns:
        pattern = pattern.strip()
        bare = pattern.removesuffix(".*")
        if not _CLASS_PATH.fullmatch(bare) and not (pattern.endswith(".*") and bare.isidentifier()):
            raise HdrilError(
                f"--allow-class {pattern!r}: expected a class path like mypkg.models.MyModel "
                "or a module prefix like mypkg.models.*"
            )
        _allowed.add(pattern)


def _allowed_patterns() -> set[str]:
    from_env = {p.strip() for p in os.environ.get(ALLOW_ENV, "").split(",") if p.strip()}
    return _allowed | from_env


def is_allowed(class_path: str) -> bool:
    """Whether a stored class name may be imported: hdril's own, or explicitly allowed."""
    if not _CLASS_PATH.fullmatch(class_path):
        return False
    if class_path.startswith("hdril."):
        return True
    for pattern in _allowed_patterns():
        if pattern.endswith(".*"):
            if class_path.startswith(pattern[:-1]):
                return True
        elif class_path == pattern:
            return True
    return False


class CheckpointClassMixin:
    """Writes the LightningModule's import path into every checkpoint it saves."""

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        cls = type(self)
        checkpoint[CLASS_KEY] = f"{cls.__module__}.{cls.__qualname__}"


def _import(class_path: str, source: Path) -> type[L.LightningModule]:
    if not isinstance(class_path, str) or not is_allowed(class_path):
        raise HdrilError(
            f"{source}: names model class {str(class_path)[:200]!r}, which is not one of "
            f"hdril's; refusing to import it (allow your own with --allow-class CLASS or "
            f"{ALLOW_ENV}=CLASS if you trust the file)"
        )
    module_name, _, name = class_path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError):
        message = f"{source}: names class {class_path!r}, which cannot be imported"
        raise HdrilError(message) from None
    if not (isinstance(cls, type) and issubclass(cls, L.LightningModule)):
        raise HdrilError(f"{source}: names {class_path!r}, which is not a LightningModule")
    return cls


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint's contents (tensors only: ``weights_only``), or a one-line ``HdrilError``
    for a missing, truncated or foreign file."""
    path = Path(path)
    if not path.is_file():
        kind = "a directory, not a checkpoint file" if path.is_dir() else "no such checkpoint file"
        raise HdrilError(f"{path}: {kind}")
    if not zipfile.is_zipfile(path):  # torch.save's format; torch's own message misleads here
        raise HdrilError(f"{path}: not a readable checkpoint (truncated, or not a torch file)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        why = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise HdrilError(f"{path}: not a readable checkpoint ({why})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise HdrilError(f"{path}: not a Lightning checkpoint (no state_dict)")
    return ckpt


def checkpoint_class(path: str | Path) -> type[L.LightningModule]:
    """The class that wrote checkpoint ``path``."""
    path = Path(path)
    ckpt = read_checkpoint(path)
    class_path = ckpt.get(CLASS_KEY)
    source = path
    if not class_path:
        class_path, source = config_class_path(run_of(path)), run_of(path) / CONFIG_FILE
    if not class_path:
        raise HdrilError(
            f"{path}: the checkpoint does not say which model wrote it and no config.yaml "
            "with model.class_path lies beside its run"
        )
    return _import(class_path, source)


def load_checkpoint(path: str | Path) -> L.LightningModule:
    """The model of checkpoint ``path``, on the CPU, in eval mode."""
    cls = checkpoint_class(path)
    try:
        model = cls.load_from_checkpoint(Path(path), map_location="cpu", weights_only=True)
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise HdrilError(f"{path}: cannot restore {cls.__name__} from it ({reason})") from None
    model.eval()
    return model
