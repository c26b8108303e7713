"""A Python client of the primo job service, over httpx; ``primo jobs`` is built on it.

    from service.client import Client
    with Client("http://127.0.0.1:8000") as client:
        job = client.submit("heading", "humanoid", budget=200_000)
        for event in client.follow(job["id"]):
            print(event["type"], event["data"])
        client.download(job["id"], "gating.safetensors", "out/")

Every failure is a ``ServiceError`` (a ValueError): an error answer of the service with its
status, code, field and message, or a service that cannot be reached. ``follow`` reads the
server-sent event stream and reconnects with ``Last-Event-ID`` when the connection drops (a
restarted server), so no event is missed or repeated.
"""
from __future__ import annotations

import io
import json
import os
import tarfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

from primo.files import atomic_open

DEFAULT_URL = "http://127.0.0.1:8000"
URL_ENV, API_KEY_ENV = "PRIMO_URL", "PRIMO_API_KEY"
TERMINAL = ("succeeded", "failed", "cancelled")


class ServiceError(ValueError):
    """An error answer (``status``, ``code``, ``field``) or an unreachable service (status None)."""

    def __init__(self, message: str, status: int | None = None, code: str | None = None, field: str | None = None):
        super().__init__(message)
        self.message, self.status, self.code, self.field = message, status, code, field


class Client:
    """The service at ``url`` (default ``$PRIMO_URL`` or http://127.0.0.1:8000), with the API
    key ``api_key`` (default ``$PRIMO_API_KEY``) when it has one."""

    def __init__(self, url: str | None = None, api_key: str | None = None, timeout: float = 30.0,
                 transport: httpx.BaseTransport | None = None):
        self.url = (url or os.environ.get(URL_ENV) or DEFAULT_URL).rstrip("/")
        key = api_key if api_key is not None else os.environ.get(API_KEY_ENV)
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout, transport=transport)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- plumbing ------------------------------------------------------------------------

    def _request(self, method: str, path: str, **kwargs) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.TransportError as e:
            raise ServiceError(f"cannot reach the primo service at {self.url}: {e}") from None
        _check(response)
        return response

    # --- service, tasks, primitive sets --------------------------------------------------

    def health(self) -> dict:
        return self._request("GET", "/healthz").json()

    def tasks(self) -> list[dict]:
        return self._request("GET", "/v1/tasks").json()["items"]

    def primitive_sets(self) -> list[dict]:
        return self._request("GET", "/v1/primitive-sets").json()["items"]

    def primitive_set(self, set_id: str) -> dict:
        return self._request("GET", f"/v1/primitive-sets/{_segment(set_id)}").json()

    def upload_primitive_set(self, path: str | Path) -> dict:
        """Upload a set: a folder (manifest.json, primitives.safetensors, ...) or an archive
        of one (.zip, .tar, .tar.gz). Returns the registered set (its id is content-derived)."""
        path = Path(path)
        if path.is_dir():
            buf = io.BytesIO()
            with tarfile.open(fileobj=buf, mode="w:gz") as tar:
                for name in ("manifest.json", "primitives.safetensors", "pretrain_gating.safetensors"):
                    if (path / name).is_file():
                        tar.add(path / name, arcname=name)
            body, kind = buf.getvalue(), "application/gzip"
        else:
            body = path.read_bytes()
            kind = "application/zip" if path.suffix == ".zip" else "application/x-tar"
        return self._request("POST", "/v1/primitive-sets", content=body, headers={"Content-Type": kind}).json()

    # --- jobs ----------------------------------------------------------------------------

    def delete_primitive_set(self, set_id: str) -> None:
        """Delete an uploaded set (bundled sets and sets of unfinished jobs: ServiceError 409)."""
        self._request("DELETE", f"/v1/primitive-sets/{_segment(set_id)}")

    def submit(self, task: str, primitive_set: str, budget: int, *, mode: str = "gating", seed: int = 0,
               preset: str | None = None, overrides: dict | None = None, metadata: dict | None = None,
               idempotency_key: str | None = None, resources: dict | None = None, start: str | None = None) -> dict:
        """Queue a job; with ``idempotency_key``, a retry of the same submission returns the
        same job instead of a second one. ``resources``: {"cpus": N, "gpus": M}, what the job
        asks of the node that runs it (the server's defaults for what is left out)."""
        body: dict[str, Any] = {"task": task, "primitive_set": primitive_set, "mode": mode, "budget": budget,
                                "seed": seed, "overrides": overrides or {}, "metadata": metadata or {}}
        if resources is not None:
            body["resources"] = resources
        if start is not None:
            body["start"] = start
        if preset is not None:
            body["preset"] = preset
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        return self._request("POST", "/v1/jobs", json=body, headers=headers).json()

    def jobs(self, status: str | None = None, cursor: str | None = None, limit: int = 50,
             order: str | None = None) -> dict:
        """One page: {"items": [...], "next_cursor": ...}; ``order`` "oldest" (the API's default) or
        "newest" first."""
        params = {k: v for k, v in (("status", status), ("cursor", cursor), ("limit", limit), ("order", order))
                  if v is not None}
        return self._request("GET", "/v1/jobs", params=params).json()

    def job(self, job_id: str) -> dict:
        return self._request("GET", f"/v1/jobs/{_segment(job_id)}").json()

    def cancel(self, job_id: str) -> dict:
        return self._request("POST", f"/v1/jobs/{_segment(job_id)}/cancel").json()

    def delete(self, job_id: str) -> None:
        """Delete a finished job with its files (a queued or running one: ServiceError 409)."""
        self._request("DELETE", f"/v1/jobs/{_segment(job_id)}")

    def events(self, job_id: str, after: int = 0, limit: int = 100, types: list[str] | None = None) -> list[dict]:
        """The job's events with seq > ``after`` (at most ``limit``; of ``types`` only, when given)."""
        params = {"after": after, "limit": limit, **({"type": list(types)} if types else {})}
        return self._request("GET", f"/v1/jobs/{_segment(job_id)}/events", params=params).json()["items"]

    def follow(self, job_id: str, after: int = 0, reconnect_for_s: float = 120.0) -> Iterator[dict]:
        """The job's events after seq ``after``, live, until its terminal event. A dropped
        connection is resumed with Last-Event-ID; after ``reconnect_for_s`` seconds without
        reaching the service, a ServiceError."""
        path = f"/v1/jobs/{_segment(job_id)}/events/stream"
        # Reads may idle up to the server's keepalive interval (15 s) between events.
        timeout = httpx.Timeout(30.0, read=60.0)
        down_since = None
        while True:
            try:
                with self._http.stream("GET", path, headers={"Last-Event-ID": str(after)}, timeout=timeout) as r:
                    if r.status_code >= 400:
                        r.read()
                        _check(r)
                    down_since = None
                    for event in _parse_sse(r.iter_lines()):
                        after = event["seq"]
                        yield event
                        if event["type"] in TERMINAL:
                            return
                # The server ended the stream without a terminal event we saw: ask again.
                if self.job(job_id)["status"] in TERMINAL and not self.events(job_id, after, 1):
                    return
            except (httpx.TransportError, ServiceError, StreamError) as e:
                # 503 (the server's store is unavailable) and 429 (too many streams) pass; others do not.
                if isinstance(e, ServiceError) and e.status is not None and e.status not in (429, 503):
                    raise
                down_since = down_since or time.monotonic()
                if time.monotonic() - down_since > reconnect_for_s:
                    raise ServiceError(f"lost the primo service at {self.url} for {reconnect_for_s:g} s: {e}") from None
                time.sleep(1.0)

    def learning_curve(self, job_id: str) -> list[dict]:
        return self._request("GET", f"/v1/jobs/{_segment(job_id)}/learning-curve").json()["rows"]

    def download(self, job_id: str, name: str, dest: str | Path) -> Path:
        """Save the job's file ``name`` (gating.safetensors, manifest.json, primitives.safetensors,
        checkpoint.safetensors, metrics.csv, learning_curve.png) as ``dest`` (or into ``dest``,
        a folder); written atomically. Returns the path."""
        dest = Path(dest)
        target = dest / name if dest.is_dir() else dest
        url = f"/v1/jobs/{_segment(job_id)}/artifacts/{_segment(name)}"
        try:
            with self._http.stream("GET", url) as r:
                if r.status_code >= 400:
                    r.read()
                    _check(r)
                with atomic_open(target, "wb") as f:
                    for chunk in r.iter_bytes():
                        f.write(chunk)
        except httpx.TransportError as e:
            raise ServiceError(f"cannot reach the primo service at {self.url}: {e}") from None
        return target


