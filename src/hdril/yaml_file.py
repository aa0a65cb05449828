"""Reading a user's YAML file: one wording for its two failures, whoever reads it.

Configs, search spaces, recipes and overlays are all hand-edited YAML; a missing file, a syntax
error or a binary file given by mistake should each end in one line naming the file and the
option it came from, never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hdril.errors import HdrilError


def read_yaml(path: Path, where: str, missing: str = "no such file") -> Any:
    """The document at ``path``; ``HdrilError("<where>: <missing>")`` when there is no such file,
    ``"<where>: invalid YAML (...)"`` when it does not parse (or is not text)."""
    import yaml

    if not path.is_file():
        raise HdrilError(f"{where}: {missing}")
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise HdrilError(f"{where}: invalid YAML ({exc})") from None
