"""Fixtures for sweep tests: tiny search spaces over real configs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]

# Trials small enough for the default tier: a real fit of a real config, a few batches.
TINY_TRIAL: dict[str, Any] = {
    "model.init_args.encoder_fc_layers": 1,
    "model.init_args.decoder_fc_layers": 1,
    "data.batch_size": 4,
    "trainer.max_epochs": 2,
    "trainer.limit_train_batches": 2,
    "trainer.limit_val_batches": 1,
    "trainer.num_sanity_val_steps": 0,
    "trainer.log_every_n_steps": 1,
    "checkpoint.save_last": False,
}


@pytest.fixture
def write_space(
    tmp_path: Path, table_lift_train: Path, table_lift_test: Path
) -> Callable[..., Path]:
    """Write a space over ``conf/table_lift/<base>.yaml`` with tiny trials on the fixture data."""

    def write(
        params: dict[str, Any] | None = None,
        base: str = "gru_gru",
        name: str = "space",
        **fields: Any,
    ) -> Path:
        trial_args = {
            **TINY_TRIAL,
            "data.train_path": str(table_lift_train),
            "data.test_path": str(table_lift_test),
            **fields.pop("trial_args", {}),
        }
        space = {
            "base": str(ROOT / f"conf/table_lift/{base}.yaml"),
            "metric": "val/err_cm/all",
            "sampler": {"name": "tpe", "seed": 0, "n_startup_trials": 2},
            "pruner": {"name": "median", "n_startup_trials": 2, "n_warmup_steps": 0},
            "trial_args": trial_args,
            "params": params
            or {
                "model.init_args.hidden_size": {"type": "int", "low": 8, "high": 16},
                "model.init_args.encoder_lr": {
                    "type": "float",
                    "low": 1.0e-4,
                    "high": 1.0e-2,
                    "log": True,
                },
            },
            **fields,
        }
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(space, sort_keys=False))
        return path

    return write
