"""A worker's job under write errors, in process through the real retry path (``run_job`` with
the real trainer and store): a folder unwritable for a moment and a store that cannot be written
for a moment cost retries, not the job; a lasting error fails it naming the path; a permanent
error fails it at once. Tests run as root, where chmod does not stop writes, so the error is
injected at ``os.replace``, through which every atomic write of a job's files goes."""
import errno
import json
import os
import sqlite3
import threading

import pytest

from imitation.learning import transfer as trainer
from service import primitive_sets
from service.executors import local as workers
from service.store import JobStore


@pytest.fixture
def claimed(tmp_path, monkeypatch):
    """(store, job row claimed by owner "w", jobs dir): a tiny heading job of one 64-step iteration."""
    monkeypatch.setattr(workers, "RETRY_FIRST_S", 0.01)
    store = JobStore(tmp_path / "jobs.sqlite3")
    store.init()
    primitive_sets.register_bundled(store)
    request = {"task": "heading", "primitive_set": "humanoid", "mode": "gating", "budget": 64, "seed": 0,
               "preset": "fast_transfer", "metadata": {},
               "overrides": {"num_envs": 4, "steps_per_env": 16, "minibatch": 64, "epochs": 1}}
    store.create_job(request)
    return store, store.claim("w", os.getpid(), 60, 3), tmp_path / "jobs"


def fail_writes_into(monkeypatch, folder, times: int, code=errno.EACCES):
    """Make the next ``times`` renames into ``folder`` fail with ``code`` (-1: for ever); returns the count list."""
    real, failed = os.replace, []

    def replace(src, dst, *args, **kwargs):
        if str(dst).startswith(str(folder)) and (times < 0 or len(failed) < times):
            failed.append(str(dst))
            raise PermissionError(code, os.strerror(code), str(src), None, str(dst))
        return real(src, dst, *args, **kwargs)
    monkeypatch.setattr(os, "replace", replace)
    return failed


def events(store, job_id):
    return [(r["type"], json.loads(r["data"])) for r in store.events(job_id, 0, 100)]


def test_a_folder_briefly_unwritable_and_a_store_briefly_locked_cost_retries_not_the_job(claimed, monkeypatch):
    store, job, jobs_dir = claimed
    failed = fail_writes_into(monkeypatch, jobs_dir / job["id"], times=2)
    real_finish, finish_failures = JobStore.finish, []

    def finish(self, *args, **kwargs):
        if len(finish_failures) < 2:
            finish_failures.append(1)
            raise sqlite3.OperationalError("database is locked")
        return real_finish(self, *args, **kwargs)
    monkeypatch.setattr(JobStore, "finish", finish)
    workers.run_job(store, trainer, job, "w", jobs_dir, threading.Event())

    row = store.get_job(job["id"])
    assert row["status"] == "succeeded", (row["error_code"], row["error_message"])
    assert row["samples"] >= 64 and len(failed) == 2 and len(finish_failures) == 2
    # An attempt may meet both failing writes (the trainer writes its log files again as it ends).
    retries = [data for kind, data in events(store, job["id"]) if kind == "retrying"]
    assert 1 <= len(retries) <= 2 and [r["retry"] for r in retries] == list(range(1, len(retries) + 1))
    assert all(str(jobs_dir / job["id"]) in r["error"] and "EACCES" in r["error"] for r in retries)
    assert (jobs_dir / job["id"] / "gating" / "gating.safetensors").is_file()


def test_a_lasting_write_error_fails_the_job_naming_the_path(claimed, monkeypatch):
    store, job, jobs_dir = claimed
    monkeypatch.setattr(workers, "WRITE_RETRIES", 1)
    failed = fail_writes_into(monkeypatch, jobs_dir / job["id"], times=-1, code=errno.ENOSPC)
    workers.run_job(store, trainer, job, "w", jobs_dir, threading.Event())
    row = store.get_job(job["id"])
    assert row["status"] == "failed" and row["error_code"] == "storage_unavailable"
    assert str(jobs_dir / job["id"]) in row["error_message"] and "No space left" in row["error_message"]
    assert "after 1 retries" in row["error_message"] and len(failed) >= 2
    assert [kind for kind, _ in events(store, job["id"])].count("retrying") == 1


def test_a_permanent_error_fails_the_job_at_once(claimed, monkeypatch):
    store, job, jobs_dir = claimed
    failed = fail_writes_into(monkeypatch, jobs_dir / job["id"], times=-1, code=errno.ENOTDIR)
    workers.run_job(store, trainer, job, "w", jobs_dir, threading.Event())
    row = store.get_job(job["id"])
    assert row["status"] == "failed" and row["error_code"] == "training_failed" and failed
    assert str(jobs_dir / job["id"]) in row["error_message"] and "retrying" not in [
        kind for kind, _ in events(store, job["id"])]


def test_a_stop_during_the_backoff_hands_the_job_back(claimed, monkeypatch):
    store, job, jobs_dir = claimed
    monkeypatch.setattr(workers, "RETRY_FIRST_S", 30.0)
    fail_writes_into(monkeypatch, jobs_dir / job["id"], times=-1)
    stop = threading.Event()
    threading.Timer(1.0, stop.set).start()
    workers.run_job(store, trainer, job, "w", jobs_dir, stop)
    assert store.get_job(job["id"])["status"] == "queued"
    assert [kind for kind, _ in events(store, job["id"])][-2:] == ["retrying", "requeued"]


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA: the job would train there")
def test_a_worker_on_cuda_without_a_gpu_fails_its_job_saying_so(claimed):
    """The service's machine chooses the device (``primo serve --device``), and a worker told
    cuda where torch sees none fails its job with that reason, not a traceback or a hang."""
    store, job, jobs_dir = claimed
    workers.run_job(store, trainer, job, "w", jobs_dir, threading.Event(), device="cuda")
    row = store.get_job(job["id"])
    assert row["status"] == "failed" and row["error_code"] == "training_failed", dict(row)
    assert "CUDA" in row["error_message"]


def test_primo_serve_refuses_an_unknown_backend_or_device_before_it_starts(tmp_path):
    import subprocess
    import sys
    for flags in (["--backend", "physx"], ["--device", "tpu"]):
        r = subprocess.run([sys.executable, "-m", "primo", "serve", "--data-dir", str(tmp_path / "data"), *flags],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 1 and "Traceback" not in r.stderr and flags[1] in r.stderr, r.stderr
        assert not (tmp_path / "data").exists()
