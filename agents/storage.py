"""The Optuna study storage of ``pdr-tune`` and ``pdr-sweep``: one SQLAlchemy database for every worker.

:func:`open_storage` connects to ``--storage`` (an SQLite file on one machine, a
PostgreSQL URL across machines) and checks it at once: a URL that is not a database
URL, an unknown dialect, a missing driver or a server that does not answer within
:data:`CONNECT_TIMEOUT` seconds is a :class:`StorageError` naming the URL with its
password masked (:func:`shown_url`), never a hang or a traceback. Running trials send
heartbeats, so that the trial of a worker that died is found (``2 x heartbeat`` s).
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path
from typing import Any

import optuna

from pdr_gym.errors import PDRError

__all__ = ["StorageError", "open_storage", "shown_url", "CONNECT_TIMEOUT"]

#: Seconds to wait for a database server before giving up (PostgreSQL, MySQL).
CONNECT_TIMEOUT = 5


class StorageError(PDRError):
    """The ``--storage`` URL is not usable: malformed, unknown dialect, missing driver, unreachable server."""


def _pick_postgres_driver(url: Any) -> Any:
    """``postgresql://`` without a driver: the one that is installed (SQLAlchemy 2.1 defaults to psycopg 3)."""
    import importlib.util

    if url.drivername != "postgresql":
        return url
    for module, driver in (("psycopg", "postgresql+psycopg"), ("psycopg2", "postgresql+psycopg2")):
        if importlib.util.find_spec(module) is not None:
            return url.set(drivername=driver)
    return url


def open_storage(url: str, heartbeat: int | None = 60) -> optuna.storages.RDBStorage:
    """An Optuna RDB storage for ``url``, connected and checked, or :class:`StorageError` at once.

    ``heartbeat`` (s): running trials send a heartbeat; one silent for ``2 x heartbeat`` s is
    marked FAIL (its worker died). ``None`` disables it.
    """
    from sqlalchemy import exc as sa_exc
    from sqlalchemy.engine import make_url

    try:
        parsed = make_url(url)
    except (sa_exc.ArgumentError, ValueError) as exc:
        raise StorageError(f"storage {url!r} is not a database URL ({exc}); expected e.g. sqlite:///study.db "
                           f"or postgresql://user:password@host:5432/dbname") from None
    shown = parsed.render_as_string(hide_password=True)
    parsed = _pick_postgres_driver(parsed)
    backend = parsed.get_backend_name()
    connect_args: dict[str, Any] = {}
    if backend == "sqlite":
        connect_args["timeout"] = 60  # wait for another worker's write lock instead of "database is locked"
        db = parsed.database
        if db and db != ":memory:" and not Path(db).parent.is_dir():
            raise StorageError(f"storage {shown}: folder {str(Path(db).parent)!r} of the SQLite file does not exist")
    elif backend in ("postgresql", "mysql", "mariadb") and "connect_timeout" not in parsed.query:
        connect_args["connect_timeout"] = CONNECT_TIMEOUT
    kwargs: dict[str, Any] = {"engine_kwargs": {"connect_args": connect_args}}
    if heartbeat:
        kwargs.update(heartbeat_interval=int(heartbeat), grace_period=2 * int(heartbeat))
    try:
        for attempt in range(5):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # heartbeat_interval
                    return optuna.storages.RDBStorage(parsed.render_as_string(hide_password=False), **kwargs)
            except sa_exc.DBAPIError as exc:
                # workers that start together on an empty database race to create Optuna's tables and
                # to insert its schema version: the loser finds them there on the next try
                if attempt == 4 or not (isinstance(exc, sa_exc.IntegrityError) or "already exists" in str(exc)):
                    raise
                time.sleep(0.5 + attempt)
        raise AssertionError("not reached")
    except sa_exc.NoSuchModuleError:
        raise StorageError(f"storage {shown}: unknown database dialect or driver {parsed.drivername!r} "
                           f"(sqlite, postgresql, mysql, ... are SQLAlchemy's)") from None
    except ImportError as exc:
        missing = getattr(exc.__cause__, "name", None) or exc
        hint = " (pip install 'psycopg[binary]')" if backend == "postgresql" else ""
        raise StorageError(f"storage {shown}: the database driver is not installed: {missing}{hint}") from None
    except sa_exc.OperationalError as exc:
        detail = str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)
        raise StorageError(f"storage {shown}: cannot connect to the database: {detail}") from None
    except sa_exc.DBAPIError as exc:
        detail = str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)
        raise StorageError(f"storage {shown}: the database refused Optuna's tables: {type(exc).__name__}: {detail}") from None
    except (sa_exc.SQLAlchemyError, RuntimeError, ValueError) as exc:  # e.g. another Optuna's schema version
        raise StorageError(f"storage {shown}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None


def shown_url(url: str) -> str:
    """``url`` with the password masked (for messages and files)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - only for display
        return re.sub(r"://([^:/@]*):[^@]*@", r"://\1:***@", url)
