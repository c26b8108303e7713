"""The job service end to end: a real `primo serve` on loopback, real worker processes, real
(tiny) transfer training; the client and the CLI against it; a server killed with kill -9 in
the middle of a job and started again."""
import json
import os
import select
import sqlite3
import subprocess
import sys
import time

import pytest
from conftest import REPO
from service_helpers import TINY, Server

from service.client import Client


def primo(*args, api_key=None):
    env = {k: v for k, v in os.environ.items() if k != "PRIMO_API_KEY"}
    if api_key:
        env["PRIMO_API_KEY"] = api_key
    r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO,
                       timeout=300, env=env)
    assert "Traceback" not in r.stderr, r.stderr
    return r


def worker_pids(data_dir) -> set[int]:
    with sqlite3.connect(data_dir / "jobs.sqlite3") as db:
        return {pid for (pid,) in db.execute("SELECT lease_pid FROM jobs WHERE lease_pid IS NOT NULL")}


def alive(pid: int) -> bool:
    from service.executors.local import process_alive
    return process_alive(pid)


def test_heading_job_from_submission_to_evaluated_artifact(tmp_path, humanoid_set):
    from imitation.learning.transfer import evaluate_gating
    key = "e2e-key"
    server = Server(tmp_path / "data", env={"PRIMO_API_KEY": key}).start()
    try:
        r = primo("jobs", "list", "--url", server.url)
        assert r.returncode == 1 and r.stderr.startswith("primo jobs: error: missing or wrong API key") and "(HTTP 401)" in r.stderr
        with Client(server.url, api_key=key) as client:
            r = primo("jobs", "upload", humanoid_set, "--url", server.url, "--json", api_key=key)
            assert r.returncode == 0, r.stderr  # a folder goes up as one tar.gz
            uploaded = json.loads(r.stdout)
            assert uploaded["id"].startswith("humanoid-") and not uploaded["bundled"]
            assert client.upload_primitive_set(humanoid_set)["id"] == uploaded["id"]  # by content: the same id
            from imitation.learning.primitive_set import bundled_sets
            assert {s["id"] for s in client.primitive_sets()} == set(bundled_sets()) | {uploaded["id"]}
            set_id = "humanoid"  # bundled: registered at start
            r = primo("jobs", "submit", "--url", server.url, "--task", "heading", "--primitive-set", set_id,
                      "--budget", "768", *[a for k, v in TINY.items() for a in ("--override", f"{k}={v}")],
                      "--metadata", "test=e2e", "--json", api_key=key)
            assert r.returncode == 0, r.stderr
            job = json.loads(r.stdout)
            assert job["status"] == "queued" and job["metadata"] == {"test": "e2e"} and job["overrides"] == TINY

            events = list(client.follow(job["id"]))
            types = [e["type"] for e in events]
            assert types[0] == "queued" and types[1] == "started" and types[-1] == "succeeded", types
            assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
            progress = [e["data"] for e in events if e["type"] == "progress"]
            assert progress and all(0 <= p["reward"] <= 1 and p["budget"] == 768 for p in progress)
            assert [p["samples"] for p in progress] == sorted(p["samples"] for p in progress)

            done = client.job(job["id"])
            assert done["status"] == "succeeded" and done["samples"] == 768 and done["attempt"] == 1
            assert {"gating.safetensors", "manifest.json", "checkpoint.safetensors"} <= set(done["artifacts"])
            assert [row["samples"] for row in client.learning_curve(job["id"])] == [256, 512, 768]

            r = primo("jobs", "download", job["id"], "--url", server.url, "--out", tmp_path / "artifact",
                      "--api-key", key)
            assert r.returncode == 0, r.stderr
            png = client.download(job["id"], "learning_curve.png", tmp_path)
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            shown = primo("jobs", "show", job["id"], "--url", server.url, api_key=key)
            assert "succeeded" in shown.stdout and "gating.safetensors" in shown.stdout
            later = client.submit("heading", set_id, 768, overrides=TINY)
            client.cancel(later["id"])
            listed = primo("jobs", "list", "--newest", "--limit", "1", "--url", server.url, api_key=key)
            assert later["id"] in listed.stdout and job["id"] not in listed.stdout, listed.stdout
            assert listed.stdout.rstrip().endswith(f"more: --newest --cursor {client.jobs(order='newest', limit=1)['next_cursor']}")
            oldest = primo("jobs", "list", "--limit", "1", "--url", server.url, api_key=key)
            assert job["id"] in oldest.stdout and later["id"] not in oldest.stdout
        manifest = json.loads((tmp_path / "artifact" / "manifest.json").read_text())
        assert manifest["task"] == "heading" and manifest["samples"] == 768
        report = evaluate_gating(tmp_path / "artifact", episodes=2, num_envs=2)
        assert 0 <= report["mean_reward_per_step"] <= 1 and report["mean_episode_length"] > 0
    finally:
        server.stop()


