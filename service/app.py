"""The FastAPI app: primitive sets, jobs, their events, learning curves and downloads under /v1.

``create_app(settings)`` builds an app over one data dir. At start it opens the store, registers
the bundled primitive sets, expires the leases of jobs whose worker is gone (a killed server's)
so that they resume at once, and starts the executor (service/executors/: the local worker pool,
or Ray); at shutdown the local workers checkpoint and hand their jobs back (Ray's jobs run on).
A server holds its data dir's lock while it runs (service/lock.py).
Errors are ``ErrorResponse`` bodies: validation errors are 422 and name the field; what no route
handles is errors.ErrorBoundary's (503 for storage, 500 for bugs, with the request id).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import re
import secrets
import shutil
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, FastAPI, Header, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, StreamingResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from primo import __version__

from . import dashboard, primitive_sets, sse
from .config import Settings
from .errors import ApiError, ErrorBoundary, error_body
from .executors import create_executor, resources_of
from .executors.local import process_alive
from .guard import RequestGuard
from .lock import DataDirLock
from .models import (OVERRIDABLE, ErrorResponse, EventList, EventType, Health, Job, JobCreate, JobList, JobStatus,
                     LearningCurve, PrimitiveSet, PrimitiveSetList, TaskInfo, TaskList)
from .store import AlreadyFinished, IdempotencyConflict, JobActive, JobStore, NotFound, QueueFull, SetInUse
from .views import DOWNLOADS, download_path, event_view, job_view, primitive_set_summary, primitive_set_view

# Seconds a client told 429 waits before it tries again when no running job has an ETA yet;
# otherwise the soonest ETA, within these bounds.
RETRY_AFTER_S = 10
RETRY_AFTER_BOUNDS_S = (1, 3600)
# A deleted job's or set's folder is renamed to this prefix first, so a half-removed folder is
# never one's; start-up removes any left by a crash.
DELETED_PREFIX = ".deleted-"
ERRORS = {r: {"model": ErrorResponse} for r in (401, 404, 413, 422)} | {
    503: {"model": ErrorResponse, "description": "the data dir cannot be used right now; see Retry-After"}}
# SQLite's INTEGER is a signed 64-bit integer: a sequence number or cursor beyond it is no row's.
INT64_MAX = 2 ** 63 - 1
# A Last-Event-ID is an event's seq: ASCII digits (str.isdigit() also takes '²', which int() refuses).
SEQ = re.compile(r"^[0-9]{1,19}$")


def _error_response(status: int, code: str, message: str, field: str | None = None, headers=None) -> Response:
    return Response(error_body(code, message, field), status_code=status, media_type="application/json",
                    headers=headers)


def _field_of(loc) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    return ".".join(parts) or "body"


def detach_folder(folder: Path) -> Path | None:
    """Rename a job's or set's folder away (atomic); the new path, or None when there is none."""
    if not folder.is_dir():
        return None
    doomed = folder.with_name(f"{DELETED_PREFIX}{folder.name}-{secrets.token_hex(4)}")
    folder.rename(doomed)
    return doomed


def remove_folder(folder: Path | None) -> None:
    """Delete a detached folder (one ``detach_folder`` returned)."""
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


def create_app(settings: Settings, lock: DataDirLock | None = None) -> FastAPI:
    """The service over ``settings.data_dir``. It holds the data dir's lock while it runs (taken
    at start, DataDirBusy when another server has it), or runs under ``lock``, taken by the caller."""
    from imitation.learning import transfer_request as trainer
    store = JobStore(settings.db_path)
    executor = create_executor(settings, store)
    hub = sse.EventHub(settings.db_path)
    slots = sse.StreamSlots(settings.max_streams, settings.max_streams_per_client)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        held = lock or DataDirLock(settings.data_dir).acquire()
        try:
            settings.jobs_dir.mkdir(parents=True, exist_ok=True)
            for folder in (settings.jobs_dir, settings.sets_dir):
                for left in folder.glob(DELETED_PREFIX + "*"):
                    shutil.rmtree(left, ignore_errors=True)
            store.init()
            primitive_sets.register_bundled(store)
            store.expire_leases(process_alive)
            if executor is not None:
                executor.start()
            yield
        finally:
            await hub.aclose()
            if executor is not None:
                executor.stop()
            if lock is None:
                held.release()

    app = FastAPI(title="primo", version=__version__, lifespan=lifespan,
                  description="Transfer-task training jobs over frozen MCP primitive sets. Every /v1 request "
                              "needs the API key when the server has one (PRIMO_API_KEY).")
    app.add_middleware(RequestGuard, api_key=settings.api_key, default_limit=settings.json_limit,
                       limits={("POST", "/v1/primitive-sets"): settings.upload_limit})
    app.add_middleware(ErrorBoundary)  # added last: the outermost, so that the guard's answers get ids too

    @app.exception_handler(ApiError)
    async def api_error(request: Request, e: ApiError):
        return _error_response(e.status, e.code, e.message, e.field, e.headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, e: RequestValidationError):
        first = e.errors()[0]
        loc = tuple(first.get("loc", ()))
        field = _field_of(loc)
        message = str(first.get("msg", "invalid")).removeprefix("Value error, ")
        if first.get("type") == "json_invalid":
            field, message = "body", f"not valid JSON ({first.get('ctx', {}).get('error', message)})"
        elif first.get("type") == "extra_forbidden":
            message = (f"unknown or fixed setting; allowed: {', '.join(OVERRIDABLE)}" if loc[1:2] == ("overrides",)
                       else "unknown field")
        return _error_response(422, "validation_error", f"{field}: {message}", field)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, e: StarletteHTTPException):
        codes = {400: "bad_request", 404: "not_found", 405: "method_not_allowed"}
        return _error_response(e.status_code, codes.get(e.status_code, "http_error"), str(e.detail),
                               headers=getattr(e, "headers", None))

    def job_row(job_id: str):
        row = store.get_job(job_id)
        if row is None:
            raise ApiError(404, "not_found", f"no job {job_id!r}")
        return row

    @app.get("/healthz", response_model=Health, tags=["service"])
    def health() -> Health:
        """Liveness: answers without the API key."""
        return Health(status="ok", version=__version__, workers=executor.alive() if executor else 0)

    v1 = APIRouter(prefix="/v1", responses={401: {"model": ErrorResponse}})

    @v1.get("/tasks", response_model=TaskList, tags=["tasks"])
    def list_tasks() -> TaskList:
        """The transfer tasks a job can train."""
        from imitation.envs import tasks
        return TaskList(items=[TaskInfo(name=n, characters=list(tasks.get(n).characters),
                                        description=tasks.get(n).description) for n in tasks.names(transfer=True)])

    @v1.get("/primitive-sets", response_model=PrimitiveSetList, tags=["primitive sets"])
    def list_primitive_sets() -> PrimitiveSetList:
        """Registered primitive sets: the bundled ones (ids are their names) and uploads."""
        return PrimitiveSetList(items=[primitive_set_summary(r) for r in store.list_primitive_sets()])

    @v1.get("/primitive-sets/{set_id}", response_model=PrimitiveSet, responses=ERRORS, tags=["primitive sets"])
    def get_primitive_set(set_id: str) -> PrimitiveSet:
        """One set with its manifest."""
        row = store.get_primitive_set(set_id)
        if row is None:
            raise ApiError(404, "not_found", f"no primitive set {set_id!r}")
        return primitive_set_view(row)

    @v1.post("/primitive-sets", response_model=PrimitiveSet, status_code=201, responses=ERRORS,
             tags=["primitive sets"],
             openapi_extra={"requestBody": {"required": True, "content": {
                 m: {"schema": {"type": "string", "format": "binary"}}
                 for m in ("application/zip", "application/x-tar", "application/gzip")}}})
    async def upload_primitive_set(request: Request, response: Response) -> PrimitiveSet:
        """Upload a set as one zip or tar(.gz) archive of manifest.json and primitives.safetensors
        (optionally pretrain_gating.safetensors), at its top or in one folder; at most 64 MiB.
        It is checked against its manifest; its id is CHARACTER-HASH of its content (201 when
        new, 200 when the same set was uploaded before)."""
        body = await request.body()
        try:
            row, created = primitive_sets.store_upload(store, settings.sets_dir, body)
        except primitive_sets.UploadError as e:
            raise ApiError(422, "invalid_primitive_set", str(e), e.field) from None
        response.status_code = 201 if created else 200
        return primitive_set_view(row)

    @v1.delete("/primitive-sets/{set_id}", status_code=204, response_class=Response, tags=["primitive sets"],
               responses={**ERRORS, 409: {"model": ErrorResponse,
                                          "description": "a bundled set, or one an unfinished job trains over"}})
    def delete_primitive_set(set_id: str) -> Response:
        """Delete an uploaded set and its files. Bundled sets stay; so does a set while a queued or
        running job trains over it (409 naming the jobs). Finished jobs keep their artifacts; to
        evaluate one later, upload the set again (the same content gets the same id)."""
        try:
            doomed = store.delete_primitive_set(set_id, detach_folder)
        except NotFound:
            raise ApiError(404, "not_found", f"no primitive set {set_id!r}") from None
        except SetInUse as e:
            raise ApiError(409, "conflict", f"primitive set {set_id} cannot be deleted: {e}") from None
        remove_folder(doomed)
        return Response(status_code=204)

    @v1.post("/jobs", response_model=Job, status_code=201, tags=["jobs"],
             responses={**ERRORS, 200: {"model": Job, "description": "a replay of a known Idempotency-Key"},
                        429: {"model": ErrorResponse, "description": "the queue is full; see Retry-After"}})
    def submit_job(request: JobCreate, response: Response,
                   idempotency_key: Annotated[str | None, Header(max_length=200)] = None) -> Job:
        """Queue a job. With an ``Idempotency-Key`` header, a replay of the same request returns
        the same job (200) and the same key with another request is a 422."""
        ps = store.get_primitive_set(request.primitive_set)
        if ps is None:
            known = ", ".join(r["id"] for r in store.list_primitive_sets()) or "none"
            raise ApiError(422, "validation_error", f"primitive_set: unknown primitive set "
                           f"{request.primitive_set!r}; registered: {known}", "primitive_set")
        payload = {**request.model_dump(exclude={"overrides", "resources"}),
                   "preset": request.preset or trainer.DEFAULT_PRESET,
                   "overrides": request.overrides.model_dump(exclude_unset=True),
                   "resources": resources_of(request, settings)}
        try:
            trainer.validate_request(request.task, ps["path"], request.mode, request.budget, payload["preset"],
                                     payload["overrides"], request.seed, request.start)
        except trainer.FieldError as e:
            raise ApiError(422, "validation_error", f"{e.field}: {e.message}", e.field) from None
        digest = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
        try:
            row, created = store.create_job(payload, idempotency_key=idempotency_key, request_hash=digest,
                                            max_queued=settings.max_queued, key_ttl_s=settings.idempotency_ttl_s)
        except IdempotencyConflict:
            raise ApiError(422, "idempotency_conflict", "Idempotency-Key was used before with another request "
                           "body; use a new key for a new job", "Idempotency-Key") from None
        except NotFound:
            raise ApiError(422, "validation_error", f"primitive_set: primitive set {request.primitive_set!r} "
                           "was deleted", "primitive_set") from None
        except QueueFull:
            low, high = RETRY_AFTER_BOUNDS_S
            wait = min(max(math.ceil(store.retry_after_s(RETRY_AFTER_S)), low), high)
            raise ApiError(429, "queue_full", f"{settings.max_queued} jobs are queued already; try again later",
                           headers={"Retry-After": str(wait)}) from None
        response.status_code = 201 if created else 200
        return job_view(row, settings.jobs_dir)

    @v1.get("/jobs", response_model=JobList, responses=ERRORS, tags=["jobs"])
    def list_jobs(status: JobStatus | None = None, cursor: Annotated[str | None, Query(pattern=r"^[0-9]{1,18}$")] = None,
                  limit: Annotated[int, Query(ge=1, le=200)] = 50,
                  order: Annotated[Literal["oldest", "newest"], Query(
                      description="oldest first (submission order, the default) or newest first")] = "oldest") -> JobList:
        """Jobs in submission order (``order=newest``: the latest first), ``limit`` per page;
        ``next_cursor`` fetches the next page in the same order."""
        rows = store.list_jobs(status, int(cursor) if cursor else None, limit + 1, newest_first=order == "newest")
        more = len(rows) > limit
        rows = rows[:limit]
        return JobList(items=[job_view(r, settings.jobs_dir) for r in rows],
                       next_cursor=str(rows[-1]["seq"]) if more else None)

    @v1.get("/jobs/{job_id}", response_model=Job, responses=ERRORS, tags=["jobs"])
    def get_job(job_id: str) -> Job:
        """Where a job stands: status, attempt, environment steps done, reward, ETA, error."""
        return job_view(job_row(job_id), settings.jobs_dir)

    @v1.post("/jobs/{job_id}/cancel", response_model=Job, tags=["jobs"],
             responses={**ERRORS, 409: {"model": ErrorResponse, "description": "the job has finished"}})
    def cancel_job(job_id: str) -> Job:
        """Cancel a job: a queued one at once, a running one at its next iteration (status
        cancelling, then cancelled). A finished job is a 409."""
        try:
            row = store.request_cancel(job_id)
        except NotFound:
            raise ApiError(404, "not_found", f"no job {job_id!r}") from None
        except AlreadyFinished as e:
            raise ApiError(409, "conflict", f"job {job_id} has {e.status} already; only a queued or running "
                           "job can be cancelled") from None
        return job_view(row, settings.jobs_dir)

    @v1.delete("/jobs/{job_id}", status_code=204, response_class=Response, tags=["jobs"],
               responses={**ERRORS, 409: {"model": ErrorResponse, "description": "the job has not finished"}})
    def delete_job(job_id: str) -> Response:
        """Delete a finished job (succeeded, failed or cancelled): its record, events, files and
        idempotency keys. A queued or running job is a 409: cancel it first."""
        try:
            store.delete_job(job_id)
        except NotFound:
            raise ApiError(404, "not_found", f"no job {job_id!r}") from None
        except JobActive as e:
            raise ApiError(409, "conflict", f"job {job_id} is {e.status}; cancel it, then delete it once it "
                           "has stopped") from None
        remove_folder(detach_folder(settings.jobs_dir / job_id))
        return Response(status_code=204)

    @v1.get("/jobs/{job_id}/events", response_model=EventList, responses=ERRORS, tags=["events"])
    def list_events(job_id: str, after: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0,
                    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                    type: Annotated[list[EventType] | None, Query(
                        description="only events of these types (repeatable: ?type=started&type=failed)")] = None,
                    ) -> EventList:
        """The job's events with seq > ``after``, in order (of ``type`` only, when given)."""
        job_row(job_id)
        rows = store.events(job_id, after, limit, sorted(set(type)) if type else None)
        return EventList(items=[event_view(r) for r in rows], next_cursor=str(rows[-1]["seq"]) if rows else None)

    @v1.get("/jobs/{job_id}/events/stream", tags=["events"], response_class=StreamingResponse,
            responses={**ERRORS, 200: {"content": {"text/event-stream": {}},
                                       "description": "server-sent events; id is the event's seq"},
                       429: {"model": ErrorResponse, "description": "too many event streams open; see Retry-After"}})
    def stream_events(request: Request, job_id: str, after: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0,
                      last_event_id: Annotated[str | None, Header()] = None) -> StreamingResponse:
        """Follow the job's events live (server-sent events) until its terminal event. A
        reconnecting client's ``Last-Event-ID`` (or ``?after=SEQ``) resumes after that event.
        Streams are bounded in total and per client address (429 beyond); an error after the
        stream began is an ``error`` event with the error body, then the end."""
        job_row(job_id)
        if last_event_id is not None:
            if not SEQ.match(last_event_id.strip()) or int(last_event_id) > INT64_MAX:
                raise ApiError(422, "validation_error", "Last-Event-ID: not an event sequence number (0 to "
                               f"{INT64_MAX})", "Last-Event-ID")
            after = int(last_event_id)
        client = request.client.host if request.client else "unknown"
        refused = slots.acquire(client)
        if refused is not None:
            raise ApiError(429, "too_many_streams", f"{refused}; close one or try again later",
                           headers={"Retry-After": str(RETRY_AFTER_S)})
        return sse.EventStreamResponse(sse.job_events(store, hub, job_id, after), lambda: slots.release(client),
                                       headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    @v1.get("/jobs/{job_id}/learning-curve", response_model=LearningCurve, responses=ERRORS, tags=["results"])
    def learning_curve(job_id: str) -> LearningCurve:
        """The job's metrics, one row per PPO iteration (empty before its first)."""
        from imitation.learning.runlog import read_metrics
        row = job_row(job_id)
        path = download_path(settings.jobs_dir, row, "metrics.csv")
        rows = read_metrics(path) if path else []
        finite = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                  for r in rows]
        return LearningCurve(job_id=job_id, rows=finite)

    @v1.get("/jobs/{job_id}/learning-curve.png", response_class=FileResponse, responses=ERRORS, tags=["results"])
    def learning_curve_png(job_id: str) -> FileResponse:
        """The learning curve drawn (reward per step and episode length against samples)."""
        return download(job_id, "learning_curve.png")

    @v1.get("/jobs/{job_id}/checkpoint", response_class=FileResponse, responses=ERRORS, tags=["results"])
    def checkpoint(job_id: str) -> FileResponse:
        """The job's last checkpoint (safetensors), from which it resumes."""
        return download(job_id, "checkpoint.safetensors")

    @v1.get("/jobs/{job_id}/artifacts/{name}", response_class=FileResponse, responses=ERRORS, tags=["results"])
    def download(job_id: str, name: str) -> FileResponse:
        """A file of the job by name: gating.safetensors and manifest.json (the trained gating
        network, once the job succeeded), checkpoint.safetensors, metrics.csv, learning_curve.png."""
        if name not in DOWNLOADS:
            raise ApiError(404, "not_found", f"no artifact {name!r}; artifacts: {', '.join(DOWNLOADS)}")
        row = job_row(job_id)
        path = download_path(settings.jobs_dir, row, name)
        if path is None:
            raise ApiError(404, "not_found", f"job {job_id} has no {name} yet (status {row['status']})")
        return FileResponse(path, media_type=DOWNLOADS[name][1], filename=name)

    app.include_router(v1)
    dashboard.mount(app)
    return app

