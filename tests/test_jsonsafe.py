"""Strict JSON: non-finite numbers become null, everything else survives unchanged."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hdril.jsonsafe import dumps, finite_or_none, number_or_nan, write_json


def strict_load(text: str):
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}"))


def test_non_finite_numbers_become_null_at_any_depth() -> None:
    value = {"a": math.nan, "b": [1.5, math.inf, (-math.inf, 2)], "c": {"d": np.float32("nan")}}
    assert strict_load(dumps(value)) == {"a": None, "b": [1.5, None, [None, 2]], "c": {"d": None}}


def test_numpy_values_become_plain_numbers() -> None:
    value = {"x": np.arange(3), "y": np.float64(0.25), "z": np.array([np.nan, 1.0]), "b": True}
    assert finite_or_none(value) == {"x": [0, 1, 2], "y": 0.25, "z": [None, 1.0], "b": True}


def test_write_json_is_atomic_and_strict(tmp_path: Path) -> None:
    path = write_json(tmp_path / "e.json", {"mean": [math.nan, 1.0]})
    assert strict_load(path.read_text()) == {"mean": [None, 1.0]}
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert strict_load(path.read_text()) == {"mean": [None, 1.0]}  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["e.json"]


def test_null_reads_back_as_nan() -> None:
    assert math.isnan(number_or_nan(None)) and number_or_nan(2) == 2.0
