"""Every failure of the API as one body, ``{"error": {code, message, field}}``, and the one place
that turns an unexpected exception into it.

``ApiError`` is an answer a route chooses (a 4xx naming the field at fault, a 409, a 429).
``ErrorBoundary`` is the outermost ASGI middleware: it gives every request an id (the client's
``X-Request-ID`` when it is a sane token, else a new one), returns it in the ``X-Request-ID``
header of every answer, and catches whatever a route or middleware raised: a store or data dir
that cannot be read or written right now (SQLite "unable to open database file", "database is
locked", a read-only or full disk, EACCES) is the server's passing fault, 503 with Retry-After;
anything else is a bug, 500 ``internal_error``. Both are logged with the request id and the
traceback, and the body carries the id so that a report can be matched with the log; neither
body holds a path or a traceback.
"""
from __future__ import annotations

import contextvars
import errno
import logging
import re
import secrets
import sqlite3

from .models import ErrorDetail, ErrorResponse

log = logging.getLogger("primo.service")
REQUEST_ID_HEADER = "X-Request-ID"
# A client's own request id is kept when it looks like one (no spaces, no control characters).
_CLIENT_ID = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
# Seconds a client told 503 waits before it tries again.
UNAVAILABLE_RETRY_S = 5
#: OS errors that a moment, an operator or free space can mend: the request may succeed later.
TRANSIENT_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EIO,
                              errno.EAGAIN, errno.EBUSY, errno.EMFILE, errno.ENFILE})
request_id: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")


class ApiError(Exception):
    """An error answer: HTTP ``status`` with an ErrorResponse body."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None, headers: dict | None = None):
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.headers = status, code, message, field, headers


def error_body(code: str, message: str, field: str | None = None) -> bytes:
    return ErrorResponse(error=ErrorDetail(code=code, message=message, field=field)).model_dump_json().encode()


def is_transient(e: BaseException) -> bool:
    """Whether ``e`` is a storage failure that may pass (the same operation can succeed later):
    SQLite's operational errors (locked, unable to open, read-only, disk full, I/O) and OS
    errors of TRANSIENT_ERRNOS. A malformed database or a bug is not."""
    if isinstance(e, sqlite3.OperationalError):
        return True
    return isinstance(e, OSError) and e.errno in TRANSIENT_ERRNOS


def describe(e: BaseException) -> str:
    """``e`` in a line for a log or a job's error: the OS error's path and reason when it has them."""
    if isinstance(e, OSError) and e.filename is not None:
        target = f"{e.filename} -> {e.filename2}" if e.filename2 is not None else str(e.filename)
        return f"{target}: {e.strerror or type(e).__name__} ({errno.errorcode.get(e.errno, e.errno)})"
    return f"{type(e).__name__}: {e}"


def job_failure(e: Exception, field_error: type) -> tuple[str, str]:
    """(code, message) of a job that failed with ``e`` (not a transient storage error: those are
    retried). ``field_error``: the trainer's FieldError, a bad request naming its field."""
    if isinstance(e, field_error):
        return "invalid_request", f"{e.field}: {e.message}"
    if isinstance(e, (ValueError, FloatingPointError, OSError)):
        return "training_failed", describe(e) if isinstance(e, OSError) else str(e)
    return "internal_error", f"{type(e).__name__}: {e}"  # a bug, not the request


def unexpected_error(e: BaseException, rid: str) -> tuple[int, bytes, list[tuple[bytes, bytes]]]:
    """(status, body, extra headers) of the answer to an exception no route handled."""
    if is_transient(e):
        log.error("request %s: storage unavailable: %s", rid, describe(e), exc_info=e)
        return 503, error_body("unavailable", "the server cannot use its data dir right now (storage "
                               f"unavailable); try again later (request {rid})"), \
            [(b"retry-after", str(UNAVAILABLE_RETRY_S).encode())]
    log.error("request %s: unexpected %s", rid, describe(e), exc_info=e)
    return 500, error_body("internal_error", f"an internal error; the server's log has it under request {rid}"), []


class ErrorBoundary:
    """Outermost middleware: the request id, and the one handler of unexpected exceptions."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        given = next((v.decode("latin-1") for k, v in scope["headers"] if k == b"x-request-id"), "")
        rid = given if _CLIENT_ID.match(given) else secrets.token_hex(8)
        token = request_id.set(rid)
        started = False

        async def send_with_id(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                message = {**message, "headers": [*message.get("headers", []),
                                                  (REQUEST_ID_HEADER.lower().encode(), rid.encode())]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as e:
            if started:
                # Headers are out (a stream or a file mid-way): nothing to answer with but the end.
                log.error("request %s: failed after its answer began: %s", rid, describe(e), exc_info=e)
                return
            status, body, headers = unexpected_error(e, rid)
            await send_with_id({"type": "http.response.start", "status": status,
                                "headers": [(b"content-type", b"application/json"),
                                            (b"content-length", str(len(body)).encode()), *headers]})
            await send_with_id({"type": "http.response.body", "body": body})
        finally:
            request_id.reset(token)
