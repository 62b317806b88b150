"""Documented responses: every failure is a 4xx JSON ``{"detail": ...}`` in OpenAPI, and
the routes that answer with a picture say so in one way."""

from __future__ import annotations

from typing import Any

from stc_service.api.schemas import ErrorResponse, ValidationErrorResponse


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    descriptions = {
        401: "No API token was sent.",
        403: "The API token is wrong.",
        404: "No such resource.",
        409: "Conflicts with the current state (a capture is running, ...).",
        413: "The upload is larger than the limit.",
        415: "The upload is not a tar or zip archive.",
        422: "The request is not valid; the detail says why.",
        429: "Busy with the same kind of request; retry after the Retry-After seconds.",
    }
    return {
        c: {
            "model": ValidationErrorResponse if c == 422 else ErrorResponse,
            "description": descriptions[c],
        }
        for c in codes
    }


def png_responses(
    *codes: int, headers: dict[str, Any] | None = None
) -> dict[int | str, dict[str, Any]]:
    """A PNG body (with ``headers``: header name -> its OpenAPI description object), and the
    error responses ``codes``."""
    ok: dict[str, Any] = {
        "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}
    }
    if headers:
        ok["headers"] = headers
    return {200: ok, **error_responses(*codes)}


WRITE_ERRORS = (401, 403)
