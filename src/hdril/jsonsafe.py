"""Strict JSON for every file hdril writes: a non-finite number becomes ``null``.

Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which no strict parser (browsers,
``jq``, most languages) accepts; an evaluation whose primitive had no ticks, or a rate of zero
trials, must still give a file every tool can read. Readers map ``null`` back to NaN where a
number is expected (:func:`number_or_nan`).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def finite_or_none(value: Any) -> Any:
    """A copy of ``value`` with NaN/inf floats as None, tuples as lists, numpy scalars and
    arrays as plain Python values."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays, torch tensors
    if callable(tolist):
        return finite_or_none(tolist())
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` that never writes NaN or Infinity (raises on anything else unencodable)."""
    return json.dumps(finite_or_none(value), allow_nan=False, **kwargs)


def write_json(path: str | Path, value: Any, *, indent: int | None = 2, **kwargs: Any) -> Path:
    """Write ``value`` as strict JSON; written beside ``path`` and moved over it, so a failure
    (a full disk) leaves the previous file, never half a new one."""
    path = Path(path)
    text = dumps(value, indent=indent, **kwargs) + "\n"
    with tempfile.NamedTemporaryFile(
        "w", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False
    ) as handle:
        scratch = Path(handle.name)
    try:
        scratch.write_text(text)
        os.replace(scratch, path)
    finally:
        scratch.unlink(missing_ok=True)
    return path


def number_or_nan(value: Any) -> float:
    """A number read back from such a file: ``null`` is NaN."""
    return math.nan if value is None else float(value)
