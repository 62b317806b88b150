"""Bearer-token checks: required for POST and DELETE, optional for GET (``protect_reads``).

The token is compared in constant time and never logged or echoed. Browsers cannot set
headers on ``EventSource`` or ``<img>`` requests, so GETs also accept the token from the
``stc_token`` cookie (SameSite=Strict, set by the status page); writes accept only the
header, which keeps them safe from cross-site requests.
"""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request, status

TOKEN_COOKIE = "stc_token"


def bearer_token(header: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header value, or None."""
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        return None
    return value.strip()


def check_token(expected: str | None, presented: str | None) -> None:
    """Raise 401 when no token was presented, 403 when it is wrong; pass when none is set."""
    if expected is None:
        return
    if presented is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "an API token is required: send 'Authorization: Bearer <token>' (STC_API_TOKEN)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not hmac.compare_digest(presented.encode("utf-8"), expected.encode("utf-8")):
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the API token is not valid")


def read_token(request: Request) -> str | None:
    return (
        bearer_token(request.headers.get("authorization"))
        or request.cookies.get(TOKEN_COOKIE)
        or None
    )
