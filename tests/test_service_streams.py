"""Event streams against a live server (uvicorn in a thread, no workers): woken by the shared
hub when a worker's event lands, bounded per client and in total (429 with the error body), and
ended with an error event, not cut, when the store fails mid-stream."""
import contextlib
import json
import socket
import sqlite3
import threading
import time

import httpx
import pytest
import uvicorn
from service_helpers import free_port

from service import sse
from service.app import create_app
from service.config import Settings
from service.store import JobStore


@pytest.fixture
def live(tmp_path):
    """(base url, store, job id): a server with at most 3 streams per client, and a queued job."""
    settings = Settings(data_dir=tmp_path / "data", workers=0, max_streams=10, max_streams_per_client=3)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning",
                                          timeout_graceful_shutdown=1))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the server did not start"
        time.sleep(0.05)
    job = httpx.post(f"{url}/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1000}).json()
    yield url, JobStore(settings.db_path), job["id"]
    server.should_exit = True
    thread.join(30)


class Follower:
    """A client reading one event stream over a raw socket in a thread (``close`` cuts it at
    once); ``lines`` grows as lines arrive."""

    def __init__(self, url, job_id):
        host, port = url.removeprefix("http://").split(":")
        self.lines, self.status, self.body = [], None, None
        self.opened, self.done = threading.Event(), threading.Event()
        self._sock = socket.create_connection((host, int(port)), timeout=30)
        self._sock.sendall(f"GET /v1/jobs/{job_id}/events/stream HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        threading.Thread(target=self._run, daemon=True).start()
        assert self.opened.wait(10)

    def _run(self):
        reader = self._sock.makefile("rb")
        try:
            self.status = int(reader.readline().split()[1])
            headers = {}
            while (line := reader.readline().strip()):
                key, _, value = line.decode().partition(":")
                headers[key.lower()] = value.strip()
            if self.status != 200:
                self.body = json.loads(reader.read(int(headers["content-length"])))
                return
            self.opened.set()
            chunked = headers.get("transfer-encoding") == "chunked"
            while True:
                if chunked:
                    size = int(reader.readline().strip(), 16)
                    if size == 0:
                        return
                    data = reader.read(size + 2)[:-2]
                else:
                    data = reader.readline()
                    if not data:
                        return
                self.lines.extend(data.decode().splitlines())
        except (OSError, ValueError):
            pass
        finally:
            self.opened.set()
            self.done.set()

    def events(self):
        return [line.split(": ", 1)[1] for line in self.lines if line.startswith("event: ")]

    def close(self):
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        self.done.wait(10)


def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_streams_are_woken_by_a_worker_s_events_and_end_with_the_job(live):
    url, store, job = live
    follower = Follower(url, job)
    wait_for(lambda: follower.events() == ["queued"])
    store.claim("w", 1, 60, 3)  # another connection commits, as a worker process would
    store.progress(job, "w", 60, {"samples": 256}, {"samples": 256})
    wait_for(lambda: follower.events() == ["queued", "started", "progress"], timeout=5)
    store.finish(job, "w", "succeeded", {"samples": 1000}, result={"samples": 1000})
    assert follower.done.wait(5)
    assert follower.events() == ["queued", "started", "progress", "succeeded"]


def test_streams_are_bounded_per_client_and_a_closed_one_frees_its_slot(live):
    url, _, job = live
    followers = [Follower(url, job) for _ in range(3)]
    assert [f.status for f in followers] == [200, 200, 200]
    refused = Follower(url, job)
    assert refused.status == 429 and refused.body["error"]["code"] == "too_many_streams"
    assert "3 event streams open" in refused.body["error"]["message"]
    followers[0].close()
    wait_for(lambda: Follower(url, job).status == 200)
    for f in followers[1:]:
        f.close()


def test_the_total_bound():
    slots = sse.StreamSlots(total=2, per_client=5)
    assert slots.acquire("a") is None and slots.acquire("b") is None
    assert "2 event streams open, its limit" in slots.acquire("c")
    slots.release("a")
    assert slots.acquire("c") is None and slots.count() == 2


def test_a_store_failing_mid_stream_ends_it_with_an_error_event(live, monkeypatch):
    url, store, job = live
    follower = Follower(url, job)
    wait_for(lambda: follower.events() == ["queued"])

    def broken(self, *args, **kwargs):
        raise sqlite3.OperationalError("disk I/O error")
    monkeypatch.setattr(JobStore, "events", broken)
    store.claim("w", 1, 60, 3)  # wakes the stream, whose next read fails
    assert follower.done.wait(5)
    assert follower.events() == ["queued", "error"]
    data = json.loads(follower.lines[follower.lines.index("event: error") + 1][6:])
    assert data["error"]["code"] == "unavailable" and "Last-Event-ID" in data["error"]["message"]


def test_idle_streams_do_not_query_the_store(live, monkeypatch):
    """Idle streams wait on the hub, which reads data_version a few times a second: no stream
    reads its job's events again until there is news (before, each polled twice every 0.25 s)."""
    url, _, job = live
    calls = []
    real = JobStore.events

    def counted(self, *args, **kwargs):
        calls.append(1)
        return real(self, *args, **kwargs)
    monkeypatch.setattr(JobStore, "events", counted)
    followers = [Follower(url, job) for _ in range(3)]
    wait_for(lambda: all(f.events() == ["queued"] for f in followers))
    before = len(calls)
    time.sleep(1.5)
    assert len(calls) == before  # nothing new: no stream asked again
    for f in followers:
        f.close()


def test_the_client_reads_an_error_event_as_a_reason_to_reconnect():
    from service.client import StreamError, _parse_sse
    lines = ["retry: 1000", "", "id: 1", "event: queued", 'data: {"seq": 1, "type": "queued"}', "",
             "event: error", 'data: {"error": {"code": "unavailable", "message": "reconnect", "field": null}}', ""]
    events = _parse_sse(iter(lines))
    assert next(events) == {"seq": 1, "type": "queued"}
    with pytest.raises(StreamError, match="reconnect"):
        next(events)
