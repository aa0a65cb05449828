"""Optional parts of hdril (pip extras): a missing one is a one-line install hint.

wandb, the PostgreSQL driver, optuna-dashboard and tensorboard are heavy and only some users
want them, so they are extras (``hdril[wandb]``, ``[postgres]``, ``[dashboard]``,
``[tensorboard]``, ``[all]``); ``make install`` installs them all.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from hdril.errors import HdrilError


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise ``HdrilError`` naming the extra that provides it."""
    if importlib.util.find_spec(module.split(".")[0]) is None:
        raise HdrilError(f"{purpose} needs {module}: pip install 'hdril[{extra}]'")
    return importlib.import_module(module)
