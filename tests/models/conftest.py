"""Fixtures for model tests: a data spec from the real fixture file, synthetic files."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.models.synthetic import write_synthetic


@pytest.fixture(scope="session")
def synthetic_short(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Table-lift-like layout (3 entities) but 3 primitives of 4 ticks: cheap to unroll."""
    return write_synthetic(
        tmp_path_factory.mktemp("synthetic") / "short.h5",
        objects=("table",),
        primitive_ticks=(4, 4, 4),
        primitive_phases=(0, 0, 0),
        phase_names=("all",),
        demos=4,
    )


ORDERS = ((0, 2, 3), (0, 1, 2, 3))  # primitive 1 skipped by half of the demos


@pytest.fixture(scope="session")
def two_orders(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 primitives (4, 3, 4, 4 ticks), 8 demos alternating between two orders (12, 15 ticks)."""
    return write_synthetic(
        tmp_path_factory.mktemp("orders") / "orders.h5",
        objects=("table",),
        primitive_ticks=(4, 3, 4, 4),
        primitive_phases=(0, 0, 1, 1),
        phase_names=("reach", "carry"),
        demos=8,
        primitive_sequences=ORDERS,
    )
