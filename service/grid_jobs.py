"""A comparison grid's transfer runs trained as jobs of a primo service (`primo compare --via URL`).

Each run of ``comparison.grid`` whose folder holds no finished run is submitted as a job (its
set uploaded first when it is a folder, a bundled set taken by name), all of them before any is
waited for, so that the service's executor (its worker pool, or a Ray cluster) runs them side
by side. Every submission carries an Idempotency-Key derived from the run's request and folder:
a grid run again (interrupted while it waited, or with some folders gone) gets the jobs it
submitted before, finished or not, and submits none twice. A finished job's gating artifact
and metrics are downloaded into the run's folder, where ``comparison.compare`` reads,
evaluates and tabulates them as it does a run trained here. The artifact's manifest names the
set as it is known here (its folder, its name: what evaluation loads and what the table's
column says), after its SHA-256 is checked to be the one the job trained over.

Only transfer runs go through the service; Scratch (``scratch:CHARACTER``) and the grid's
pre-trained sets (--models, --k) are pre-training, which the service does not do.
"""
from __future__ import annotations

import hashlib
import json
import time
from datetime import datetime
from pathlib import Path

from imitation.learning import comparison
from imitation.learning import run_folder as names
from imitation.learning.run_folder import RunFolder
from primo.files import atomic_write_text

from .client import TERMINAL, Client, ServiceError

WAIT_S = 2.0


def idempotency_key(request: comparison.Request, set_id: str, folder: Path) -> str:
    """The run's key: the same request into the same folder is the same job."""
    text = json.dumps({"task": request.task, "set": set_id, "seed": request.seed, "budget": request.budget,
                       "mode": request.mode, "start": request.start, "preset": request.preset,
                       "overrides": request.overrides, "folder": str(Path(folder).resolve())}, sort_keys=True)
    return "primo-compare-" + hashlib.sha256(text.encode()).hexdigest()[:40]


def service_set(client: Client, primitive_set: str, known: dict[str, str]) -> str:
    """The service's id of a grid's set: a bundled name as it is, a folder uploaded (by content:
    one id however often)."""
    if primitive_set in known:
        return known[primitive_set]
    if comparison.scratch_character(primitive_set) is not None:
        raise ValueError(f"--via: {primitive_set} trains Scratch on the task itself (pre-training), which the "
                         "service does not do; compare it without --via")
    from imitation.learning.primitive_set import bundled_sets
    if primitive_set in bundled_sets() and not Path(primitive_set).exists():
        known[primitive_set] = primitive_set
    else:
        known[primitive_set] = client.upload_primitive_set(primitive_set)["id"]
    return known[primitive_set]


def train_via(client: Client, runs: list[tuple[comparison.Request, Path]], say=None) -> list[float | None]:
    """Make every run of the grid finished in its folder, training those that are not as jobs of
    the service; the minutes each job trained (None for a run that was there). A job that fails
    or is cancelled is a ValueError naming its folder, job and error."""
    from imitation.learning.primitive_set import resolve
    say = say or (lambda text: None)
    sets: dict[str, str] = {}
    waiting: dict[int, dict] = {}
    minutes: list[float | None] = [None] * len(runs)
    for i, (request, folder) in enumerate(runs):
        run = comparison.finished_run(RunFolder(folder))
        if run is not None:
            comparison.check_request(run, request)
            continue
        set_id = service_set(client, request.primitive_set, sets)
        body = dict(task=request.task, primitive_set=set_id, budget=request.budget, mode=request.mode,
                    seed=request.seed, preset=request.preset, overrides=dict(request.overrides), start=request.start,
                    metadata={"compare": str(Path(folder).resolve())[-1000:]},
                    idempotency_key=idempotency_key(request, set_id, folder))
        while True:
            try:
                job = client.submit(**body)
                break
            except ServiceError as e:
                if e.status != 429:  # a full queue: wait for the jobs before this one
                    raise ValueError(f"{folder}: the service refused the run: {e}") from None
                say(f"the service's queue is full; waiting ({len(waiting)} jobs submitted)")
                time.sleep(WAIT_S * 5)
        say(f"[{i + 1}/{len(runs)}] {folder}: job {job['id']} ({job['status']})")
        waiting[i] = job
    while waiting:
        for i, job in list(waiting.items()):
            job = client.job(job["id"])
            if job["status"] not in TERMINAL:
                continue
            del waiting[i]
            request, folder = runs[i]
            if job["status"] != "succeeded":
                error = job.get("error") or {}
                raise ValueError(f"{folder}: job {job['id']} {job['status']}"
                                 + (f": {error.get('code')}: {error.get('message')}" if error else ""))
            fetch(client, job, Path(folder), resolve(request.primitive_set))
            minutes[i] = job_minutes(job)
            say(f"{folder}: job {job['id']} succeeded, downloaded ({len(waiting)} to go)")
        if waiting:
            time.sleep(WAIT_S)
    return minutes


def fetch(client: Client, job: dict, folder: Path, set_folder: Path) -> None:
    """The job's artifact into ``folder``/gating/ (its manifest naming ``set_folder``) and its
    metrics into ``folder``; the manifest last, so that a folder with one holds the rest."""
    from imitation.learning.transfer import weights_sha256
    run = RunFolder(folder)
    run.gating.mkdir(parents=True, exist_ok=True)
    client.download(job["id"], names.METRICS, run.metrics)
    for name in (names.GATING_WEIGHTS, names.GATING_PRIMITIVES):
        if name in job["artifacts"]:
            client.download(job["id"], name, run.gating / name)
    staged = client.download(job["id"], names.GATING_MANIFEST, run.gating / f".{names.GATING_MANIFEST}.job")
    manifest = json.loads(staged.read_text())
    staged.unlink()
    trained_over = manifest["primitive_set"]["sha256"]
    if trained_over != weights_sha256(set_folder):
        raise ValueError(f"{folder}: job {job['id']} trained over another set (SHA-256 {trained_over[:12]}...) "
                         f"than {set_folder}")
    manifest["primitive_set"].update(path=str(set_folder), name=set_folder.name)
    manifest["service_job"] = {"url": client.url, "id": job["id"]}
    atomic_write_text(run.gating / names.GATING_MANIFEST, json.dumps(manifest, indent=2) + "\n")


def job_minutes(job: dict) -> float | None:
    if not job.get("started_at") or not job.get("finished_at"):
        return None
    seconds = (datetime.fromisoformat(job["finished_at"]) - datetime.fromisoformat(job["started_at"])).total_seconds()
    return seconds / 60
