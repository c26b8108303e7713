"""Benchmark: the Ray executor's overhead against the local worker pool, in the same run.

Starts a one-node Ray cluster on this machine (``ray.cluster_utils.Cluster``: os.cpu_count()
CPUs, 100 MB of object store) and two real ``primo serve`` processes on loopback, one with
``--executor local --workers 1`` and one with ``--executor ray``, over fresh data dirs. Submits
the same small heading job to each in turn, ``--repeats`` times (local, ray, local, ray, ...,
so that a change in the machine's load falls on both), the Ray job asking for every CPU so that
both train with as many torch threads. From each job's events (server timestamps):

- samples/s while training: (samples of the last progress event - of the first) / (their time
  apart): the training as the service sees it, progress transport included, start-up not;
- end to end: the budget / (finished - submitted), start-up included;
- submit to first progress event: the time to the first iteration's figures in the store
  (a worker process or a Ray actor started, torch and MuJoCo imported, the env built).

Prints each figure per executor (the median over repeats), the Ray/local ratio of samples/s
(target >= 0.9), and the machine. Everything is torn down at the end (servers, cluster).

Run from the repository root:  .venv/bin/python bench/ray_overhead.py [--budget 10240] [--repeats 2] [--json]
"""
import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

import httpx  # noqa: E402

HOST = "127.0.0.1"
OVERRIDES = {"num_envs": 16, "steps_per_env": 32, "minibatch": 256, "epochs": 1}


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def serve(data: Path, *flags: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    log = open(data.with_suffix(".log"), "wb")
    proc = subprocess.Popen([sys.executable, "-m", "primo", "serve", "--port", str(port), "--data-dir", str(data),
                             "--log-level", "warning", *flags], cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://{HOST}:{port}"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"primo serve {' '.join(flags)} exited: {data.with_suffix('.log').read_text()}")
        try:
            if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise SystemExit(f"primo serve {' '.join(flags)} did not answer in 120 s")


def seconds(stamp: str) -> float:
    return datetime.fromisoformat(stamp).timestamp()


def run_job(url: str, budget: int, resources: dict | None, seed: int) -> dict:
    body = {"task": "heading", "primitive_set": "humanoid", "budget": budget, "seed": seed, "overrides": OVERRIDES}
    if resources:
        body["resources"] = resources
    job = httpx.post(f"{url}/v1/jobs", json=body, timeout=30).raise_for_status().json()
    deadline = time.monotonic() + 1800
    while job["status"] not in ("succeeded", "failed", "cancelled"):
        if time.monotonic() > deadline:
            raise SystemExit(f"job {job['id']} did not finish in 30 minutes")
        time.sleep(0.5)
        job = httpx.get(f"{url}/v1/jobs/{job['id']}", timeout=30).json()
    if job["status"] != "succeeded":
        raise SystemExit(f"job {job['id']} {job['status']}: {job['error']}")
    events = httpx.get(f"{url}/v1/jobs/{job['id']}/events", params={"limit": 1000}, timeout=30).json()["items"]
    progress = [e for e in events if e["type"] == "progress"]
    first, last = progress[0], progress[-1]
    submitted = seconds(job["created_at"])
    return {"samples_per_s": (last["data"]["samples"] - first["data"]["samples"])
            / (seconds(last["created_at"]) - seconds(first["created_at"])),
            "end_to_end_samples_per_s": budget / (seconds(job["finished_at"]) - submitted),
            "first_progress_s": seconds(first["created_at"]) - submitted}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=positive_int, default=20 * 512,
                        help="environment steps per job (default 10240: 20 iterations of 16 x 32)")
    parser.add_argument("--repeats", type=positive_int, default=2, help="jobs per executor (default 2)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    import ray
    from ray.cluster_utils import Cluster
    cpus = os.cpu_count() or 1
    results = {"local": [], "ray": []}
    procs = []
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": cpus, "object_store_memory": 100 * 2 ** 20})
    try:
        with tempfile.TemporaryDirectory() as tmp:
            local, local_url = serve(Path(tmp) / "local", "--executor", "local", "--workers", "1")
            procs.append(local)
            remote, ray_url = serve(Path(tmp) / "ray", "--executor", "ray", "--ray-address", cluster.address)
            procs.append(remote)
            for i in range(args.repeats):
                results["local"].append(run_job(local_url, args.budget, None, i))
                results["ray"].append(run_job(ray_url, args.budget, {"cpus": cpus}, i))
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
        ray.shutdown()
        cluster.shutdown()
    summary = {name: {k: statistics.median(r[k] for r in runs) for k in runs[0]} for name, runs in results.items()}
    ratio = summary["ray"]["samples_per_s"] / summary["local"]["samples_per_s"]
    report = {"budget": args.budget, "repeats": args.repeats, "overrides": OVERRIDES, "runs": results,
              "median": summary, "ray_over_local_samples_per_s": ratio, "target": 0.9,
              "machine": machine_info("torch", "mujoco", "ray")}
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"heading job, {args.budget} samples ({OVERRIDES['num_envs']} envs x {OVERRIDES['steps_per_env']} steps per "
          f"iteration), median of {args.repeats} per executor:")
    for name in ("local", "ray"):
        s = summary[name]
        print(f"  {name:5s}  {s['samples_per_s']:7.0f} samples/s training, {s['end_to_end_samples_per_s']:6.0f} "
              f"end to end, first progress {s['first_progress_s']:.1f} s after submission")
    print(f"  ray / local samples/s: {ratio:.2f} (target >= 0.9)")
    m = report["machine"]
    print(f"machine: {m['cpu']}, {m['cpu_count']} cores, load average {m['load_average_1min']}, ray {m['ray']}")


if __name__ == "__main__":
    main()
