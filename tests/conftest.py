"""Shared fixtures: tiny real datasets, generated once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from hdril.data.generate import GenerateRequest, GeneratorSpec, generate


def make_dataset(out: Path, task: str, split: str, demos: int, seed: int = 0) -> Path:
    request = GenerateRequest(GeneratorSpec(task), split=split, demos=demos, out=out, seed=seed)
    generate(request)
    return out


@pytest.fixture(scope="session")
def table_lift_train(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 real table-lift demos (train split, seed 0)."""
    out = tmp_path_factory.mktemp("table_lift") / "train.h5"
    return make_dataset(out, "table_lift", "train", 8)


@pytest.fixture(scope="session")
def table_lift_test(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 real table-lift demos (test split, seed 0)."""
    out = tmp_path_factory.mktemp("table_lift") / "test.h5"
    return make_dataset(out, "table_lift", "test", 4)
