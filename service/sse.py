"""A job's events as a server-sent event stream, woken by one shared watcher of the store.

Each event goes out as ``id: SEQ`` / ``event: TYPE`` / ``data: JSON``; the SEQ is the job's event
sequence number, so a client that reconnects with ``Last-Event-ID: SEQ`` gets exactly the events
after it. The stream sends a comment every ``KEEPALIVE_S`` so that idle connections stay open, and
ends after the job's terminal event (or when the job is deleted).

Idle streams cost nothing per stream: they wait on an asyncio event. One ``EventHub`` per server
watches the store for them: every ``POLL_S``, while any stream waits, it reads SQLite's
``PRAGMA data_version`` (which changes when another connection commits: a worker's progress, a
cancel), and only when it changed asks for the newest event of every watched job in one query,
waking the streams whose job has news. A stream that meets an error mid-way (the store gone)
sends an ``error`` event with the error body and ends; its client reconnects with Last-Event-ID.

``StreamSlots`` bounds the streams open at once, in total and per client address (a server has
one API key, which names no client): beyond, a 429.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import sqlite3
import threading
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

from starlette.responses import StreamingResponse

from .errors import describe, error_body, request_id
from .models import TERMINAL, Event
from .store import JobStore
from .views import event_view

POLL_S = 0.25
KEEPALIVE_S = 15.0
RETRY_MS = 1000
log = logging.getLogger("primo.service")


def format_event(event: Event) -> bytes:
    return f"id: {event.seq}\nevent: {event.type}\ndata: {event.model_dump_json()}\n\n".encode()


class EventHub:
    """Wakes waiting streams when their job has a new event (or is gone): one poller for all."""

    def __init__(self, db_path: str | Path, poll_s: float = POLL_S):
        self.db_path, self.poll_s = Path(db_path), poll_s
        self._waiting: dict[str, list[tuple[int, asyncio.Event]]] = {}
        self._latest: dict[str, int | None] = {}  # watched job -> its newest seq (None: no events)
        self._new: set[str] = set()  # jobs not looked up since their first stream began waiting
        self._task: asyncio.Task | None = None
        self._conn: sqlite3.Connection | None = None
        self._version: int | None = None

    async def wait(self, job_id: str, after: int, timeout: float) -> bool:
        """Until ``job_id`` has an event after seq ``after`` or is gone (True), or ``timeout`` seconds (False)."""
        latest = self._latest.get(job_id, after)
        if latest is None or latest > after:
            return True
        woken = asyncio.Event()
        entry = (after, woken)
        self._waiting.setdefault(job_id, []).append(entry)
        self._new.add(job_id)
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._watch())
        try:
            await asyncio.wait_for(woken.wait(), max(0.0, timeout))
            return True
        except asyncio.TimeoutError:
            return False
        finally:
            waiting = self._waiting.get(job_id, [])
            waiting.remove(entry)
            if not waiting:
                self._waiting.pop(job_id, None)
                self._latest.pop(job_id, None)
                self._new.discard(job_id)

    async def _watch(self) -> None:
        while self._waiting:
            try:
                version = await asyncio.to_thread(self._data_version)
                if version != self._version or self._new:
                    self._version, jobs = version, list(self._waiting)
                    self._new.clear()
                    latest = await asyncio.to_thread(self._latest_seqs, jobs)
                    for job_id in jobs:
                        self._latest[job_id] = latest.get(job_id)
                        for after, woken in self._waiting.get(job_id, []):
                            if latest.get(job_id) is None or latest[job_id] > after:
                                woken.set()
                await asyncio.sleep(self.poll_s)
            except Exception as e:
                # The store is unreadable: wake every stream so that each tells its client, then wait.
                log.warning("event hub: watching the store failed: %s", describe(e))
                self._close()
                for entries in list(self._waiting.values()):
                    for _, woken in entries:
                        woken.set()
                await asyncio.sleep(max(1.0, self.poll_s))
        self._close()

    def _connection(self) -> sqlite3.Connection:
        if self._conn is None:
            # Opened by this thread-hopping poller only, one call at a time.
            self._conn = sqlite3.connect(self.db_path, timeout=5, isolation_level=None, check_same_thread=False)
        return self._conn

    def _data_version(self) -> int:
        return self._connection().execute("PRAGMA data_version").fetchone()[0]

    def _latest_seqs(self, jobs: list[str]) -> dict[str, int]:
        latest = {}
        for i in range(0, len(jobs), 500):
            chunk = jobs[i:i + 500]
            latest.update(self._connection().execute(
                f"SELECT job_id, MAX(seq) FROM events WHERE job_id IN ({', '.join('?' * len(chunk))}) "
                "GROUP BY job_id", chunk).fetchall())
        return latest

    def _close(self) -> None:
        if self._conn is not None:
            with contextlib.suppress(sqlite3.Error):
                self._conn.close()
            self._conn, self._version = None, None

    async def aclose(self) -> None:
        if self._task is not None and not self._task.done():
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        self._close()


class StreamSlots:
    """How many streams are open, in total and per client; ``acquire`` refuses beyond the bounds."""

    def __init__(self, total: int, per_client: int):
        self.total, self.per_client = total, per_client
        self._open: dict[str, int] = {}
        self._lock = threading.Lock()

    def acquire(self, client: str) -> str | None:
        """None when a slot was taken (release it later), else why not."""
        with self._lock:
            if sum(self._open.values()) >= self.total:
                return f"the server has {self.total} event streams open, its limit"
            if self._open.get(client, 0) >= self.per_client:
                return f"this client has {self.per_client} event streams open, the limit per client"
            self._open[client] = self._open.get(client, 0) + 1
            return None

    def release(self, client: str) -> None:
        with self._lock:
            self._open[client] -= 1
            if not self._open[client]:
                del self._open[client]

    def count(self) -> int:
        with self._lock:
            return sum(self._open.values())


class EventStreamResponse(StreamingResponse):
    """A streaming response that runs ``release`` once it is over, however it ends (the client
    gone before the first byte included)."""

    def __init__(self, content, release: Callable[[], None], **kwargs):
        super().__init__(content, media_type="text/event-stream", **kwargs)
        self._release = release

    async def __call__(self, scope, receive, send):
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._release()


async def job_events(store: JobStore, hub: EventHub, job_id: str, after: int) -> AsyncIterator[bytes]:
    """The SSE byte stream of ``job_id``'s events after seq ``after``."""
    rid = request_id.get()
    yield f"retry: {RETRY_MS}\n\n".encode()
    last_sent = time.monotonic()
    try:
        while True:
            # The job's status is read before its events: a terminal status seen here means its
            # terminal event is in the read that follows.
            job = await asyncio.to_thread(store.get_job, job_id)
            rows = await asyncio.to_thread(store.events, job_id, after, 500)
            for row in rows:
                yield format_event(event_view(row))
                after = row["seq"]
                if row["type"] in TERMINAL:
                    return
            if rows:
                last_sent = time.monotonic()
                continue
            if job is None or job["status"] in TERMINAL:
                return
            if not await hub.wait(job_id, after, KEEPALIVE_S - (time.monotonic() - last_sent)):
                yield b": keepalive\n\n"
                last_sent = time.monotonic()
    except Exception as e:
        # The answer has begun: an error event in place of a status, then the end (the client
        # reconnects with Last-Event-ID after `retry`).
        log.error("request %s: the event stream of %s failed: %s", rid, job_id, describe(e), exc_info=e)
        body = error_body("unavailable", f"the event stream failed (request {rid}); reconnect with Last-Event-ID")
        yield b"event: error\ndata: " + body + b"\n\n"
