"""The request guard: what every request passes before any route reads its body.

For writes (POST, PUT, PATCH, DELETE), in this order:

1. **Same origin only.** A browser marks a request another site makes it send
   (``Sec-Fetch-Site: cross-site`` / ``same-site``, or an ``Origin`` that is not this
   service's): refused with 403, token or not, so a web page a studio PC opens cannot drive
   the rig.
2. **The token**, when one is configured, checked before a byte of the body is read.
3. **A JSON or binary body.** The content types a page can send without the browser asking
   first (``text/plain``, forms) are refused with 415: JSON for the JSON routes, an archive
   type for ``POST /sequences``.
4. **A size cap per route**: the declared ``Content-Length`` is checked up front, and the
   bytes are counted as they arrive (chunked bodies too); over the cap is a 413.

Every response also carries the security headers of :data:`SECURITY_HEADERS` (a CSP that
allows no inline script and no framing, ``nosniff``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from urllib.parse import urlsplit

from fastapi import HTTPException, status
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from stc_service.api.security import bearer_token, check_token

WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
JSON_TYPES = frozenset({"application/json"})
ARCHIVE_TYPES = frozenset(
    {
        "application/octet-stream",
        "application/x-tar",
        "application/gzip",
        "application/x-gzip",
        "application/x-bzip2",
        "application/x-xz",
        "application/zip",
        "application/x-zip-compressed",
    }
)
JSON_BODY_LIMIT = 64 * 1024
"""The largest JSON body of any route (a capture request is a few hundred bytes)."""

SECURITY_HEADERS: tuple[tuple[bytes, bytes], ...] = (
    (
        b"content-security-policy",
        b"default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        b"connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
        b"frame-ancestors 'none'",
    ),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-resource-policy", b"same-origin"),
)


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope["headers"]:
        if key == name:
            return str(value.decode("latin-1"))
    return None


def cross_origin_reason(scope: Scope) -> str | None:
    """Why a write comes from another site, or None when it does not."""
    fetch_site = (_header(scope, b"sec-fetch-site") or "").lower()
    if fetch_site in ("cross-site", "same-site"):
        return f"Sec-Fetch-Site: {fetch_site}"
    origin = _header(scope, b"origin")
    if origin is None:
        return None  # not sent by a browser (curl, httpx, the CLI), or a same-origin GET
    host = (_header(scope, b"host") or "").lower()
    parts = urlsplit(origin.strip().lower())
    if origin.strip().lower() == "null" or parts.netloc != host or not host:
        return f"Origin {origin[:100]!r} is not this service ({host[:100]!r})"
    return None


def _media_type(scope: Scope) -> str:
    value = _header(scope, b"content-type") or ""
    return value.split(";", 1)[0].strip().lower()


def _has_body(scope: Scope) -> bool:
    length = _header(scope, b"content-length")
    if length is not None:
        return length.strip() not in ("", "0")
    return _header(scope, b"transfer-encoding") is not None


def _error(status_code: int, detail: str, headers: dict[str, str] | None = None) -> HTTPException:
    return HTTPException(status_code, detail, headers=headers)


class RequestGuard:
    """ASGI middleware: the checks of the module docstring, then the security headers.

    expected_token : the configured API token (None: no token, so only the origin, content
        type and size checks apply); read per request, so tests can change settings.
    upload_limit : the byte cap of ``POST /sequences`` (``STC_MAX_UPLOAD_MB``).
    """

    def __init__(
        self,
        app: ASGIApp,
        expected_token: Callable[[], str | None],
        upload_limit: Callable[[], int],
    ) -> None:
        self.app = app
        self.expected_token = expected_token
        self.upload_limit = upload_limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in SECURITY_HEADERS if k not in present]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        if scope["method"] not in WRITE_METHODS:
            await self.app(scope, receive, send_with_headers)
            return
        try:
            limit = self._check_write(scope)
        except HTTPException as exc:
            await self._reply(exc, send_with_headers)
            return
        received = 0

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise _too_large(limit)
            return message

        await self.app(scope, counting_receive, send_with_headers)

    def _check_write(self, scope: Scope) -> int:
        """Origin, token, content type and declared size; returns the body cap in bytes."""
        reason = cross_origin_reason(scope)
        if reason is not None:
            raise _error(
                status.HTTP_403_FORBIDDEN,
                f"cross-origin writes are refused ({reason}); use the status page of this "
                "service, or a client that is not a browser",
            )
        presented = bearer_token(_header(scope, b"authorization"))
        check_token(self.expected_token(), presented)
        is_upload = scope["method"] == "POST" and scope["path"].rstrip("/") == "/sequences"
        limit = self.upload_limit() if is_upload else JSON_BODY_LIMIT
        if _has_body(scope):
            allowed = ARCHIVE_TYPES if is_upload else JSON_TYPES
            media = _media_type(scope)
            if media not in allowed:
                raise _error(
                    status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
                    f"Content-Type {media[:80] or '(none)'!r} is not accepted here; send "
                    + (
                        "the archive as application/octet-stream"
                        if is_upload
                        else "a JSON body with Content-Type: application/json"
                    ),
                )
        declared = _header(scope, b"content-length")
        if declared is not None and declared.strip().isdigit() and int(declared) > limit:
            raise _too_large(limit)
        return limit

    @staticmethod
    async def _reply(exc: HTTPException, send: Send) -> None:
        body = json.dumps({"detail": exc.detail}).encode("utf-8")
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode("ascii")),
            (b"connection", b"close"),  # the unread body is not waited for
        ]
        headers += [(k.lower().encode(), v.encode()) for k, v in (exc.headers or {}).items()]
        await send({"type": "http.response.start", "status": exc.status_code, "headers": headers})
        await send({"type": "http.response.body", "body": body})


def _too_large(limit: int) -> HTTPException:
    what = (
        f"{limit / 2**20:.0f} MiB (STC_MAX_UPLOAD_MB)"
        if limit > JSON_BODY_LIMIT
        else (f"{limit // 1024} KiB")
    )
    return _error(
        status.HTTP_413_CONTENT_TOO_LARGE, f"the request body is larger than the limit of {what}"
    )
