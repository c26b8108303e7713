"""Benchmark: the job service under load, on loopback only.

Starts a real ``primo serve`` (127.0.0.1, a fresh data dir, one worker) and a training job that
runs throughout (a heading job, cancelled at the end), then measures, bounded in count and time:

1. mixed GETs from several threads (health, job list, one job, its events, its learning curve,
   sets, tasks): requests/s, p50 and p99 latency, errors;
2. the same with ``--streams`` idle SSE clients open on a queued job (no events: they only
   wait), and the server process's CPU (its own, not the worker's) over ``--idle-s`` seconds with
   and without them: the ratio of the two p99s and the CPU they cost;
3. an idempotency burst: ``--burst`` parallel submissions with one Idempotency-Key must make one
   job (one 201, the rest 200 with the same id).

``--source DIR`` runs the server from another checkout (e.g. an older commit unpacked with
``git archive``) to compare before and after on the same machine in the same session.

Run from the repository root:  .venv/bin/python bench/service_load.py [--requests 3000] [--threads 12]
                                   [--streams 200] [--burst 100] [--json]
"""
import argparse
import concurrent.futures
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

import httpx  # noqa: E402
import numpy as np  # noqa: E402

HOST = "127.0.0.1"  # loopback only: this benchmark never listens on or talks to another machine
JOB = {"task": "heading", "primitive_set": "humanoid", "budget": 50_000_000,
       "overrides": {"num_envs": 16, "steps_per_env": 32, "minibatch": 256, "epochs": 1}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Server:
    def __init__(self, source: Path, data: Path, streams: int):
        self.port = free_port()
        self.url = f"http://{HOST}:{self.port}"
        self.log = open(data.parent / "server.log", "wb")
        env = {k: v for k, v in os.environ.items() if k != "PRIMO_API_KEY"}
        args = [sys.executable, "-m", "primo", "serve", "--host", HOST, "--port", str(self.port), "--data-dir",
                str(data), "--workers", "1", "--max-queued", "1000", "--log-level", "warning"]
        if "--max-streams" in subprocess.run([*args[:4], "--help"], capture_output=True, text=True, cwd=source,
                                             env=env).stdout:
            args += ["--max-streams", str(streams + 64), "--max-streams-per-client", str(streams + 64)]
        self.proc = subprocess.Popen(args, cwd=source, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while True:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"primo serve did not start; see {self.log.name}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                time.sleep(0.2)

    def stop(self) -> None:
        self.proc.send_signal(2)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def mixed_gets(url: str, job_id: str, requests: int, threads: int, limit_s: float) -> dict:
    paths = ["/healthz", "/v1/jobs?limit=20", f"/v1/jobs/{job_id}", f"/v1/jobs/{job_id}/events?limit=100",
             f"/v1/jobs/{job_id}/learning-curve", "/v1/primitive-sets", "/v1/tasks"]
    latencies, errors, lock = [], [], threading.Lock()
    deadline = time.monotonic() + limit_s
    counter = iter(range(requests))

    def run():
        with httpx.Client(base_url=url, timeout=30) as client:
            for i in counter:
                if time.monotonic() > deadline:
                    return
                t = time.perf_counter()
                try:
                    status = client.get(paths[i % len(paths)]).status_code
                except httpx.HTTPError as e:
                    status = type(e).__name__
                took = time.perf_counter() - t
                with lock:
                    latencies.append(took)
                    if status != 200:
                        errors.append(status)

    start = time.perf_counter()
    workers = [threading.Thread(target=run) for _ in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    wall = time.perf_counter() - start
    ms = np.array(latencies) * 1000
    return {"requests": len(latencies), "threads": threads, "requests_per_s": round(len(latencies) / wall, 1),
            "p50_ms": round(float(np.percentile(ms, 50)), 1), "p99_ms": round(float(np.percentile(ms, 99)), 1),
            "errors": len(errors)}


def open_streams(url: str, job_id: str, n: int) -> list[socket.socket]:
    """``n`` SSE connections to ``job_id``, each read past its first event (so they are open)."""
    socks = []
    for _ in range(n):
        s = socket.create_connection((HOST, int(url.rsplit(":", 1)[1])), timeout=30)
        s.sendall(f"GET /v1/jobs/{job_id}/events/stream HTTP/1.1\r\nHost: {HOST}\r\n\r\n".encode())
        got = b""
        while b"event: queued" not in got:
            chunk = s.recv(65536)
            if not chunk:
                raise RuntimeError(f"stream {len(socks)} closed: {got[:300]!r}")
            got += chunk
        socks.append(s)
    return socks


def server_cpu(pid: int, seconds: float) -> float:
    """The server process's CPU use over ``seconds``, in percent of one core."""
    before, t = cpu_seconds(pid), time.monotonic()
    time.sleep(seconds)
    return round(100 * (cpu_seconds(pid) - before) / (time.monotonic() - t), 1)


def burst(url: str, n: int) -> dict:
    key = f"bench-{time.time_ns()}"
    body = {**JOB, "budget": 1000}

    def submit(_):
        with httpx.Client(base_url=url, timeout=60) as client:
            r = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": key})
            return r.status_code, r.json().get("id")

    with concurrent.futures.ThreadPoolExecutor(min(n, 32)) as pool:
        answers = list(pool.map(submit, range(n)))
    ids = {i for _, i in answers if i}
    statuses = sorted({s for s, _ in answers})
    return {"submissions": n, "jobs_made": len(ids), "statuses": {s: sum(a == s for a, _ in answers) for s in statuses}}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--requests", type=positive_int, default=3000, help="mixed GETs per round (default 3000)")
    p.add_argument("--threads", type=positive_int, default=12, help="client threads (default 12)")
    p.add_argument("--streams", type=positive_int, default=200, help="idle SSE clients (default 200)")
    p.add_argument("--idle-s", type=float, default=10.0, help="seconds of CPU measurement (default 10)")
    p.add_argument("--burst", type=positive_int, default=100, help="parallel submissions with one key (default 100)")
    p.add_argument("--limit-s", type=float, default=120.0, help="time bound of each GET round (default 120 s)")
    p.add_argument("--source", type=Path, default=REPO_ROOT, help="checkout to run the server from (default this one)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        server = Server(args.source.resolve(), Path(tmp) / "data", args.streams)
        try:
            with httpx.Client(base_url=server.url, timeout=30) as client:
                running = client.post("/v1/jobs", json=JOB).json()["id"]
                idle = client.post("/v1/jobs", json=JOB).json()["id"]  # stays queued behind it: no events
                deadline = time.monotonic() + 120
                while client.get(f"/v1/jobs/{running}").json()["samples"] == 0:
                    if time.monotonic() > deadline:
                        raise RuntimeError("the training job did not start")
                    time.sleep(0.5)
            results = {"machine": machine_info("fastapi", "uvicorn"), "source": str(args.source)}
            results["cpu_no_streams_pct"] = server_cpu(server.proc.pid, args.idle_s)
            results["gets"] = mixed_gets(server.url, running, args.requests, args.threads, args.limit_s)
            socks = open_streams(server.url, idle, args.streams)
            try:
                results["streams"] = len(socks)
                results["cpu_idle_streams_pct"] = server_cpu(server.proc.pid, args.idle_s)
                results["gets_with_streams"] = mixed_gets(server.url, running, args.requests, args.threads,
                                                          args.limit_s)
            finally:
                for s in socks:
                    s.close()
            results["p99_ratio_with_streams"] = round(results["gets_with_streams"]["p99_ms"]
                                                      / max(results["gets"]["p99_ms"], 1e-9), 2)
            results["idempotency_burst"] = burst(server.url, args.burst)
            with httpx.Client(base_url=server.url, timeout=30) as client:
                for job_id in (running, idle):
                    client.post(f"/v1/jobs/{job_id}/cancel")
        finally:
            server.stop()

    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    m = results["machine"]
    print(f"machine: {m['cpu']} ({m['cpu_count']} cores), python {m['python']}, fastapi {m['fastapi']}, "
          f"uvicorn {m['uvicorn']}; server from {results['source']}")
    for name in ("gets", "gets_with_streams"):
        g = results[name]
        print(f"{name}: {g['requests']} mixed GETs from {g['threads']} threads under a training job: "
              f"{g['requests_per_s']} req/s, p50 {g['p50_ms']} ms, p99 {g['p99_ms']} ms, {g['errors']} errors")
    print(f"server CPU: {results['cpu_no_streams_pct']}% of a core without streams, "
          f"{results['cpu_idle_streams_pct']}% with {results['streams']} idle SSE streams; "
          f"p99 with/without streams {results['p99_ratio_with_streams']}x")
    b = results["idempotency_burst"]
    print(f"idempotency burst: {b['submissions']} parallel submissions with one key -> {b['jobs_made']} job(s), "
          f"statuses {b['statuses']}")
    return 0 if b["jobs_made"] == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
