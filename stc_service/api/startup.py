"""Checks before the service starts, each failing with one line: what, where, and the fix.

:func:`check_startup` runs in the lifespan (any way the app is served) and in
:func:`stc_service.api.app.serve` before uvicorn starts, where a :class:`StartupError` is
printed as one line with exit status 2 instead of a traceback.
"""

from __future__ import annotations

import ipaddress
import tempfile
from pathlib import Path

from sqlalchemy.exc import SQLAlchemyError

from drivers.config import RigConfigError, load_rig
from stc_service.settings import Settings

LOOPBACK_NAMES = frozenset({"localhost", "ip6-localhost"})


class StartupError(RuntimeError):
    """The service cannot start; the message is one line with the path and the fix."""


def is_loopback(host: str) -> bool:
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_exposure(settings: Settings) -> None:
    """No token on an address other machines can reach: refuse, unless told explicitly."""
    if settings.api_token is not None or is_loopback(settings.host):
        return
    if settings.allow_open_bind:
        return
    raise StartupError(
        f"refusing to serve on {settings.host}:{settings.port} without an API token: anyone "
        "on the network could drive the rig; set STC_API_TOKEN, or serve on 127.0.0.1 "
        "(--host 127.0.0.1), or set STC_ALLOW_OPEN_BIND=true if the network is yours alone"
    )


def _check_writable_dir(folder: Path, what: str) -> None:
    if folder.exists() and not folder.is_dir():
        raise StartupError(
            f"{what} {folder} is a file, not a folder; move it away or set STC_DATA_DIR "
            "to another folder"
        )
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise StartupError(
            f"{what} {folder} is not writable ({exc.strerror or exc}); fix its permissions "
            "or free space, or set STC_DATA_DIR to a writable folder"
        ) from None


def check_data_dir(data_dir: Path) -> None:
    _check_writable_dir(data_dir, "the data directory")
    for sub in ("sequences", "tmp"):
        _check_writable_dir(data_dir / sub, f"the data directory's {sub}/ folder")


def check_database(database_url: str) -> None:
    from stc_service.store.database import DatabaseSchemaError, make_engine

    try:
        engine = make_engine(database_url)
        with engine.connect() as connection:
            connection.exec_driver_sql("SELECT count(*) FROM sequences")
        engine.dispose()
    except (SQLAlchemyError, DatabaseSchemaError) as exc:
        reason = str(getattr(exc, "orig", None) or exc).splitlines()[0]
        raise StartupError(
            f"the database {database_url} cannot be opened ({reason}); move the file aside "
            "to start a new one (the sequences' files stay), or set STC_DATABASE_URL"
        ) from None


def check_rig(settings: Settings) -> None:
    try:
        load_rig(settings.rig, settings.render_scale)
    except (RigConfigError, OSError) as exc:
        what = str(exc) if str(settings.rig) in str(exc) else f"rig config {settings.rig}: {exc}"
        raise StartupError(
            f"{what}; fix the file or choose another (STC_RIG, --rig)".replace("\n", " ")
        ) from None


def check_startup(settings: Settings) -> None:
    """Every check, cheapest first; raise :class:`StartupError` at the first failure."""
    check_exposure(settings)
    check_data_dir(settings.data_dir)
    check_database(settings.database_url)
    check_rig(settings)
