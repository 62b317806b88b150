"""POST /session: the status page's reads (EventSource, <img>) without a script-readable token.

Browsers cannot set headers on ``EventSource`` or ``<img>`` requests, so with
``STC_PROTECT_READS`` those GETs need the token as a cookie. The page sends the token once
in the ``Authorization`` header and this route sets it as an ``HttpOnly``,
``SameSite=Strict`` cookie: scripts on the page (or injected into it) cannot read it back,
and it is never kept in ``localStorage``. The cookie authorises reads only.
"""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from stc_service.api.errors import error_responses
from stc_service.api.security import TOKEN_COOKIE
from stc_service.api.state import SettingsDep, WriteAuth

router = APIRouter(tags=["service"])


@router.post(
    "/session",
    status_code=status.HTTP_204_NO_CONTENT,
    response_class=Response,
    dependencies=[WriteAuth],
    responses=error_responses(401, 403),
    summary="Set the read cookie of the status page from the Bearer token (HttpOnly)",
)
def start_session(settings: SettingsDep) -> Response:
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    if settings.api_token is not None:
        response.set_cookie(
            TOKEN_COOKIE,
            settings.api_token.get_secret_value(),
            httponly=True,
            samesite="strict",
            path="/",
        )
    return response
