"""The peer frameworks' interpreters: a missing one skips its tests, or fails them in CI."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def peer_interpreter(python: Path, make_target: str) -> Path:
    """``python`` if its venv is built; else skip, or fail where ``HDRIL_REQUIRE_PEERS`` is set
    (CI builds every peer venv, so a missing one there is a broken build, not a choice)."""
    if python.exists():
        return python
    message = f"{python} missing: build it with `make {make_target}`"
    if os.environ.get("HDRIL_REQUIRE_PEERS"):
        pytest.fail(message)
    pytest.skip(message)
