"""The gate in front of /v1: the optional API key, then the request body size limit.

Pure ASGI, outside FastAPI's routing, so that a request without the key is refused before its
body is read or parsed, and an oversized body is refused before it reaches a handler. A body
without a Content-Length (chunked) is read here up to the limit and handed on as read.
"""
from __future__ import annotations

import hmac
import re

from .errors import error_body

# A refused body up to this size is read and dropped before the 413 (see _drain); a larger one
# is answered at once and the connection closed.
DRAIN_LIMIT = 256 * 2 ** 20
# ASCII digits only: str.isdigit() also takes '²' and other digits int() refuses.
_LENGTH = re.compile(r"^[0-9]{1,19}$")


class RequestGuard:
    """``api_key``: when set, /v1 requests need ``Authorization: Bearer KEY`` or ``X-API-Key: KEY``.
    ``limits``: (method, path) -> body limit in bytes for the routes that take large bodies;
    every other /v1 body is held to ``default_limit``."""

    def __init__(self, app, api_key: str | None, default_limit: int, limits: dict[tuple[str, str], int]):
        self.app, self.default_limit, self.limits = app, default_limit, limits
        self.api_key = api_key.encode() if api_key else None

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or not (scope["path"] == "/v1" or scope["path"].startswith("/v1/")):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        if self.api_key is not None and not self._authorised(headers):
            return await _reply(send, 401, error_body("unauthorized", "missing or wrong API key: send "
                                                      "'Authorization: Bearer KEY' or 'X-API-Key: KEY'"),
                                [(b"www-authenticate", b"Bearer")])
        limit = self.limits.get((scope["method"], scope["path"].rstrip("/")), self.default_limit)
        length = headers.get("content-length")
        if length is not None:
            if not _LENGTH.match(length.strip()):
                return await _reply(send, 400, error_body("bad_request", "Content-Length is not a number"))
            if int(length) > limit:
                if int(length) <= DRAIN_LIMIT:
                    await _drain(receive)
                return await _too_large(send, limit)
            return await self.app(scope, receive, send)
        if scope["method"] in ("GET", "HEAD", "DELETE", "OPTIONS"):
            return await self.app(scope, receive, send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > limit:
                if message.get("more_body"):
                    await _drain(receive, DRAIN_LIMIT - size)
                return await _too_large(send, limit)
            if not message.get("more_body"):
                break
        body, sent = b"".join(chunks), False

        async def replay():
            nonlocal sent
            if sent:
                return await receive()  # after the body, only a disconnect can come
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}

        return await self.app(scope, replay, send)

    def _authorised(self, headers: dict[str, str]) -> bool:
        given = headers.get("x-api-key")
        auth = headers.get("authorization", "")
        if given is None and auth[:7].lower() == "bearer ":
            given = auth[7:].strip()
        return given is not None and hmac.compare_digest(given.encode("latin-1"), self.api_key)


async def _drain(receive, budget: int = DRAIN_LIMIT) -> None:
    """Read and drop the rest of a refused body: a client still sending it would otherwise see
    the connection reset instead of the 413."""
    while budget > 0:
        message = await receive()
        if message["type"] != "http.request" or not message.get("more_body"):
            return
        budget -= len(message.get("body", b""))


async def _too_large(send, limit: int) -> None:
    await _reply(send, 413, error_body("payload_too_large", f"request body over the limit of {limit} bytes "
                                       f"({limit / 2 ** 20:g} MiB)"))


async def _reply(send, status: int, body: bytes, headers: list[tuple[bytes, bytes]] = ()) -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *headers]})
    await send({"type": "http.response.body", "body": body})

