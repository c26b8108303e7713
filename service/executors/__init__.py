"""Where the service's jobs run: the executor seam.

An executor takes queued jobs from the store (service/store.py, the one source of truth for
jobs, states and events), runs them, and writes back what they did: progress, the job's files
under ``settings.jobs_dir``, the outcome. It watches the store for cancels. The API process
talks to it through three calls only:

- ``start()``: begin running jobs (after the store is initialised and dead leases expired);
- ``stop(timeout)``: stop taking jobs (the local pool hands its running jobs back to the queue;
  Ray's jobs run on and the next server follows them);
- ``alive()``: what ``/healthz`` reports as workers (local worker processes, or Ray nodes alive).

``local`` (service/executors/local.py, the default) is the worker pool beside the API process;
``ray`` (service/executors/ray_executor.py, ``pip install "primo[ray]"``) runs each job attempt
as a named, detached Ray actor on a cluster (service/executors/ray_job.py is its remote side).
Neither module is imported until it is chosen: the API process of a local server never imports
Ray.
"""
from __future__ import annotations

from typing import Protocol

from ..config import Settings
from ..errors import ApiError
from ..models import JobCreate, default_resources
from ..store import JobStore

EXECUTORS = ("local", "ray")
RAY_MISSING = 'the ray executor needs Ray: pip install "primo[ray]"'


class Executor(Protocol):
    def start(self) -> None: ...

    def stop(self, timeout: float = 60.0) -> None: ...

    def alive(self) -> int: ...


def create_executor(settings: Settings, store: JobStore) -> Executor | None:
    """The executor ``settings.executor`` names over ``store`` (None: a local server with no
    workers, which accepts jobs without running them)."""
    if settings.executor not in EXECUTORS:
        raise ValueError(f"executor is one of {', '.join(EXECUTORS)}, got {settings.executor!r}")
    if settings.executor == "ray":
        from .ray_executor import RayExecutor
        return RayExecutor(settings, store)
    if settings.workers <= 0:
        return None
    from .local import WorkerPool
    return WorkerPool(settings, store)


RAY_OWNER = "ray:"  # the lease owners of the Ray executor's jobs begin so


def on_ray(store: JobStore) -> list[str]:
    """The running jobs a Ray executor follows (their actors may train on while no server runs):
    a local pool must not resume them, or they would run twice at once."""
    return [r["id"] for r in store.active() if (r["lease_owner"] or "").startswith(RAY_OWNER)]


def resources_of(request: JobCreate, settings: Settings) -> dict:
    """The job's resources as stored: what it asked for, the task's defaults for the rest. The
    local pool has no GPU to hand out where its learners run on the CPU: gpus above 0 there is a
    422 naming resources.gpus."""
    asked = request.resources.model_dump(exclude_none=True)
    resources = {**default_resources(request.task, settings.device), **asked}
    if settings.executor == "local" and resources["gpus"] > 0 and settings.device != "cuda":
        raise ApiError(422, "validation_error", "resources.gpus: this server runs its jobs' learners on the CPU "
                       "(primo serve --device cpu); ask for 0 GPUs, or submit to a server on cuda or on a Ray "
                       "cluster with GPU nodes", "resources.gpus")
    return resources