def test_a_job_survives_kill_9_of_the_server(tmp_path):
    data = tmp_path / "data"
    server = Server(data).start()
    budget = 3072  # ten iterations or more after the kill: the job is surely still running then
    try:
        with Client(server.url) as client:
            set_id = "humanoid"  # bundled: registered at start
            job = client.submit("heading", set_id, budget, overrides={**TINY, "checkpoint_every": 256})
            seen = []
            for event in client.follow(job["id"]):
                seen.append(event)
                if event["type"] == "progress" and event["data"]["samples"] >= 512:
                    break
        workers = worker_pids(data)
        assert workers
        server.kill()
        with sqlite3.connect(data / "jobs.sqlite3") as db:
            assert db.execute("SELECT status FROM jobs").fetchone() == ("running",)
        deadline = time.monotonic() + 10
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(alive(p) for p in workers), "a worker outlived its killed server"

        server = Server(data, port=server.port).start()
        with Client(server.url) as client:
            rest = list(client.follow(job["id"], after=seen[-1]["seq"]))
            events = client.events(job["id"], limit=1000)
            done = client.job(job["id"])
        assert rest[-1]["type"] == "succeeded"
        assert events == seen + rest  # nothing lost, nothing repeated, in order
        assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
        restarts = [e["data"] for e in events if e["type"] == "started"]
        assert [s["attempt"] for s in restarts] == [1, 2] and restarts[1]["samples"] >= 512
        assert done["status"] == "succeeded" and done["attempt"] == 2 and done["samples"] == budget
        after_restart = [e["data"]["samples"] for e in rest if e["type"] == "progress"]
        assert after_restart and min(after_restart) >= 512  # resumed from a checkpoint, not started over
        assert "gating.safetensors" in done["artifacts"]
    finally:
        server.stop()


def test_cli_without_a_server_prints_one_error_line(tmp_path):
    r = primo("jobs", "list", "--url", "http://127.0.0.1:9")
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("primo jobs: error: cannot reach the primo service")


@pytest.mark.parametrize("action, flags", [
    ("submit", ["--task", "--primitive-set", "--mode", "--budget", "--seed", "--preset", "--override", "--metadata",
                "--idempotency-key", "--watch", "--json"]),
    ("list", ["--status", "--limit", "--cursor", "--newest", "--json"]),
    ("show", ["--json"]), ("watch", ["--json"]), ("cancel", []), ("delete", []), ("delete-set", []),
    ("download", ["--file", "--out"]),
])
def test_jobs_help_explains_every_flag(action, flags):
    out = primo("jobs", action, "--help").stdout
    for flag in ["--url", "--api-key", *flags]:
        assert f"  {flag}" in out
    assert "--host" in primo("serve", "--help").stdout


