"""Error responses that stay small, valid JSON and free of server paths.

* 422s list pydantic's reasons without echoing large inputs: each ``input`` is cut to
  :data:`ECHO_LIMIT` characters (and a NaN or a byte string becomes its short ``repr``, so
  the response is always valid JSON).
* Every ``detail`` has the data directory's absolute path taken out: a path inside a
  sequence is shown relative to the sequence, any other one relative to the data directory.
* A storage failure (read-only or full disk, ``tmp`` not a folder) is a 507 with the reason,
  not a 500.
"""

from __future__ import annotations

import errno
import logging
import math
from pathlib import Path
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from stc_service.store.redact import PathRedactor

log = logging.getLogger(__name__)

ECHO_LIMIT = 120
"""The most characters of a rejected input a 422 repeats."""


def _short(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, bool | int | float) or value is None:
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**53:
            return str(value)[:ECHO_LIMIT]
        return value
    if isinstance(value, str):
        return value if len(value) <= ECHO_LIMIT else value[:ECHO_LIMIT] + "…"
    text = repr(value)
    return text if len(text) <= ECHO_LIMIT else text[:ECHO_LIMIT] + "…"


def compact_errors(errors: Any) -> list[dict[str, Any]]:
    """Pydantic's error list with short, JSON-safe inputs and no ``ctx`` objects."""
    out = []
    for error in list(errors)[:20]:
        item: dict[str, Any] = {
            "type": str(error.get("type", "")),
            "loc": [_short(part) for part in error.get("loc", ())],
            "msg": _short(str(error.get("msg", ""))),
        }
        if "input" in error:
            item["input"] = _short(error["input"])
        out.append(item)
    return out


def is_storage_error(exc: OSError) -> bool:
    return exc.errno in (
        errno.EACCES,
        errno.EPERM,
        errno.EROFS,
        errno.ENOSPC,
        errno.EDQUOT,
        errno.ENOTDIR,
        errno.EEXIST,
        errno.EISDIR,
        errno.ENAMETOOLONG,
    )


def install_error_handlers(app: FastAPI, data_dir: Path) -> PathRedactor:
    redact = PathRedactor(data_dir)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": compact_errors(exc.errors())}, status_code=422)

    @app.exception_handler(HTTPException)
    async def _http(_: Request, exc: HTTPException) -> JSONResponse:
        detail = redact(exc.detail) if isinstance(exc.detail, str) else exc.detail
        return JSONResponse({"detail": detail}, exc.status_code, headers=exc.headers)

    @app.exception_handler(OSError)
    async def _storage(request: Request, exc: OSError) -> JSONResponse:
        if not is_storage_error(exc):
            raise exc
        log.error("storage failure on %s %s: %s", request.method, request.url.path, exc)
        where = redact(str(exc.filename)) if exc.filename else "the data directory"
        return JSONResponse(
            {
                "detail": f"the service cannot write its data ({where}: "
                f"{exc.strerror or exc}); free disk space or fix the permissions of the "
                "data directory (STC_DATA_DIR)"
            },
            status_code=507,
        )

    return redact
