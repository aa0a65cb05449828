"""Output paths checked before any work starts, so a mistyped ``--out`` costs seconds, not hours.

A command that simulates or trains for minutes and only then finds it cannot write its result
has wasted the work; worse, an image writer that opens its output first can truncate a file it
was never meant to touch. Every ``--out`` goes through :func:`check_output_path` first.
"""

from __future__ import annotations

import argparse
import errno
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from hdril.errors import HdrilError


def path_arg(text: str) -> str:
    """argparse type of a path option: an empty string is a mistake, not the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty path")
    return text


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _probe_writable(directory: Path, option: str, path: Path) -> None:
    """Create and delete a scratch file in ``directory``: the only test a read-only or
    pseudo file system (``/proc``, ``/sys``) cannot fool, even for root."""
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".hdril-probe-"):
            pass
    except OSError as exc:
        reason = exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))
        raise HdrilError(f"{option} {path}: cannot write in {directory} ({reason})") from None


def check_output_path(
    path: str | Path,
    option: str = "--out",
    *,
    overwrite: bool = False,
    suffixes: Sequence[str] | None = None,
    directory: bool = False,
) -> Path:
    """Raise ``HdrilError`` unless ``path`` can be written as a file (or, with ``directory``, a
    folder). ``overwrite`` allows an existing file; ``suffixes`` lists accepted extensions."""
    if str(path).strip() == "":
        raise HdrilError(f"{option} is empty; give a path")
    path = Path(path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        got = f"'{path.suffix}'" if path.suffix else "no extension"
        raise HdrilError(f"{option} {path}: {got}; expected one of {', '.join(suffixes)}")
    if directory:
        if path.exists() and not path.is_dir():
            raise HdrilError(f"{option} {path} exists and is not a directory")
    else:
        if path.is_dir():
            raise HdrilError(f"{option} {path} is a directory; give a file path")
        if path.exists() and not overwrite:
            raise HdrilError(f"{option} {path} already exists; choose another path")
    existing = _nearest_existing(path if directory else path.parent)
    if not existing.is_dir():
        raise HdrilError(f"{option} {path}: {existing} is a file, not a directory")
    _probe_writable(existing, option, path)
    if path.exists() and not directory and not os.access(path, os.W_OK):
        raise HdrilError(f"{option} {path}: not writable")
    return path
