"""Where the experiment configs (``conf/``) and search spaces (``sweeps/``) are found.

In a checkout they are the repository's own folders, edited in place. An installed wheel carries
copies inside the package (``hdril/_shipped/``), so ``hdril reproduce`` and the sweeps work from
any directory. Order of precedence: an explicit ``--conf-dir`` (or ``HDRIL_CONF_DIR``), then
``conf/`` in the working directory (a user's own copy, as the README's commands assume), then the
checkout this code runs from, then the installed copy.
"""

from __future__ import annotations

import os
from pathlib import Path

from hdril.errors import HdrilError

CONF_ENV = "HDRIL_CONF_DIR"
_PACKAGE = Path(__file__).resolve().parent
_CHECKOUT = _PACKAGE.parent.parent  # src/hdril -> the repository root, in a checkout


def _candidates(name: str) -> list[Path]:
    found = [Path(name)]
    if (_CHECKOUT / "pyproject.toml").is_file():
        found.append(_CHECKOUT / name)
    found.append(_PACKAGE / "_shipped" / name)
    return found


def shipped_dir(name: str, override: str | Path | None = None) -> Path:
    """The ``conf`` or ``sweeps`` folder to use (see the module docstring for the order)."""
    if name not in ("conf", "sweeps"):
        raise ValueError(f"unknown resource folder {name!r}")
    explicit = override if override is not None else os.environ.get(CONF_ENV) or None
    if explicit is not None:
        root = Path(explicit)
        # --conf-dir names the conf folder itself; sweeps are looked for beside it.
        chosen = root if name == "conf" else root.parent / "sweeps"
        if name == "conf" and not root.is_dir():
            raise HdrilError(f"--conf-dir {root}: no such directory")
        if chosen.is_dir():
            return chosen
    for candidate in _candidates(name):
        if candidate.is_dir():
            return candidate
    raise HdrilError(
        f"no {name}/ folder found (not in the working directory, the checkout or the installed "
        "package); reinstall hdril or pass --conf-dir"
    )


def conf_dir(override: str | Path | None = None) -> Path:
    return shipped_dir("conf", override)


def resolve_shipped(path: str | Path) -> Path:
    """``path`` as given if it exists; else, for ``conf/...`` or ``sweeps/...``, the same file in
    the folder :func:`shipped_dir` finds (so spaces naming ``conf/<task>/x.yaml`` work anywhere).
    """
    path = Path(path)
    if path.exists() or path.is_absolute() or not path.parts:
        return path
    head, *rest = path.parts
    if head not in ("conf", "sweeps") or not rest:
        return path
    try:
        candidate = shipped_dir(head).joinpath(*rest)
    except HdrilError:
        return path
    return candidate if candidate.exists() else path
