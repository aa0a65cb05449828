"""Where a study lives: SQLite by default, Optuna's journal file, or any SQLAlchemy database.

``--storage`` takes

* a SQLAlchemy URL: ``sqlite:///runs/sweeps/optuna.db`` (the default, no server),
  ``postgresql+psycopg://user:password@host:5432/db``, ``mysql+pymysql://...``;
* a file path: ``*.db`` / ``*.sqlite`` / ``*.sqlite3`` is SQLite, ``*.log`` / ``*.journal`` is
  Optuna's journal file (append-only, no locking trouble on a local disk).

Database storages get Optuna's heartbeat: a worker that dies without a word (killed, machine
lost) leaves a RUNNING trial that the next worker to start a trial marks FAIL, so the trial
budget is not held by ghosts. Journal files have no heartbeat in Optuna; there such a trial stays
RUNNING (``hdril sweep summary`` shows it) and still counts towards ``--trials``.

A bare ``postgresql://`` URL means the psycopg2 driver to SQLAlchemy; hdril depends on psycopg
(version 3), so such a URL is read as ``postgresql+psycopg://`` when psycopg2 is not installed.
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path
from typing import Any

from hdril.errors import HdrilError

DEFAULT_STORAGE_FILE = "sweeps/optuna.db"  # under the run root
HEARTBEAT_INTERVAL_S = 20
GRACE_PERIOD_S = 60  # a RUNNING trial silent this long belongs to a dead worker
_SQLITE_SUFFIXES = (".db", ".sqlite", ".sqlite3")
_JOURNAL_SUFFIXES = (".log", ".journal")


def default_storage(run_root: str | Path = "runs") -> str:
    """The storage used when ``--storage`` is not given: a SQLite file under the run root."""
    return f"sqlite:///{Path(run_root) / DEFAULT_STORAGE_FILE}"


def normalize_url(text: str) -> str:
    """A ``--storage`` value as a SQLAlchemy URL, or ``journal:<path>`` for a journal file."""
    text = text.strip()
    if not text:
        raise HdrilError("--storage is empty; give a URL or a .db/.log file")
    if text.startswith("journal:"):
        return text  # already normalised: the path itself may contain anything
    if "://" not in text:
        path = Path(text)
        if path.suffix in _SQLITE_SUFFIXES:
            return f"sqlite:///{path}"
        if path.suffix in _JOURNAL_SUFFIXES:
            return f"journal:{path}"
        raise HdrilError(
            f"--storage {text}: not a URL (e.g. sqlite:///runs/sweeps/optuna.db, "
            "postgresql+psycopg://user:pass@host/db) nor a .db/.sqlite or .log/.journal file"
        )
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    try:
        url = make_url(text)
    except ArgumentError as exc:
        raise HdrilError(f"--storage: not a valid database URL ({exc})") from None
    if url.get_backend_name() == "sqlite":
        if not url.database or url.database == ":memory:":
            raise HdrilError(
                f"--storage {text}: an in-memory SQLite database is private to one process and "
                "lost at exit; give a file, e.g. sqlite:///runs/sweeps/optuna.db"
            )
        # Kept as text: rendering would percent-encode a non-ASCII path, which then names
        # another file in every check that reads the URL back as a path.
        return f"sqlite:///{url.database}"
    if url.drivername == "postgresql" and importlib.util.find_spec("psycopg2") is None:
        url = url.set(drivername="postgresql+psycopg")
    try:
        dialect = url.get_dialect()
    except NoSuchModuleError:
        raise HdrilError(
            f"--storage: unknown database kind {url.drivername!r} (SQLAlchemy has no such "
            "dialect); e.g. sqlite:///FILE.db or postgresql+psycopg://user:pass@host/db"
        ) from None
    try:
        dialect.import_dbapi()
    except ImportError as exc:
        hint = " (pip install 'hdril[postgres]')" if url.get_backend_name() == "postgresql" else ""
        raise HdrilError(
            f"--storage: the {url.drivername} driver is not installed "
            f"({getattr(exc, 'name', None) or exc}){hint}"
        ) from None
    return url.render_as_string(hide_password=False)


def storage_file(url: str) -> Path | None:
    """The local file behind a normalised SQLite or journal URL (None for a server)."""
    if url.startswith("journal:"):
        return Path(url.removeprefix("journal:"))
    if url.startswith("sqlite:///"):
        return Path(url.removeprefix("sqlite:///"))
    return None


def describe(url: str) -> str:
    """The URL for messages and logs: passwords hidden."""
    if url.startswith("journal:") or "://" not in url:
        return url
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return "<storage URL>"


def open_storage(text: str, heartbeat: bool = True) -> Any:
    """An Optuna storage for ``--storage``; a clear ``HdrilError`` if it cannot be reached.

    SQLite files (and their folder) are created on first use. Every worker process opens its own.
    """
    import optuna

    url = normalize_url(text)
    shown = describe(url)
    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        path = Path(url.removeprefix("journal:"))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            return JournalStorage(JournalFileBackend(str(path)))
        except OSError as exc:
            raise HdrilError(f"--storage {shown}: cannot open the journal file ({exc})") from None
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import SQLAlchemyError

    parsed = make_url(url)
    engine_kwargs: dict[str, Any] = {}
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            try:
                Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise HdrilError(f"--storage {shown}: cannot use this database ({exc})") from None
        # Several worker processes write one file: wait for the lock instead of failing.
        engine_kwargs["connect_args"] = {"timeout": 60}
    elif parsed.get_backend_name() == "postgresql":
        engine_kwargs["pool_pre_ping"] = True  # survive a server restart between trials
        engine_kwargs["connect_args"] = {"connect_timeout": 10}
    kwargs: dict[str, Any] = {"engine_kwargs": engine_kwargs}
    if heartbeat:
        kwargs |= {"heartbeat_interval": HEARTBEAT_INTERVAL_S, "grace_period": GRACE_PERIOD_S}
    try:
        with warnings.catch_warnings():
            # The heartbeat is marked experimental; it has been stable since Optuna 2.
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, **kwargs)
    except ModuleNotFoundError as exc:
        raise HdrilError(
            f"--storage {shown}: the database driver is not installed ({exc.name}); "
            "PostgreSQL URLs work as postgresql+psycopg://"
        ) from None
    except (SQLAlchemyError, ValueError, OSError, RuntimeError) as exc:
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        raise HdrilError(f"--storage {shown}: cannot use this database ({reason})") from None
