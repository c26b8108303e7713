"""The local executor, a worker pool: ``workers`` training processes beside the API process, which never trains.

Each worker claims one job at a time from the store (an atomic UPDATE under a lease), runs the
trainer on it, records every iteration's figures and a progress event at most once per second,
and asks the trainer to stop when the job is being cancelled, when its lease was lost, or when
the server shuts down (the job then goes back to the queue and resumes from its checkpoint).
A worker exits on its own once its parent (the server) is gone, so a killed server leaves no
process behind for longer than ``PARENT_POLL_S``; the next server resumes the jobs it left
running from their checkpoints as new attempts.
"""
from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import os
import secrets
import signal
import socket
import sqlite3
import threading
import time
import traceback
from pathlib import Path

from ..config import Settings
from ..errors import describe, is_transient, job_failure
from ..store import JobStore
from . import training

LEASE_S = 10.0
HEARTBEAT_S = 2.0
POLL_S = 0.25
PROGRESS_EVENT_S = 1.0
PARENT_POLL_S = 0.5
MAX_LOST = 3
# A transient write error (a folder briefly unwritable, a full disk) resumes the job from its last
# checkpoint up to WRITE_RETRIES times, after backoff_s(retry) seconds; beyond, it fails.
WRITE_RETRIES = 5
RETRY_FIRST_S = 2.0
RETRY_MAX_S = 60.0
log = logging.getLogger("primo.service")


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        # /proc/PID/stat: "pid (name) STATE ..."; the name may hold spaces, the state follows ')'.
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