def test_graceful_restart_requeues_and_cancel_stops_a_running_job(tmp_path):
    data = tmp_path / "data"
    server = Server(data).start()
    try:
        with Client(server.url) as client:
            set_id = "humanoid"  # bundled: registered at start
            running = client.submit("heading", set_id, 10 ** 6, overrides={**TINY, "checkpoint_every": 256})
            waiting = client.submit("heading", set_id, 10 ** 6, overrides=TINY)
            for event in client.follow(running["id"]):
                if event["type"] == "progress":
                    break
            assert client.job(waiting["id"])["status"] == "queued"  # one worker: one job at a time
            watch = subprocess.Popen([sys.executable, "-m", "primo", "jobs", "watch", running["id"], "--url", server.url],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            assert select.select([watch.stderr], [], [], 60)[0]  # its progress bar is up: it found the job
        t = time.monotonic()
        server.stop()  # SIGINT: the worker checkpoints and hands its job back
        assert server.proc.returncode == 0 and time.monotonic() - t < 30
        server = Server(data, port=server.port).start()  # the watcher reconnects to the same address
        with Client(server.url) as client:
            for event in client.follow(running["id"], after=client.events(running["id"], limit=1000)[-1]["seq"]):
                if event["type"] == "progress":
                    break
            assert client.cancel(waiting["id"])["status"] == "cancelled"
            r = primo("jobs", "cancel", running["id"], "--url", server.url)
            assert r.returncode == 0 and r.stdout.strip() == f"{running['id']}: cancelling"
            out, err = watch.communicate(timeout=120)
            assert watch.returncode == 1 and err.strip().endswith(f"primo jobs: error: job {running['id']} cancelled")
            done = client.job(running["id"])
            types = [e["type"] for e in client.events(running["id"], limit=1000)]
        assert done["status"] == "cancelled" and done["attempt"] == 2 and 0 < done["samples"] < 10 ** 6
        # The iteration under way when the cancel came still ends (and may report), then the job stops.
        assert types[:2] == ["queued", "started"] and types[-1] == "cancelled"
        assert set(types[types.index("cancelling") + 1:-1]) <= {"progress"} and len(types) - types.index("cancelling") <= 3
        assert types.count("requeued") == 1 and types.count("started") == 2
        assert types.index("requeued") < types.index("started", 2)
    finally:
        server.stop()


def test_two_workers_run_two_jobs_at_once_and_finished_jobs_and_sets_can_be_deleted(tmp_path, humanoid_set):
    data = tmp_path / "data"
    server = Server(data, workers=2).start()
    try:
        with Client(server.url) as client:
            jobs = [client.submit("heading", "humanoid", 768, seed=i, overrides=TINY) for i in range(3)]
            for job in jobs:
                assert list(client.follow(job["id"]))[-1]["type"] == "succeeded"
            spans = []
            for job in jobs:
                times = {e["type"]: e["created_at"] for e in client.events(job["id"], limit=1000)}
                spans.append((times["started"], times["succeeded"]))
            pids = worker_pids(data)
            # Every moment a job started, at most two were running (the pool's bound), and at
            # some moment two were (the pool really runs jobs side by side).
            running_at = [sum(s <= t < e for s, e in spans) for t, _ in spans]
            assert max(running_at) == 2, spans
            assert len(pids) == 2

            r = primo("jobs", "delete", jobs[0]["id"], "--url", server.url)
            assert r.returncode == 0 and r.stdout.strip() == f"{jobs[0]['id']}: deleted"
            assert not (data / "jobs" / jobs[0]["id"]).exists() and (data / "jobs" / jobs[1]["id"]).is_dir()
            assert [j["id"] for j in client.jobs()["items"]] == [j["id"] for j in jobs[1:]]
            r = primo("jobs", "delete", jobs[0]["id"], "--url", server.url)
            assert r.returncode == 1 and f"no job '{jobs[0]['id']}'" in r.stderr and "(HTTP 404)" in r.stderr

            uploaded = json.loads(primo("jobs", "upload", humanoid_set, "--url", server.url, "--json").stdout)["id"]
            r = primo("jobs", "delete-set", uploaded, "--url", server.url)
            assert r.returncode == 0 and r.stdout.strip() == f"{uploaded}: deleted"
            assert not (data / "primitive_sets" / uploaded).exists()
            r = primo("jobs", "delete-set", "humanoid", "--url", server.url)
            assert r.returncode == 1 and "bundled" in r.stderr and "(HTTP 409)" in r.stderr
    finally:
        server.stop()


def test_a_second_server_on_the_same_data_dir_refuses_to_start(tmp_path):
    """Two real `primo serve` processes over one data dir: the second exits at once with a clear
    message naming the first one's pid; once the first has stopped, the lock is free again.
    With PRIMO_API_KEY set, the docs stay public (they describe the API and hold no data) and
    /healthz shows the version; /v1 needs the key."""
    import httpx

    from primo import __version__
    data = tmp_path / "data"
    first = Server(data, env={"PRIMO_API_KEY": "k3y"}).start()
    try:
        second = subprocess.run([sys.executable, "-m", "primo", "serve", "--port", "9", "--data-dir", str(data)],
                                capture_output=True, text=True, cwd=REPO, timeout=120)
        assert second.returncode == 1 and "Traceback" not in second.stderr
        assert f"is in use by another primo serve (pid {first.proc.pid} " in second.stderr, second.stderr
        assert httpx.get(f"{first.url}/healthz").json()["version"] == __version__
        for path in ("/docs", "/redoc", "/openapi.json"):
            assert httpx.get(first.url + path).status_code == 200, path
        assert httpx.get(f"{first.url}/v1/jobs").status_code == 401
        assert httpx.get(f"{first.url}/v1/jobs", headers={"X-API-Key": "k3y"}).status_code == 200
    finally:
        first.stop()
    from service.lock import DataDirLock
    DataDirLock(data).acquire().release()  # the lock went with the first server
