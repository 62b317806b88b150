"""Engine and session factory; SQLite by default, any SQLAlchemy URL (PostgreSQL) works.

The schema is kept by Alembic (``migrations/``): opening a database upgrades it to the head
revision. A database made by the release before migrations (its tables, no
``alembic_version``) is first stamped with the baseline revision, which created those tables.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.util import CommandError
from sqlalchemy import Connection, Engine, create_engine, event, inspect
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
BASELINE_REVISION = "0001_baseline"
"""The schema of the release before migrations (``migrations/versions/0001_baseline.py``)."""


class DatabaseSchemaError(RuntimeError):
    """The database's schema is not one this release can migrate (e.g. a newer release's)."""


def make_engine(url: str) -> Engine:
    """Create the engine and bring the schema to the head revision (idempotent)."""
    is_sqlite = url.startswith("sqlite")
    connect_args: dict[str, Any] = {"check_same_thread": False, "timeout": 30} if is_sqlite else {}
    engine = create_engine(url, connect_args=connect_args)
    if is_sqlite:
        event.listen(engine, "connect", _sqlite_pragmas)
    with engine.begin() as connection:
        migrate(connection)
    return engine


def alembic_config(connection: Connection) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = connection
    return config


def migrate(connection: Connection) -> None:
    """Stamp a pre-migrations database with the baseline, then ``upgrade head``."""
    config = alembic_config(connection)
    tables = set(inspect(connection).get_table_names())
    try:
        if "alembic_version" not in tables and "sequences" in tables:
            command.stamp(config, BASELINE_REVISION)
        command.upgrade(config, "head")
    except CommandError as exc:
        raise DatabaseSchemaError(
            f"its schema cannot be upgraded by this release ({exc}); a newer release made it?"
        ) from None


def current_revision(connection: Connection) -> str | None:
    """The revision in ``alembic_version`` (None for a database without one)."""
    from alembic.runtime.migration import MigrationContext

    return MigrationContext.configure(connection).get_current_revision()


def head_revision() -> str:
    from alembic.script import ScriptDirectory

    head = ScriptDirectory(str(MIGRATIONS)).get_current_head()
    assert head is not None, "the migrations folder has no revision"
    return head


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    # WAL: readers (the API) never block the writer (the capture thread), and a commit
    # survives a SIGKILL of the process.
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)
