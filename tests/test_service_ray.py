"""The job service's Ray executor (`primo serve --executor ray`) on a real Ray cluster of two
nodes on this machine (``ray.cluster_utils.Cluster``: a head with no CPUs and two nodes of one
CPU each, 100 MB of object store apiece, shared by the tests of this module and shut down at
its end), with real `primo serve` processes and real tiny transfer training: two jobs on two
nodes, one cancelled, the other's artifact downloaded and evaluated; the service killed with
kill -9 and started again with three jobs in flight (one still training, one that finished
meanwhile, one whose actor died meanwhile); a node killed mid-job, the job resumed on the other
node from the checkpoint it had shipped. Select them with ``-m ray``; they skip without Ray.
Also, without a cluster: the job's ``resources`` field, and `--executor ray` without Ray."""
from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import pytest
from conftest import REPO
from service_helpers import TINY, Server

from service.client import Client

try:
    import ray
except ImportError:  # the extra is not installed: the cluster tests skip
    ray = None

ITERATION = TINY["num_envs"] * TINY["steps_per_env"]  # 256 environment steps
EVERY_ITERATION = {**TINY, "checkpoint_every": ITERATION}  # a checkpoint shipped after every iteration
# A bound on each wait, not a speed figure: a resumed attempt (a fresh actor process on another
# node, torch and MuJoCo imported, the rest of the job) took over 120 s on 2 cores beside three
# other CPU-bound processes; it passes in about 30 s on a quiet machine.
TIMEOUT_S = 300.0


@pytest.fixture(scope="module")
def cluster():
    """A Ray cluster on this machine: a head without CPUs (no job lands there) and two nodes of
    one CPU each; this process joins it as a driver to look the jobs' actors up."""
    from ray.cluster_utils import Cluster
    scratch = set(Path(tempfile.gettempdir()).glob("primo-job_*"))
    store = 100 * 2 ** 20
    c = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 0, "object_store_memory": store,
        # A killed node is known dead within seconds, not the default half minute.
        "_system_config": {"health_check_period_ms": 1000, "health_check_failure_threshold": 5}})
    try:
        for _ in range(2):
            c.add_node(num_cpus=1, object_store_memory=store)
        c.wait_for_nodes()
        ray.init(address=c.address, namespace="primo", log_to_driver=False)
        yield c
    finally:
        ray.shutdown()
        c.shutdown()
        # Actors killed with their nodes leave their scratch folders (all nodes share this /tmp).
        for left in set(Path(tempfile.gettempdir()).glob("primo-job_*")) - scratch:
            shutil.rmtree(left, ignore_errors=True)


@pytest.fixture
def serve(cluster, tmp_path):
    """A factory of `primo serve --executor ray` processes over one data dir; all stopped at the end."""
    servers = []

    def start() -> Server:
        server = Server(tmp_path / "data", args=("--executor", "ray", "--ray-address", cluster.address)).start()
        servers.append(server)
        return server
    yield start
    for server in servers:
        server.stop()


def wait_for(what: str, check, timeout: float = TIMEOUT_S, every: float = 0.2):
    """``check()``'s first truthy value within ``timeout`` seconds, else a failure naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(every)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


def actor(job: dict, attempt: int):
    from service.executors.ray_executor import NAMESPACE, actor_name
    try:
        return ray.get_actor(actor_name(job["id"], attempt), namespace=NAMESPACE)
    except ValueError:
        return None


def node_of(job: dict, attempt: int = 1) -> str:
    """The Ray id of the node the job's attempt trains on, once its actor is up."""
    found = wait_for(f"{job['id']}'s attempt {attempt} on the cluster", lambda: actor(job, attempt))
    return ray.get(found.node.remote(), timeout=TIMEOUT_S)


def submit(client: Client, budget: int, **extra) -> dict:
    return client.submit("heading", "humanoid", budget=budget, overrides=EVERY_ITERATION, **extra)


def progressed(client: Client, job: dict, samples: int, shipped: bool = False) -> dict | None:
    """The job once it has done ``samples`` (and, with ``shipped``, its checkpoint is in the data dir)."""
    now = client.job(job["id"])
    if now["samples"] >= samples and (not shipped or "checkpoint.safetensors" in now["artifacts"]):
        return now
    return None


def finished(client: Client, job: dict) -> dict:
    return wait_for(f"{job['id']} to finish", lambda: (j := client.job(job["id"]))["status"] in
                    ("succeeded", "failed", "cancelled") and j)


def events(client: Client, job: dict) -> list[dict]:
    return client.events(job["id"], 0, 1000)


