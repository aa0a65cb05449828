"""A checkpoint written without a Trainer: a model's weights under chosen hyperparameters, as
Lightning's loader reads them, so a test can stand in for a checkpoint of another version."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import torch


def save_bare_checkpoint(
    model: L.LightningModule, path: Path, hparams: dict[str, Any] | None = None
) -> Path:
    """``model``'s state dict under ``hparams`` (default: its own) at ``path``."""
    torch.save(
        {
            "state_dict": model.state_dict(),
            "hyper_parameters": dict(model.hparams) if hparams is None else hparams,
            "pytorch-lightning_version": L.__version__,
        },
        path,
    )
    return path
