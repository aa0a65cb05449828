"""Fixtures of the control tests: small real datasets of both tasks, loaded once per session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from hdril.data.reader import DemoArrays, DemoDataset
from hdril.data.schema import DatasetMeta
from tests.conftest import make_dataset


@dataclass
class Demos:
    meta: DatasetMeta
    arrays: DemoArrays


def _load(path: Path) -> Demos:
    dataset = DemoDataset(path)
    return Demos(dataset.meta, dataset.load())


@pytest.fixture(scope="session")
def table_lift_demos(table_lift_train: Path) -> Demos:
    """The 8 table-lift train demos of the shared fixture."""
    return _load(table_lift_train)


@pytest.fixture(scope="session")
def peg_demos(tmp_path_factory: pytest.TempPathFactory) -> Demos:
    """3 real peg-in-hole demos (test split, seed 0)."""
    out = tmp_path_factory.mktemp("peg_in_hole") / "test.h5"
    return _load(make_dataset(out, "peg_in_hole", "test", 3))