def assert_resumed(client: Client, job: dict, metrics_dir) -> None:
    """The job succeeded as attempt 2, resumed from a checkpoint (its first iteration after the
    new start is not the first), its metrics one row per iteration, none twice."""
    done = client.job(job["id"])
    assert done["status"] == "succeeded" and done["attempt"] == 2 and done["samples"] == job["budget"], done
    history = events(client, job)
    types = [e["type"] for e in history]
    assert types.count("started") == 2 and "requeued" in types, types
    second = max(i for i, t in enumerate(types) if t == "started")
    assert history[second]["data"]["attempt"] == 2 and history[second]["data"]["samples"] > 0
    first_after = next(e["data"] for e in history[second:] if e["type"] == "progress")
    assert first_after["iteration"] > 1, first_after  # from the shipped checkpoint, not from scratch
    with open(client.download(job["id"], "metrics.csv", metrics_dir), newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == list(range(1, job["budget"] // ITERATION + 1))


@pytest.mark.ray
@pytest.mark.skipif(ray is None, reason='needs Ray: pip install "primo[ray]"')
def test_two_jobs_on_two_nodes_one_cancelled_the_other_downloaded_and_evaluated(serve, tmp_path):
    from imitation.learning.transfer import evaluate_gating
    server = serve()
    with Client(server.url) as client:
        assert client.health()["workers"] == 3  # Ray nodes alive: the head and two
        too_big = submit(client, ITERATION, resources={"cpus": 4})
        short = submit(client, 4 * ITERATION, resources={"cpus": 1})
        r = subprocess.run([sys.executable, "-m", "primo", "jobs", "submit", "--url", server.url, "--task", "heading",
                            "--budget", str(400 * ITERATION), "--cpus", "1", "--json",
                            *[a for k, v in EVERY_ITERATION.items() for a in ("--override", f"{k}={v}")]],
                           capture_output=True, text=True, cwd=REPO, timeout=120)
        assert r.returncode == 0, r.stderr
        long = json.loads(r.stdout)
        assert short["resources"] == {"cpus": 1.0, "gpus": 0.0} == long["resources"]
        assert node_of(short) != node_of(long)  # one CPU each: one node each
        refused = finished(client, too_big)
        assert refused["status"] == "failed" and refused["error"]["code"] == "invalid_request", refused
        assert refused["error"]["message"].startswith("resources: the job asks for 4 CPUs"), refused

        wait_for("the long job's progress", lambda: progressed(client, long, ITERATION))
        client.cancel(long["id"])
        cancelled = finished(client, long)
        assert cancelled["status"] == "cancelled" and cancelled["samples"] < long["budget"]
        wait_for("the cancelled job's actor to be gone", lambda: actor(long, 1) is None, timeout=30)

        types = [e["type"] for e in client.follow(short["id"])]
        assert types[:2] == ["queued", "started"] and types[-1] == "succeeded" and "progress" in types, types
        done = client.job(short["id"])
        assert done["status"] == "succeeded" and done["attempt"] == 1 and done["samples"] == short["budget"]
        assert [e["seq"] for e in events(client, short)] == list(range(1, len(types) + 1))
        r = subprocess.run([sys.executable, "-m", "primo", "jobs", "download", short["id"], "--url", server.url,
                            "--out", str(tmp_path / "artifact")], capture_output=True, text=True, cwd=REPO,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        manifest = json.loads((tmp_path / "artifact" / "manifest.json").read_text())
        assert manifest["samples"] == short["budget"] and manifest["primitive_set"]["name"] == "humanoid"
        report = evaluate_gating(tmp_path / "artifact", episodes=2, num_envs=2, primitive_set="humanoid")
        assert 0 <= report["mean_reward_per_step"] <= 1


@pytest.mark.ray
@pytest.mark.skipif(ray is None, reason='needs Ray: pip install "primo[ray]"')
def test_a_killed_service_follows_collects_and_resumes_its_jobs_on_restart(serve, tmp_path):
    server = serve()
    with Client(server.url) as client:
        # short takes a node; the two halves share the other.
        short = submit(client, 10 * ITERATION, resources={"cpus": 1})
        node_of(short)
        on = submit(client, 14 * ITERATION, resources={"cpus": 0.5})
        lost = submit(client, 14 * ITERATION, resources={"cpus": 0.5})
        for job in (on, lost, short):
            wait_for(f"{job['id']} to ship a checkpoint", lambda job=job: progressed(client, job, ITERATION, True))
        assert [client.job(j["id"])["status"] for j in (short, on, lost)] == ["running"] * 3
    server.kill()
    r = subprocess.run([sys.executable, "-m", "primo", "serve", "--data-dir", str(tmp_path / "data")],
                       capture_output=True, text=True, cwd=REPO, timeout=60)  # a local pool would rerun them
    assert r.returncode == 1 and "3 job(s)" in r.stderr and "--executor ray" in r.stderr, r.stderr
    ray.kill(actor(lost, 1))  # its node's trouble while no server ran
    wait_for("the short job to finish with no server", lambda: ray.get(
        actor(short, 1).poll.remote({}), timeout=TIMEOUT_S)["state"] == "succeeded", every=1.0)
    assert ray.get(actor(on, 1).poll.remote({}), timeout=TIMEOUT_S)["state"] == "training"  # to be followed on

    server = serve()
    with Client(server.url) as client:
        for job in (short, on, lost):
            assert finished(client, job)["status"] == "succeeded", client.job(job["id"])
        for job in (short, on):  # followed on, or collected: the attempt it was, never run again
            done = client.job(job["id"])
            assert done["attempt"] == 1 and done["samples"] == job["budget"]
            assert [e["type"] for e in events(client, job)].count("started") == 1
        assert "gating.safetensors" in client.job(short["id"])["artifacts"]
        client.download(short["id"], "gating.safetensors", tmp_path)
        assert_resumed(client, lost, tmp_path)
        # the outcome is recorded before the attempt's actor is ended (a server dying between the two
        # keeps the result): a finished job's actors go right after, not with it
        wait_for("the finished jobs' actors to be gone", lambda: actor(lost, 1) is None and actor(lost, 2) is None
                 and actor(on, 1) is None, timeout=30)


@pytest.mark.ray
@pytest.mark.skipif(ray is None, reason='needs Ray: pip install "primo[ray]"')
def test_a_job_whose_node_dies_resumes_on_the_other_from_its_shipped_checkpoint(serve, cluster, tmp_path):
    server = serve()
    with Client(server.url) as client:
        job = submit(client, 12 * ITERATION)
        first = node_of(job)
        wait_for("a shipped checkpoint", lambda: progressed(client, job, 2 * ITERATION, True))
        doomed = next(n for n in cluster.worker_nodes if n.node_id == first)
        cluster.remove_node(doomed, allow_graceful=False)
        try:
            assert node_of(job, attempt=2) != first
            assert finished(client, job)["status"] == "succeeded"
            assert_resumed(client, job, tmp_path)
        finally:
            cluster.add_node(num_cpus=1, object_store_memory=100 * 2 ** 20)  # as the module found it


# --- without a cluster ---------------------------------------------------------------------

BAD_RESOURCES = [
    ({"cpus": 0}, "resources.cpus", "greater than 0"),
    ({"cpus": -1}, "resources.cpus", "greater than 0"),
    ({"cpus": "two"}, "resources.cpus", "must be a number, not a string"),
    ({"cpus": True}, "resources.cpus", "must be a number, not a boolean"),
    ({"gpus": -0.5}, "resources.gpus", "greater than or equal to 0"),
    ({"gpus": 65}, "resources.gpus", "less than or equal to 64"),
    ({"tpus": 1}, "resources.tpus", "unknown field"),
    ({"gpus": 1}, "resources.gpus", "runs its jobs' learners on the CPU"),  # a local server on the CPU
]


@pytest.mark.parametrize("resources,field,message", BAD_RESOURCES)
def test_bad_resources_are_a_422_naming_the_field(tmp_path, resources, field, message):
    from service.app import create_app
    from service.config import Settings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0))) as client:
        r = client.post("/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1000,
                                          "resources": resources})
        assert r.status_code == 422, r.text
        error = r.json()["error"]
        assert error["field"] == field and message in error["message"], error
        r = client.post("/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1000,
                                          "resources": {"cpus": 2.5}})
        assert r.status_code == 201 and r.json()["resources"] == {"cpus": 2.5, "gpus": 0.0}, r.text


def test_executor_ray_without_ray_installed_says_what_to_install(tmp_path):
    code = ("import sys; sys.modules['ray'] = None; from primo.cli import main; "
            f"sys.exit(main(['serve', '--data-dir', {str(tmp_path / 'data')!r}, '--executor', 'ray']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == ['primo serve: the ray executor needs Ray: pip install "primo[ray]"']
    assert not (tmp_path / "data").exists()


@pytest.mark.skipif(ray is None, reason='needs Ray: pip install "primo[ray]"')
def test_executor_ray_without_a_cluster_there_is_one_line_and_exit_1(tmp_path):
    from service_helpers import free_port
    r = subprocess.run([sys.executable, "-m", "primo", "serve", "--data-dir", str(tmp_path / "data"), "--executor",
                        "ray", "--ray-address", f"127.0.0.1:{free_port()}"], capture_output=True, text=True,
                       cwd=REPO, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().startswith("primo serve: error: cannot join the Ray cluster at 127.0.0.1:"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "data").exists()
