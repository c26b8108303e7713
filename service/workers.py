"""The worker pool: ``workers`` training processes beside the API process, which never trains.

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

from imitation.learning.run_folder import RunFolder

from .config import Settings
from .store import JobStore

LEASE_S = 10.0
HEARTBEAT_S = 2.0
POLL_S = 0.25
PROGRESS_EVENT_S = 1.0
PARENT_POLL_S = 0.5
MAX_LOST = 3
FIGURES = ("samples", "reward", "episode_length", "samples_per_s", "eta_s")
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
                                    self._stop, threads))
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


def worker_main(db_path: str, jobs_dir: str, parent_pid: int, stop, threads: int) -> None:
    """A worker process: claim, train, repeat until ``stop`` is set or the parent dies."""
    # Ctrl-C in a terminal reaches the whole process group; the server decides how workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()
    import torch

    from imitation.learning import transfer as trainer
    torch.set_num_threads(threads)
    store = JobStore(db_path)
    owner = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"
    while not stop.is_set():
        try:
            job = store.claim(owner, os.getpid(), LEASE_S, MAX_LOST)
        except sqlite3.Error as e:
            log.warning("claiming a job failed (%s); retrying", e)
            job = None
        if job is None:
            stop.wait(POLL_S)
            continue
        run_job(store, trainer, job, owner, Path(jobs_dir), stop)


def _finite(value):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value if math.isfinite(value) else None
    return None


def run_job(store: JobStore, trainer, job, owner: str, jobs_dir: Path, stop) -> None:
    """Train one claimed job to its end (or its stop) and record the outcome."""
    job_id, request = job["id"], json.loads(job["request"])
    out = jobs_dir / job_id
    out.mkdir(parents=True, exist_ok=True)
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
        figures = {k: _finite(row.get(k)) for k in FIGURES}
        figures["samples"] = int(row.get("samples") or 0)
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

    threading.Thread(target=heartbeat, daemon=True).start()
    error, result = None, None
    try:
        primitive_set = store.get_primitive_set(request["primitive_set"])
        if primitive_set is None:
            error = ("invalid_request", f"primitive_set: {request['primitive_set']!r} is no longer registered")
        else:
            result = trainer.train_transfer(
                request["task"], primitive_set["path"], out, mode=request["mode"], budget=request["budget"],
                seed=request["seed"], preset=request["preset"], overrides=request["overrides"] or None,
                resume=RunFolder(out).checkpoint.exists(), progress=False, on_iteration=on_iteration)
    except trainer.FieldError as e:
        error = ("invalid_request", f"{e.field}: {e.message}")
    except (ValueError, FloatingPointError, OSError) as e:
        error = ("training_failed", str(e))
    except Exception as e:  # a bug, not the request: keep the worker alive for the next job
        traceback.print_exc()
        error = ("internal_error", f"{type(e).__name__}: {e}")
    finally:
        done.set()

    if error is not None:
        store.finish(job_id, owner, "failed", {"code": error[0], "message": error[1]}, error=error)
    elif not result.get("stopped"):
        final = {k: _finite(result.get(k)) for k in ("samples", "reward", "episode_length")}
        store.finish(job_id, owner, "succeeded", final, result=final)
    elif not lost.is_set():
        current = store.get_job(job_id)
        if current is not None and current["status"] == "cancelling":
            store.finish(job_id, owner, "cancelled", {"samples": int(result.get("samples") or 0)})
        else:
            store.requeue(job_id, owner, "server shutdown")
