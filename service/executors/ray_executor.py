"""The Ray executor: every job attempt a named, detached Ray actor on a cluster.

The service stays the one writer of its SQLite store and data dir. One thread of the API
process (``RayExecutor._loop``) does, every TICK_S:

- cancels: a job gone to cancelling has its actor ended (its process killed; the job's last
  shipped checkpoint stays downloadable) and is recorded cancelled;
- leases: every job it follows has its lease renewed, as a local worker's heartbeat does;
- polls: one outstanding ``poll`` per actor; each answer's files (checkpoints, metrics, curve,
  at the end the gating artifact) are written into the job's folder atomically, its figures
  into the store (a progress event at most once per second, as the local workers do), its
  outcome recorded once its files are written, then the actor is ended;
- claims: queued jobs (and lost ones first) are taken while the cluster's alive nodes have the
  CPUs and GPUs they ask for beyond what this server's actors hold (``JobStore.claim``'s
  ``fits``), so the queue stays in SQLite, where cancels and the queue bound apply; a job no
  node could ever hold fails naming its resources.

An actor that dies (its node lost) is an attempt lost: the job's lease is released and it is
claimed again at once, as a new attempt that starts from the checkpoint the service holds,
i.e. the last one that left the lost node. Actors are named JOB-attempt-N in namespace
``primo`` and detached, so they outlive the server: a server that starts (after a ``kill -9``
or a graceful stop) looks up the actor of each running job's attempt and follows it on (still
training, or finished: its outcome is collected), or resumes the job as a new attempt when Ray
knows no such actor (or one that never started). An attempt's name is taken once, and an
attempt is started only after the previous one's actor is gone or ended: no job runs twice at
once.
"""
from __future__ import annotations

import json
import logging
import math
import os
import secrets
import socket
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from imitation.learning import run_folder as names
from primo.files import atomic_write_bytes

from ..config import Settings
from ..models import default_resources
from ..store import JobStore
from . import RAY_OWNER
from .local import LEASE_S, MAX_LOST, PROGRESS_EVENT_S
from .ray_job import JobAttempt

NAMESPACE = "primo"
TICK_S = 0.25
CLAIM_EVERY_S = 0.5
NODES_EVERY_S = 2.0
CLOSE_WAIT_S = 5.0
CONNECT_TIMEOUT_S = 5.0
log = logging.getLogger("primo.service")


def actor_name(job_id: str, attempt: int) -> str:
    return f"{job_id}-attempt-{attempt}"


