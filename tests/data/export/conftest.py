"""The rows both export formats are written from, read once per module from the session file."""

from __future__ import annotations

from pathlib import Path

import pytest

from hdril.data.export.demos import ExportDemo, ExportInfo, read_export

VAL_FRACTION = 0.25  # of the 8 session demos, 2 go to the valid split


@pytest.fixture(scope="module")
def source(table_lift_train: Path) -> tuple[ExportInfo, list[ExportDemo]]:
    """The 8 session demos as the format-free export reads them (2 of them valid)."""
    info, demos = read_export(table_lift_train, val_fraction=VAL_FRACTION, split_seed=0)
    return info, list(demos)