class WorkerPool:
    """``settings.workers`` worker processes, replaced when one dies."""

    def __init__(self, settings: Settings, store: JobStore):
        self.settings, self.store = settings, store
        # spawn, not fork: the API process runs threads (uvicorn, the supervisor), and a forked
        # child would inherit their locks mid-use.
        self._ctx = mp.get_context("spawn")
        self._stop = self._ctx.Event()
        self._closing = threading.Event()
        self._procs: list = []
        self._supervisor: threading.Thread | None = None

    def start(self) -> None:
        self._procs = [self._spawn(i) for i in range(self.settings.workers)]
        self._supervisor = threading.Thread(target=self._supervise, name="primo-worker-supervisor", daemon=True)
        self._supervisor.start()

    def _spawn(self, index: int):
        threads = max(1, (os.cpu_count() or 1) // max(1, self.settings.workers))
        p = self._ctx.Process(target=worker_main, name=f"primo-worker-{index}", daemon=True,
                              args=(str(self.settings.db_path), str(self.settings.jobs_dir), os.getpid(),
                                    self._stop, threads, self.settings.backend, self.settings.device))
        p.start()
        return p

    def _supervise(self) -> None:
        while not self._closing.wait(1.0):
            for i, p in enumerate(self._procs):
                if not p.is_alive() and not self._closing.is_set():
                    log.warning("worker %s (pid %s) exited with %s; starting another", p.name, p.pid, p.exitcode)
                    try:
                        self.store.expire_leases(process_alive)  # its job resumes now, not after the lease
                    except sqlite3.Error as e:
                        log.warning("could not expire the lost worker's lease: %s", e)
                    self._procs[i] = self._spawn(i)

    def alive(self) -> int:
        return sum(p.is_alive() for p in self._procs)

    def stop(self, timeout: float = 60.0) -> None:
        """Ask every worker to checkpoint and hand its job back, wait up to ``timeout`` seconds,
        then kill what is left (its job resumes from its last checkpoint at the next start)."""
        self._closing.set()
        self._stop.set()
        deadline = time.monotonic() + timeout
        for p in self._procs:
            p.join(max(0.0, deadline - time.monotonic()))
        for p in self._procs:
            if p.is_alive():
                log.warning("worker %s did not stop in time; killing it", p.name)
                p.kill()
                p.join()


def _exit_with_parent(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(3)  # the server is gone: nobody will read what this worker does
        time.sleep(PARENT_POLL_S)


def backoff_s(retry: int) -> float:
    """Seconds to wait before retry number ``retry`` (1, 2, ...): doubling from RETRY_FIRST_S up to RETRY_MAX_S."""
    return min(RETRY_FIRST_S * 2 ** (retry - 1), RETRY_MAX_S)


def worker_main(db_path: str, jobs_dir: str, parent_pid: int, stop, threads: int, backend: str = "native",
                device: str = "cpu") -> None:
    """A worker process: claim, train (on ``backend``'s physics, the learner on ``device``), repeat
    until ``stop`` is set or the parent dies. A store
    that cannot be read or written (a full or read-only disk, a vanished data dir) never ends the
    worker: it backs off and tries again."""
    # Ctrl-C in a terminal reaches the whole process group; the server decides how workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()
    import torch

    from imitation.learning import transfer as trainer
    torch.set_num_threads(threads)
    store = JobStore(db_path)
    owner = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"
    failures = 0
    while not stop.is_set():
        try:
            job = store.claim(owner, os.getpid(), LEASE_S, MAX_LOST)
            failures = 0
        except sqlite3.Error as e:
            failures += 1
            log.warning("claiming a job failed (%s); retrying in %g s", e, backoff_s(failures))
            stop.wait(backoff_s(failures))
            continue
        if job is None:
            stop.wait(POLL_S)
            continue
        try:
            run_job(store, trainer, job, owner, Path(jobs_dir), stop, backend=backend, device=device)
        except Exception:  # a bug in recording the outcome: the lease expires and the job resumes
            log.exception("worker %s: job %s ended abnormally", owner, job["id"])


def _record(stop, what: str, write, *args, **kwargs):
    """``write(*args, **kwargs)`` (a store write), retried with backoff while the store cannot be
    written, until it succeeds or ``stop`` is set (then None: the job's lease expires and the next
    server resumes it)."""
    retry = 0
    while True:
        try:
            return write(*args, **kwargs)
        except sqlite3.Error as e:
            retry += 1
            log.warning("%s failed (%s); retrying in %g s", what, e, backoff_s(retry))
            if stop.wait(backoff_s(retry)):
                return None


def run_job(store: JobStore, trainer, job, owner: str, jobs_dir: Path, stop, backend: str = "native",
            device: str = "cpu") -> None:
    """Train one claimed job to its end (or its stop) and record the outcome. A transient write
    error (``is_transient``: EACCES, ENOSPC, EROFS, ... or SQLite's operational errors) resumes
    the training from its last checkpoint, after WRITE_RETRIES attempts at most with backoff (a
    ``retrying`` event each); a bad request fails at once, and so does a bug."""
    job_id, request = job["id"], json.loads(job["request"])
    out = jobs_dir / job_id
    lost, done = threading.Event(), threading.Event()

    def heartbeat() -> None:
        # An iteration can outlast the lease; the lease must not.
        while not done.wait(HEARTBEAT_S):
            try:
                if not store.renew(job_id, owner, LEASE_S):
                    lost.set()
                    return
            except sqlite3.Error as e:
                log.warning("job %s: renewing the lease failed (%s); retrying", job_id, e)

    last_event = -math.inf

    def on_iteration(row: dict) -> bool:
        nonlocal last_event
        figures = training.iteration_figures(row)
        event = None
        if time.monotonic() - last_event >= PROGRESS_EVENT_S:
            event = {**figures, "iteration": row.get("iteration"), "budget": row.get("budget")}
            last_event = time.monotonic()
        try:
            status = store.progress(job_id, owner, LEASE_S, figures, event)
        except sqlite3.Error as e:
            log.warning("job %s: recording progress failed (%s)", job_id, e)
            return stop.is_set()
        if status is None:
            lost.set()
        return lost.is_set() or status == "cancelling" or stop.is_set()

    def wait_to_retry(delay: float) -> bool:
        """Sleep ``delay`` seconds unless the job is to stop meanwhile; True when it is."""
        deadline = time.monotonic() + delay
        while not stop.wait(min(0.5, max(0.0, deadline - time.monotonic()))):
            try:
                current = store.get_job(job_id)
                if current is None or current["status"] != "running" or current["lease_owner"] != owner:
                    return True
            except sqlite3.Error:
                pass
            if time.monotonic() >= deadline:
                return False
        return True

    threading.Thread(target=heartbeat, daemon=True).start()
    error, result, retry = None, None, 0
    while True:
        try:
            out.mkdir(parents=True, exist_ok=True)
            primitive_set = store.get_primitive_set(request["primitive_set"])
            if primitive_set is None:
                error = ("invalid_request", f"primitive_set: {request['primitive_set']!r} is no longer registered")
            else:
                result = training.train(trainer, request, primitive_set["path"], out, on_iteration, backend, device)
            break
        except Exception as e:
            if isinstance(e, trainer.FieldError) or not is_transient(e):
                error = job_failure(e, trainer.FieldError)
                if error[0] == "internal_error":  # a bug: keep the worker alive for the next job
                    traceback.print_exc()
                break
            retry += 1
            if retry > WRITE_RETRIES:
                error = ("storage_unavailable", f"{describe(e)}; still failing after {WRITE_RETRIES} retries")
                break
            log.warning("job %s: %s; retry %d of %d from the last checkpoint in %g s", job_id, describe(e), retry,
                        WRITE_RETRIES, backoff_s(retry))
            try:
                store.note(job_id, owner, "retrying", {"error": describe(e), "retry": retry,
                                                       "delay_s": backoff_s(retry)})
            except sqlite3.Error:
                pass
            if wait_to_retry(backoff_s(retry)):
                result = {"stopped": True, "samples": job["samples"]}
                break
    done.set()

    if error is not None:
        _record(stop, f"job {job_id}: recording its failure", store.finish, job_id, owner, "failed",
                {"code": error[0], "message": error[1]}, error=error)
    elif not result.get("stopped"):
        final = training.final_figures(result)
        _record(stop, f"job {job_id}: recording its success", store.finish, job_id, owner, "succeeded", final,
                result=final)
    elif not lost.is_set():
        current = _record(stop, f"job {job_id}: reading its status", store.get_job, job_id)
        if current is not None and current["status"] == "cancelling":
            _record(stop, f"job {job_id}: recording its cancel", store.finish, job_id, owner, "cancelled",
                    {"samples": int(result.get("samples") or 0)})
        elif current is not None:
            _record(stop, f"job {job_id}: handing it back", store.requeue, job_id, owner, "server shutdown")