def connect(settings: Settings) -> None:
    """Join the Ray cluster at ``settings.ray_address`` as a driver (namespace ``primo``), once
    per process; a cluster that cannot be reached is a ValueError saying so. Without an address,
    Ray's "auto": $RAY_ADDRESS or the cluster `ray start --head` started on this machine."""
    import ray
    if ray.is_initialized():
        return
    address = settings.ray_address or "auto"
    host, _, port = address.rpartition(":")
    if host and port.isdigit() and "://" not in address:
        # Ray retries an address nobody answers on for minutes: ask the head's port first.
        try:
            socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as e:
            raise ValueError(f"cannot join the Ray cluster at {address}: {e.strerror or e} (is `ray start --head` "
                             "running there?)") from None
    try:
        ray.init(address=address, namespace=NAMESPACE, log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ValueError(f"cannot join the Ray cluster at {address}: {str(e).splitlines()[0] if str(e) else e} "
                         "(start one with `ray start --head`, or pass --ray-address HOST:PORT)") from None


@dataclass
class Flight:
    """An attempt this server follows."""

    job_id: str
    attempt: int
    actor: object
    resources: dict
    adopted: bool = False  # found running at start-up (a previous server started it)
    taken: dict = field(default_factory=dict)  # file name -> version written into the data dir
    pending: object = None  # the outstanding poll's ObjectRef
    iteration: object = None
    last_event: float = -math.inf


def job_resources(request: dict) -> dict:
    """A stored request's resources (jobs queued before resources existed: the CPU defaults)."""
    return request.get("resources") or default_resources(request["task"], "cpu")


class RayExecutor:
    def __init__(self, settings: Settings, store: JobStore):
        self.settings, self.store = settings, store
        self.owner = f"{RAY_OWNER}{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"
        self._flights: dict[str, Flight] = {}
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._nodes: list[dict] = []
        self._nodes_at = -math.inf
        self._claimed_at = -math.inf
        self._actor_class = None

    # --- the Executor interface ----------------------------------------------------------

    def start(self) -> None:
        import ray
        connect(self.settings)
        self._actor_class = ray.remote(JobAttempt)
        self._refresh_nodes(force=True)
        self._reconcile()
        self._thread = threading.Thread(target=self._loop, name="primo-ray-executor", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 60.0) -> None:
        """Stop following: the actors train on (detached), the next server follows them."""
        import ray
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout)
        ray.shutdown()

    def alive(self) -> int:
        """Ray nodes alive (as of the last look, at most NODES_EVERY_S old)."""
        return sum(1 for n in self._nodes if n.get("Alive"))

    # --- start-up ------------------------------------------------------------------------

    def _reconcile(self) -> None:
        """Follow each running job's attempt that Ray still runs; resume the others."""
        import ray
        for row in self.store.active():
            job_id, attempt = row["id"], row["attempt"]
            try:
                actor = ray.get_actor(actor_name(job_id, attempt), namespace=NAMESPACE)
            except ValueError:
                actor = None
            if not self.store.adopt(job_id, attempt, self.owner, os.getpid(), LEASE_S):
                continue
            if actor is None:
                self._lose(job_id, None, f"attempt {attempt} has no Ray actor any more (its node was lost, or "
                                         "it ran elsewhere)")
            else:
                request = json.loads(row["request"])
                self._flights[job_id] = Flight(job_id, attempt, actor, job_resources(request), adopted=True)
                log.info("job %s: following attempt %d, still on the Ray cluster", job_id, attempt)

    # --- the loop ------------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._closing.wait(TICK_S):
            try:
                self._tick()
            except sqlite3.Error as e:  # the store cannot be written now: the next tick tries again
                log.warning("ray executor: the store failed (%s); retrying", e)
            except Exception:
                log.exception("ray executor: unexpected error; going on")

    def _tick(self) -> None:
        import ray
        for flight in list(self._flights.values()):
            row = self.store.get_job(flight.job_id)
            if row is None or row["lease_owner"] != self.owner or row["status"] not in ("running", "cancelling"):
                self._end(flight)  # no longer this server's to run
            elif row["status"] == "cancelling":
                self._end(flight)
                self.store.finish(flight.job_id, self.owner, "cancelled", {"samples": row["samples"]})
            else:
                self.store.renew(flight.job_id, self.owner, LEASE_S)
        for flight in self._flights.values():
            if flight.pending is None:
                flight.pending = flight.actor.poll.remote(flight.taken)
        refs = [f.pending for f in self._flights.values()]
        if refs:
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=TICK_S)
            ready = set(ready)
            for flight in [f for f in self._flights.values() if f.pending in ready]:
                self._answer(flight)
        self._refresh_nodes()
        if time.monotonic() - self._claimed_at >= CLAIM_EVERY_S:
            self._claimed_at = time.monotonic()
            self._claim()

    def _answer(self, flight: Flight) -> None:
        import ray
        ref, flight.pending = flight.pending, None
        try:
            answer = ray.get(ref)
        except ray.exceptions.ActorUnavailableError:
            return  # unreachable for a moment (a node under strain): ask again next tick
        except ray.exceptions.RayError as e:
            self._lose(flight.job_id, flight, f"attempt {flight.attempt} lost on the Ray cluster: "
                                              f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            return
        if flight.adopted and answer["state"] == "starting":
            # Started by a server that died before handing it its files: it never will train.
            self._lose(flight.job_id, flight, f"attempt {flight.attempt} never started")
            return
        folder = self.settings.jobs_dir / flight.job_id
        try:
            # The checkpoint last: a data dir never holds a checkpoint newer than its metrics.
            for name, (version, content) in sorted(answer["files"].items(), key=lambda f: f[0] == names.CHECKPOINT):
                path = folder / name
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(path, content)
                flight.taken[name] = version
        except OSError as e:  # the actor keeps them: the next poll brings them again
            log.warning("job %s: writing its shipped files failed (%s); retrying", flight.job_id, e)
            return
        figures = answer["figures"]
        if figures is not None and figures.get("iteration") != flight.iteration:
            flight.iteration = figures.get("iteration")
            event = None
            if time.monotonic() - flight.last_event >= PROGRESS_EVENT_S:
                event, flight.last_event = dict(figures), time.monotonic()
            if self.store.progress(flight.job_id, self.owner, LEASE_S, figures, event) is None:
                self._end(flight)
                return
        outcome = answer["outcome"]
        if outcome is None:
            return
        if outcome["status"] == "succeeded":
            final = outcome["result"]
            self.store.finish(flight.job_id, self.owner, "succeeded", final, result=final)
        else:
            code, message = outcome["error"]
            self.store.finish(flight.job_id, self.owner, "failed", {"code": code, "message": message},
                              error=(code, message))
        self._end(flight)

    # --- attempts ------------------------------------------------------------------------

    def _end(self, flight: Flight) -> None:
        """Stop following ``flight`` and end its actor (its scratch folder removed, its process gone)."""
        import ray
        self._flights.pop(flight.job_id, None)
        try:
            ray.wait([flight.actor.close.remote()], timeout=CLOSE_WAIT_S)
        except ray.exceptions.RayError:
            pass
        try:
            ray.kill(flight.actor, no_restart=True)
        except (ray.exceptions.RayError, ValueError):
            pass

    def _lose(self, job_id: str, flight: Flight | None, reason: str) -> None:
        """The attempt is lost: release the job so that the next claim resumes it as a new attempt."""
        import ray
        log.warning("job %s: %s; resuming it from its last shipped checkpoint", job_id, reason)
        if flight is not None:
            self._flights.pop(job_id, None)
            try:
                ray.kill(flight.actor, no_restart=True)  # gone already, or to be sure it is
            except (ray.exceptions.RayError, ValueError):
                pass
        row = self.store.get_job(job_id)
        self.store.note(job_id, self.owner, "requeued", {"reason": reason, "samples": row["samples"] if row else 0})
        self.store.release(job_id)

    def _refresh_nodes(self, force: bool = False) -> None:
        import ray
        if force or time.monotonic() - self._nodes_at >= NODES_EVERY_S:
            self._nodes, self._nodes_at = ray.nodes(), time.monotonic()

    def _claim(self) -> None:
        alive = [n.get("Resources", {}) for n in self._nodes if n.get("Alive")]
        while not self._closing.is_set():
            held = [f.resources for f in self._flights.values()]
            free_cpus = sum(n.get("CPU", 0.0) for n in alive) - sum(r["cpus"] for r in held)
            free_gpus = sum(n.get("GPU", 0.0) for n in alive) - sum(r["gpus"] for r in held)
            impossible: dict[str, str] = {}

            def fits(row) -> bool:
                if row["id"] in self._flights:
                    return False  # followed: a lease that ran out during this tick is renewed at the next
                if row["status"] == "cancelling":
                    return True  # a lost attempt of a job being cancelled: claim cancels it, starts nothing
                r = job_resources(json.loads(row["request"]))
                if not any(n.get("CPU", 0.0) >= r["cpus"] and n.get("GPU", 0.0) >= r["gpus"] for n in alive):
                    largest = max(alive, key=lambda n: (n.get("GPU", 0.0), n.get("CPU", 0.0)), default={})
                    impossible[row["id"]] = (
                        f"resources: the job asks for {r['cpus']:g} CPUs and {r['gpus']:g} GPUs on one node; the "
                        f"Ray cluster's largest node alive has {largest.get('CPU', 0.0):g} CPUs and "
                        f"{largest.get('GPU', 0.0):g} GPUs")
                    return bool(alive)  # taken, to be failed (no node alive at all: wait for one)
                return r["cpus"] <= free_cpus + 1e-9 and r["gpus"] <= free_gpus + 1e-9

            row = self.store.claim(self.owner, os.getpid(), LEASE_S, MAX_LOST, fits)
            if row is None:
                return
            if row["id"] in impossible:
                self.store.finish(row["id"], self.owner, "failed", {"code": "invalid_request"},
                                  error=("invalid_request", impossible[row["id"]]))
                continue
            self._launch(row)

    def _launch(self, row) -> None:
        """Start attempt ``row['attempt']`` of the claimed job as a detached actor, handing it
        the primitive set and, when the service holds one, the checkpoint to resume from."""
        job_id, attempt, request = row["id"], row["attempt"], json.loads(row["request"])
        resources = job_resources(request)
        primitive_set = self.store.get_primitive_set(request["primitive_set"])
        if primitive_set is None:
            message = f"primitive_set: {request['primitive_set']!r} is no longer registered"
            self.store.finish(job_id, self.owner, "failed", {"code": "invalid_request", "message": message},
                              error=("invalid_request", message))
            return
        set_folder = Path(primitive_set["path"])
        set_files = {p.name: p.read_bytes() for p in sorted(set_folder.iterdir()) if p.is_file()}
        out = self.settings.jobs_dir / job_id
        run_files = {}
        if (out / names.CHECKPOINT).is_file():
            run_files = {n: (out / n).read_bytes() for n in (names.CHECKPOINT, names.METRICS) if (out / n).is_file()}
        device = "cuda" if resources["gpus"] > 0 else "cpu"
        actor = self._actor_class.options(
            name=actor_name(job_id, attempt), namespace=NAMESPACE, lifetime="detached",
            num_cpus=resources["cpus"], num_gpus=resources["gpus"], max_restarts=0, max_task_retries=0,
        ).remote(job_id, attempt, request, self.settings.backend, device, max(1, int(resources["cpus"])))
        actor.start.remote(set_folder.name, set_files, run_files)  # before any poll: an actor's calls run in order
        self._flights[job_id] = Flight(job_id, attempt, actor, resources)
        log.info("job %s: attempt %d on the Ray cluster (%g CPUs, %g GPUs%s)", job_id, attempt, resources["cpus"],
                 resources["gpus"], ", from its checkpoint" if run_files else "")