def _segment(value: str) -> str:
    """A path segment as given, or refused: ids never hold slashes or dots only."""
    if not value or "/" in value or value in (".", ".."):
        raise ServiceError(f"not an id: {value!r}")
    return value


def _check(response: httpx.Response) -> None:
    if response.status_code < 400:
        return
    try:
        error = response.json()["error"]
        message, code, field = error["message"], error.get("code"), error.get("field")
    except (ValueError, KeyError, TypeError):
        message, code, field = response.text.strip() or response.reason_phrase, None, None
    raise ServiceError(f"{message} (HTTP {response.status_code})", response.status_code, code, field)


class StreamError(Exception):
    """The server ended an event stream with an ``error`` event (its store failed for a moment)."""


def _parse_sse(lines: Iterator[str]) -> Iterator[dict]:
    """Events of a text/event-stream: each one's data is the JSON of an Event; an ``error``
    event (the server's store failed mid-stream) raises StreamError."""
    data: list[str] = []
    kind = None
    for line in lines:
        if line == "":
            if data and kind == "error":
                raise StreamError(json.loads("\n".join(data))["error"]["message"])
            if data:
                yield json.loads("\n".join(data))
            data, kind = [], None
        elif line.startswith("data:"):
            data.append(line[5:].removeprefix(" "))
        elif line.startswith("event:"):
            kind = line[6:].strip()
        # id duplicates what the data holds; retry and ":" comments need nothing here.
