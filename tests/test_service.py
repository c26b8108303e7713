"""The job service's API and store, in process (FastAPI's TestClient, no worker processes: jobs
stay queued unless a test claims them through the store as a worker would)."""
import concurrent.futures
import io
import json
import shutil
import sqlite3
import time
import warnings
import zipfile

import pytest
from service_helpers import set_archive

from service.app import create_app
from service.config import Settings
from service.store import AlreadyFinished, JobStore, NotFound

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note on httpx versions
    from fastapi.testclient import TestClient

KEY = "s3cret-key"


@pytest.fixture
def service(tmp_path, humanoid_set):
    """(client, set id, data dir): a fresh service with the test's humanoid set uploaded."""
    settings = Settings(data_dir=tmp_path / "data", workers=0, max_queued=5)
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/primitive-sets", content=set_archive(humanoid_set),
                        headers={"Content-Type": "application/gzip"})
        assert r.status_code in (200, 201), r.text
        yield client, r.json()["id"], settings.data_dir


def job_body(set_id, **change):
    return {"task": "heading", "primitive_set": set_id, "budget": 1000, "overrides": {"num_envs": 8}, **change}


def submit(client, set_id, **change):
    r = client.post("/v1/jobs", json=job_body(set_id, **change))
    assert r.status_code == 201, r.text
    return r.json()


BAD_JOBS = [
    ({"task": "juggle"}, "task", "unknown transfer task 'juggle'"),
    ({"task": "holdout"}, "primitive_set", "the set is for the humanoid"),  # the Ant's task
    ({"primitive_set": "no-such-set"}, "primitive_set", "unknown primitive set 'no-such-set'"),
    ({"budget": -5}, "budget", "greater than or equal to 1"),
    ({"budget": 0}, "budget", "greater than or equal to 1"),
    ({"budget": "lots"}, "budget", "must be a number, not a string"),
    ({"mode": "everything"}, "mode", "'gating' or 'gating+primitives'"),
    ({"overrides": {"learning_rate": 1e-3}}, "overrides.learning_rate", "unknown or fixed setting"),
    ({"overrides": {"num_envs": 0}}, "overrides.num_envs", "greater than or equal to 1"),
    ({"preset": "no_such_preset"}, "preset", "no_such_preset"),
    # A preset is a name, never a path: no file is opened, so none leaks or is taken as a config.
    ({"preset": "/etc/passwd"}, "preset", "unknown preset '/etc/passwd'; known: fast,"),
    ({"preset": "../../imitation/presets/fast.toml"}, "preset", "unknown preset"),
    ({"preset": "fast_transfer.toml"}, "preset", "unknown preset"),
    ({"colour": "red"}, "colour", "unknown field"),
]


@pytest.mark.parametrize("change, field, message", BAD_JOBS, ids=[b[1] + ":" + str(b[0]) for b in BAD_JOBS])
def test_bad_jobs_are_422_naming_the_field(service, change, field, message):
    client, set_id, _ = service
    r = client.post("/v1/jobs", json=job_body(set_id, **change))
    assert r.status_code == 422, r.text
    error = r.json()["error"]
    assert error["field"] == field and error["message"].startswith(f"{field}: ") and message in error["message"]
    assert client.get("/v1/jobs").json()["items"] == []


def test_a_preset_path_to_a_pipe_or_a_valid_toml_is_refused_without_opening_it(service, tmp_path):
    """A named pipe blocked a threadpool thread for ever when the preset was opened as a path;
    a TOML file anywhere on disk was taken as the job's config. Both are 422 at once now."""
    import os
    client, set_id, _ = service
    pipe = tmp_path / "pipe.toml"
    os.mkfifo(pipe)
    toml = tmp_path / "mine.toml"
    toml.write_text('policy = "mcp"\nclip = 0.3\n')
    for preset in (str(pipe), str(tmp_path / "pipe"), str(toml)):
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            r = pool.submit(client.post, "/v1/jobs", json=job_body(set_id, preset=preset)).result(timeout=30)
        assert r.status_code == 422 and r.json()["error"]["field"] == "preset", r.text
        assert "clip" not in r.text and "policy" not in r.text
    assert client.get("/v1/jobs").json()["items"] == []


def test_the_bundled_ant_set_takes_holdout_jobs(service):
    client, _, _ = service
    assert client.get("/v1/primitive-sets/ant").json()["manifest"]["task"] == "direction"
    assert client.post("/v1/jobs", json=job_body("ant", task="holdout")).status_code == 201
    r = client.post("/v1/jobs", json=job_body("ant", task="heading"))
    assert r.status_code == 422 and r.json()["error"]["field"] == "primitive_set"


def test_bad_requests_answer_with_the_right_status_and_a_clear_message(service):
    client, set_id, _ = service
    job = submit(client, set_id)
    client.post(f"/v1/jobs/{job['id']}/cancel")
    cases = [
        ("POST", "/v1/jobs", {"content": b"{not json", "headers": {"Content-Type": "application/json"}},
         422, "validation_error", "body: not valid JSON"),
        ("POST", "/v1/jobs", {"content": b" " * (2 ** 20 + 1), "headers": {"Content-Type": "application/json"}},
         413, "payload_too_large", "over the limit of 1048576 bytes"),
        ("GET", "/v1/jobs/job_unknown", {}, 404, "not_found", "no job 'job_unknown'"),
        ("POST", "/v1/jobs/job_unknown/cancel", {}, 404, "not_found", "no job 'job_unknown'"),
        ("GET", "/v1/jobs/job_unknown/events", {}, 404, "not_found", "no job 'job_unknown'"),
        ("POST", f"/v1/jobs/{job['id']}/cancel", {}, 409, "conflict", "has cancelled already"),
        ("GET", f"/v1/jobs/{job['id']}/artifacts/jobs.sqlite3", {}, 404, "not_found", "no artifact 'jobs.sqlite3'"),
        ("GET", f"/v1/jobs/{job['id']}/artifacts/gating.safetensors", {}, 404, "not_found", "no gating.safetensors yet"),
        ("GET", "/v1/jobs?status=lost", {}, 422, "validation_error", "status: Input should be"),
        ("GET", "/v1/jobs?cursor=abc", {}, 422, "validation_error", "cursor: "),
        ("GET", f"/v1/jobs/{job['id']}/events/stream", {"headers": {"Last-Event-ID": "x"}},
         422, "validation_error", "Last-Event-ID: not an event sequence number"),
        ("GET", "/v1/primitive-sets/nope", {}, 404, "not_found", "no primitive set 'nope'"),
        ("POST", "/v1/primitive-sets", {"content": b"not an archive"}, 422, "invalid_primitive_set",
         "not a zip, tar or tar.gz archive"),
    ]
    for method, path, kwargs, status, code, message in cases:
        r = client.request(method, path, **kwargs)
        assert r.status_code == status, (path, r.text)
        error = r.json()["error"]
        assert error["code"] == code and message in error["message"], (path, error)


def test_the_api_key_is_required_when_set(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, workers=0, api_key=KEY))) as client:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"X-API-Key": "wrong"}, {"Authorization": KEY},
                        {"Authorization": f"Basic {KEY}"}):
            r = client.get("/v1/jobs", headers=headers)
            assert r.status_code == 401, headers
            assert r.json()["error"]["code"] == "unauthorized" and "API key" in r.json()["error"]["message"]
            assert r.headers["WWW-Authenticate"] == "Bearer"
        # Refused before the body is looked at: no validation error leaks out.
        assert client.post("/v1/jobs", content=b"{", headers={"Content-Type": "application/json"}).status_code == 401
        for headers in ({"Authorization": f"Bearer {KEY}"}, {"authorization": f"bearer {KEY}"}, {"X-API-Key": KEY}):
            assert client.get("/v1/jobs", headers=headers).status_code == 200, headers
        assert client.get("/healthz").status_code == 200  # liveness needs no key
        assert client.get("/docs").status_code == 200


def test_an_upload_is_checked_against_its_manifest_and_stored_by_content(service, humanoid_set, tmp_path):
    client, set_id, data = service
    assert set_id.startswith("humanoid-")
    again = client.post("/v1/primitive-sets", content=set_archive(humanoid_set, prefix="set/"))
    assert again.status_code == 200 and again.json()["id"] == set_id  # same content, one folder deep: same set
    shown = client.get(f"/v1/primitive-sets/{set_id}").json()
    manifest = json.loads((humanoid_set / "manifest.json").read_text())
    assert shown["manifest"]["k"] == manifest["k"] == shown["k"] and shown["character"] == "humanoid"
    assert not shown["bundled"] and (data / "primitive_sets" / set_id / "primitives.safetensors").is_file()
    assert set_id in [s["id"] for s in client.get("/v1/primitive-sets").json()["items"]]

    broken = dict(manifest, state_size=manifest["state_size"] + 1)  # the tensors no longer fit
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("manifest.json", json.dumps(broken))
        z.write(humanoid_set / "primitives.safetensors", "primitives.safetensors")
    r = client.post("/v1/primitive-sets", content=buf.getvalue(), headers={"Content-Type": "application/zip"})
    assert r.status_code == 422 and "primitive_encoder.0.weight" in r.json()["error"]["message"]
    assert str(data) not in r.json()["error"]["message"]  # the server's folders are not the uploader's business

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("manifest.json", json.dumps(dict(manifest, character="../../escape")))
        z.write(humanoid_set / "primitives.safetensors", "primitives.safetensors")
    r = client.post("/v1/primitive-sets", content=buf.getvalue(), headers={"Content-Type": "application/zip"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "manifest.character"
    assert not (data / "escape").exists() and not list(data.parent.glob("escape*"))

    for licence, status in ((5, 422), ("CC BY-NC 4.0 (a test's terms)", 201)):  # what its weights are under
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr("manifest.json", json.dumps(dict(manifest, licence=licence)))
            z.write(humanoid_set / "primitives.safetensors", "primitives.safetensors")
        r = client.post("/v1/primitive-sets", content=buf.getvalue(), headers={"Content-Type": "application/zip"})
        assert r.status_code == status and (status == 201 or "'licence'" in r.json()["error"]["message"]), r.text
    listed = {s["id"]: s for s in client.get("/v1/primitive-sets").json()["items"]}
    assert listed[r.json()["id"]]["licence"] == "CC BY-NC 4.0 (a test's terms)" and listed[set_id]["licence"] == manifest["licence"]

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("../manifest.json", "{}")
    r = client.post("/v1/primitive-sets", content=buf.getvalue())
    assert r.status_code == 422 and "only manifest.json" in r.json()["error"]["message"]
    assert not list((data / "primitive_sets").glob(".incoming-*"))


def test_an_uploaded_set_is_deleted_once_no_unfinished_job_needs_it(service, humanoid_set):
    client, set_id, data = service
    folder = data / "primitive_sets" / set_id
    job = submit(client, set_id)
    r = client.delete(f"/v1/primitive-sets/{set_id}")
    assert r.status_code == 409 and job["id"] in r.json()["error"]["message"] and folder.is_dir()
    r = client.delete("/v1/primitive-sets/humanoid")
    assert r.status_code == 409 and "bundled" in r.json()["error"]["message"]
    client.post(f"/v1/jobs/{job['id']}/cancel")
    assert client.delete(f"/v1/primitive-sets/{set_id}").status_code == 204
    assert not folder.exists() and not list((data / "primitive_sets").glob(".deleted-*"))
    assert client.get(f"/v1/primitive-sets/{set_id}").status_code == 404
    assert client.delete(f"/v1/primitive-sets/{set_id}").status_code == 404
    r = client.post("/v1/jobs", json=job_body(set_id))
    assert r.status_code == 422 and r.json()["error"]["field"] == "primitive_set"
    assert client.get(f"/v1/jobs/{job['id']}").json()["status"] == "cancelled"  # finished jobs stay
    again = client.post("/v1/primitive-sets", content=set_archive(humanoid_set))
    assert again.status_code == 201 and again.json()["id"] == set_id  # the same content, the same id


def test_an_upload_racing_the_deletion_of_the_same_set_ends_with_the_set_there(tmp_path, humanoid_set, monkeypatch):
    """The upload finds the set's folder, then a deletion of that set commits before the upload
    registers it: the upload moves its own copy in, rather than registering a vanished folder."""
    from service import primitive_sets
    store = JobStore(tmp_path / "db.sqlite3")
    store.init()
    first, _ = primitive_sets.store_upload(store, tmp_path / "primitive_sets", set_archive(humanoid_set))
    put, calls = store.put_primitive_set, []

    def deletion_in_between(*args):
        if not calls:
            store.delete_primitive_set(first["id"], lambda folder: shutil.rmtree(folder))
        calls.append(args)
        return put(*args)

    monkeypatch.setattr(store, "put_primitive_set", deletion_in_between)
    again, created = primitive_sets.store_upload(store, tmp_path / "primitive_sets", set_archive(humanoid_set))
    assert created and again["id"] == first["id"] and len(calls) == 2
    assert (tmp_path / "primitive_sets" / first["id"] / "primitives.safetensors").is_file()
    with pytest.raises(FileNotFoundError):
        put("humanoid-gone", tmp_path / "no-such-folder", False, {})


def test_a_job_for_a_set_deleted_after_validation_is_refused(store):
    with pytest.raises(NotFound):
        store.create_job({"primitive_set": "humanoid-000000000000"})
    assert store.list_jobs() == []


def test_idempotency_key_replays_the_same_job_and_refuses_another_body(service):
    client, set_id, _ = service
    first = client.post("/v1/jobs", json=job_body(set_id), headers={"Idempotency-Key": "k1"})
    replay = client.post("/v1/jobs", json=job_body(set_id), headers={"Idempotency-Key": "k1"})
    assert first.status_code == 201 and replay.status_code == 200 and replay.json() == first.json()
    other = client.post("/v1/jobs", json=job_body(set_id, budget=2000), headers={"Idempotency-Key": "k1"})
    assert other.status_code == 422 and other.json()["error"]["code"] == "idempotency_conflict"
    assert other.json()["error"]["field"] == "Idempotency-Key"
    new = client.post("/v1/jobs", json=job_body(set_id), headers={"Idempotency-Key": "k2"})
    assert new.status_code == 201 and new.json()["id"] != first.json()["id"]
    assert len(client.get("/v1/jobs").json()["items"]) == 2


def test_idempotency_keys_expire_and_go_with_their_job(store):
    first, created = store.create_job({"n": 1}, idempotency_key="k", request_hash="h", key_ttl_s=3600)
    assert created and store.create_job({"n": 1}, idempotency_key="k", request_hash="h",
                                        key_ttl_s=3600)[0]["id"] == first["id"]
    with store.connect() as conn:  # the key was made two hours ago
        conn.execute("UPDATE idempotency SET created_at = created_at - 7200")
    again, created = store.create_job({"n": 2}, idempotency_key="k", request_hash="other", key_ttl_s=3600)
    assert created and again["id"] != first["id"]  # forgotten: a new job, no conflict
    store.request_cancel(again["id"])
    store.delete_job(again["id"])
    assert store.create_job({"n": 2}, idempotency_key="k", request_hash="other")[1]  # the deleted job's key is gone


def test_a_store_from_before_key_expiry_is_upgraded(tmp_path):
    path = tmp_path / "old.sqlite3"
    with sqlite3.connect(path) as conn:  # the idempotency table as the first release made it
        conn.execute("CREATE TABLE idempotency (key TEXT PRIMARY KEY, request_hash TEXT NOT NULL, job_id TEXT NOT NULL)")
        conn.execute("INSERT INTO idempotency VALUES ('old', 'h', 'job_0')")
    store = JobStore(path)
    store.init()
    with store.connect() as conn:
        (created_at,) = conn.execute("SELECT created_at FROM idempotency WHERE key = 'old'").fetchone()
    assert abs(created_at - time.time()) < 60  # kept, and counted from the upgrade
    store.init()  # idempotent


def test_deleting_a_job_removes_it_and_its_files_only_once_it_has_finished(service):
    client, set_id, data = service
    job, other = submit(client, set_id), submit(client, set_id, seed=1)
    folder = data / "jobs" / job["id"]
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text("iteration,samples\n")
    r = client.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 409 and "cancel it" in r.json()["error"]["message"] and folder.exists()
    client.post(f"/v1/jobs/{job['id']}/cancel")
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert not folder.exists() and not list((data / "jobs").glob(".deleted-*"))
    assert client.get(f"/v1/jobs/{job['id']}").status_code == 404
    assert client.get(f"/v1/jobs/{job['id']}/events").status_code == 404
    r = client.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    assert [j["id"] for j in client.get("/v1/jobs").json()["items"]] == [other["id"]]


def test_concurrent_submissions_keep_their_order_and_ids(tmp_path, humanoid_set):
    settings = Settings(data_dir=tmp_path / "data", workers=0, max_queued=1000)
    with TestClient(create_app(settings)) as client:
        set_id = client.post("/v1/primitive-sets", content=set_archive(humanoid_set)).json()["id"]
        before = submit(client, set_id, metadata={"n": -1})
        with concurrent.futures.ThreadPoolExecutor(8) as pool:
            jobs = list(pool.map(lambda n: submit(client, set_id, metadata={"n": n}), range(40)))
        after = submit(client, set_id, metadata={"n": 40})
        listed = client.get("/v1/jobs?limit=200").json()["items"]
    assert len({j["id"] for j in jobs}) == 40
    assert [j["id"] for j in listed] == [before["id"], *sorted((j["id"] for j in jobs),
                                                               key=[x["id"] for x in listed].index), after["id"]]
    assert sorted(j["metadata"]["n"] for j in listed) == list(range(-1, 41))
    assert {j["id"]: j["metadata"] for j in listed} == {j["id"]: j["metadata"] for j in [before, *jobs, after]}
    created = [j["created_at"] for j in listed]
    assert created == sorted(created)  # the listing is the order in which the submissions were stored


def test_pagination_and_status_filter(service):
    client, set_id, _ = service
    ids = [submit(client, set_id, seed=i)["id"] for i in range(5)]
    client.post(f"/v1/jobs/{ids[1]}/cancel")
    client.post(f"/v1/jobs/{ids[3]}/cancel")
    pages, cursor = [], None
    while True:
        page = client.get("/v1/jobs", params={"limit": 2, **({"cursor": cursor} if cursor else {})}).json()
        pages.append([j["id"] for j in page["items"]])
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert pages == [ids[0:2], ids[2:4], ids[4:]]
    # Newest first, by the same cursors read the other way; a status filter keeps that order.
    pages, cursor = [], None
    while True:
        page = client.get("/v1/jobs", params={"limit": 2, "order": "newest", **({"cursor": cursor} if cursor else {})}).json()
        pages.append([j["id"] for j in page["items"]])
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert pages == [ids[:2:-1], ids[2:0:-1], ids[:1]]
    assert [j["id"] for j in client.get("/v1/jobs?status=cancelled&order=newest").json()["items"]] == [ids[3], ids[1]]
    r = client.get("/v1/jobs?order=latest")
    assert r.status_code == 422 and "order" in r.json()["error"]["message"]
    assert [j["id"] for j in client.get("/v1/jobs?status=cancelled").json()["items"]] == [ids[1], ids[3]]
    assert [j["id"] for j in client.get("/v1/jobs?status=queued&limit=2").json()["items"]] == [ids[0], ids[2]]
    events = client.get(f"/v1/jobs/{ids[1]}/events", params={"after": 1}).json()
    assert [e["type"] for e in events["items"]] == ["cancelled"] and events["next_cursor"] == "2"
    assert client.get(f"/v1/jobs/{ids[1]}/events", params={"after": 2}).json() == {"items": [], "next_cursor": None}
    # A type filter (repeatable) keeps the order and the cursors of the events it passes.
    only = client.get(f"/v1/jobs/{ids[1]}/events", params={"type": "cancelled"}).json()
    assert [(e["seq"], e["type"]) for e in only["items"]] == [(2, "cancelled")] and only["next_cursor"] == "2"
    both = client.get(f"/v1/jobs/{ids[1]}/events", params=[("type", "cancelled"), ("type", "queued")]).json()
    assert [e["type"] for e in both["items"]] == ["queued", "cancelled"]
    assert client.get(f"/v1/jobs/{ids[0]}/events", params={"type": "cancelled"}).json()["items"] == []
    bad = client.get(f"/v1/jobs/{ids[1]}/events", params={"type": "finished"})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "type.0"  # the list's element


def test_a_full_queue_answers_429_with_retry_after(service):
    client, set_id, data = service
    for i in range(5):
        submit(client, set_id, seed=i)
    r = client.post("/v1/jobs", json=job_body(set_id))
    assert r.status_code == 429 and r.headers["Retry-After"] == "10"  # no running job: the default wait
    assert r.json()["error"]["code"] == "queue_full"
    store = JobStore(data / "jobs.sqlite3")
    running = store.claim("w", 1, 60, 3)  # a worker takes one (a slot frees) and reports its ETA
    store.progress(running["id"], "w", 60, {"samples": 256, "eta_s": 42.3}, None)
    submit(client, set_id, seed=9)
    r = client.post("/v1/jobs", json=job_body(set_id))
    assert r.status_code == 429 and r.headers["Retry-After"] == "43"  # when the running job should end


def test_the_event_stream_honours_last_event_id_and_ends_with_the_job(service):
    client, set_id, data = service
    job = submit(client, set_id)
    assert job["last_event"] == 1  # its "queued" event
    store = JobStore(data / "jobs.sqlite3")
    claimed = store.claim("w", 1, 60, 3)
    store.progress(job["id"], "w", 60, {"samples": 256, "reward": 0.5, "eta_s": 3.0}, {"samples": 256})
    store.finish(job["id"], "w", "succeeded", {"samples": 1000}, result={"samples": 1000, "reward": 0.6})
    assert claimed["id"] == job["id"]

    def stream(**headers):
        with client.stream("GET", f"/v1/jobs/{job['id']}/events/stream", headers=headers) as r:
            assert r.headers["content-type"].startswith("text/event-stream")
            blocks = r.read().decode().strip().split("\n\n")
        events = [b for b in blocks if b.startswith("id:")]
        return [(int(b.split("\n")[0][4:]), b.split("\n")[1][7:], json.loads(b.split("\n")[2][6:])) for b in events]

    full = stream()
    assert [(seq, kind) for seq, kind, _ in full] == [(1, "queued"), (2, "started"), (3, "progress"), (4, "succeeded")]
    assert full[2][2]["data"] == {"samples": 256} and full[1][2]["data"]["attempt"] == 1
    assert [seq for seq, _, _ in stream(**{"Last-Event-ID": "2"})] == [3, 4]
    assert stream(**{"Last-Event-ID": "4"}) == []  # past the terminal event: the stream just ends
    shown = client.get(f"/v1/jobs/{job['id']}").json()
    assert shown["status"] == "succeeded" and shown["samples"] == 1000 and shown["reward"] == 0.6
    assert shown["eta_s"] == 0 and shown["attempt"] == 1 and shown["error"] is None
    assert shown["last_event"] == 4  # the newest seq, in the job and in its list
    assert client.get("/v1/jobs").json()["items"][0]["last_event"] == 4


# --- the store -------------------------------------------------------------------------

@pytest.fixture
def store(tmp_path):
    s = JobStore(tmp_path / "jobs.sqlite3")
    s.init()
    return s


def test_terminal_states_never_change(store):
    for final in ("succeeded", "failed", "cancelled"):
        row, _ = store.create_job({"n": final})
        job_id = row["id"]
        store.claim("w", 1, 60, 3)
        assert store.finish(job_id, "w", final, {}, error=("x", "y") if final == "failed" else None)
        before = dict(store.get_job(job_id))
        assert not store.finish(job_id, "w", "succeeded", {})
        assert store.progress(job_id, "w", 60, {"samples": 5}, {"samples": 5}) is None
        assert not store.renew(job_id, "w", 60) and not store.requeue(job_id, "w", "test")
        with pytest.raises(AlreadyFinished):
            store.request_cancel(job_id)
        assert store.claim("w2", 2, 60, 3) is None
        with store.connect() as conn, pytest.raises(sqlite3.IntegrityError, match="terminal state"):
            conn.execute("UPDATE jobs SET status = 'running' WHERE id = ?", (job_id,))
        assert dict(store.get_job(job_id)) == before
        assert [e["type"] for e in store.events(job_id)] == ["queued", "started", final]
    with store.connect() as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_each_job_is_claimed_by_one_worker(store):
    ids = {store.create_job({"n": i})[0]["id"] for i in range(30)}

    def work(worker):
        got = []
        while (job := store.claim(f"w{worker}", worker, 60, 3)) is not None:
            got.append(job["id"])
        return got

    with concurrent.futures.ThreadPoolExecutor(6) as pool:
        claimed = [j for got in pool.map(work, range(6)) for j in got]
    assert sorted(claimed) == sorted(ids)


def test_a_lost_worker_s_job_resumes_as_a_new_attempt_then_gives_up(store):
    job_id = store.create_job({})[0]["id"]
    assert store.claim("w1", 1, -1, 2)["attempt"] == 1  # a lease that has expired already
    store.progress(job_id, "w1", -1, {"samples": 512}, None)
    again = store.claim("w2", 2, 60, 2)
    assert again["id"] == job_id and again["attempt"] == 2 and again["lost"] == 1
    assert store.progress(job_id, "w1", 60, {"samples": 768}, None) is None  # the first worker lost it
    assert store.progress(job_id, "w2", 60, {"samples": 768}, None) == "running"
    assert [e["data"] for e in store.events(job_id) if e["type"] == "started"] == \
        [json.dumps({"attempt": 1, "samples": 0}), json.dumps({"attempt": 2, "samples": 512})]
    assert store.expire_leases(lambda pid: pid == 2) == 0 and store.expire_leases(lambda pid: False) == 1
    assert store.claim("w3", 3, -1, 2)["attempt"] == 3
    assert store.claim("w4", 4, 60, 2) is None  # lost a third time: failed, not retried
    failed = store.get_job(job_id)
    assert failed["status"] == "failed" and failed["error_code"] == "worker_lost"


def test_cancelling_a_running_job_and_a_graceful_requeue(store):
    a = store.create_job({})[0]["id"]
    b = store.create_job({})[0]["id"]
    store.claim("w", 1, 60, 3)
    assert store.request_cancel(a)["status"] == "cancelling"
    assert store.progress(a, "w", 60, {"samples": 256}, None) == "cancelling"  # the worker sees it, stops
    assert store.finish(a, "w", "cancelled", {"samples": 256})
    assert store.claim("w", 1, 60, 3)["id"] == b
    assert store.requeue(b, "w", "server shutdown") and store.get_job(b)["status"] == "queued"
    t = time.time()
    resumed = store.claim("w2", 2, 60, 3)
    assert resumed["id"] == b and resumed["attempt"] == 2 and resumed["lost"] == 0 and resumed["lease_expires"] > t
    assert [e["type"] for e in store.events(b)] == ["queued", "started", "requeued", "started"]


def test_uploads_have_their_own_body_limit_with_or_without_content_length(tmp_path, humanoid_set):
    archive = set_archive(humanoid_set)
    settings = Settings(data_dir=tmp_path, workers=0, upload_limit=len(archive) - 1, json_limit=len(archive) * 2)
    with TestClient(create_app(settings)) as client:
        for content in (archive, iter([archive[:1000], archive[1000:]])):  # the second one is sent chunked
            r = client.post("/v1/primitive-sets", content=content, headers={"Content-Type": "application/gzip"})
            assert r.status_code == 413 and r.json()["error"]["code"] == "payload_too_large"
        # A chunked JSON body under its limit is read and handed on whole.
        r = client.post("/v1/jobs", content=iter([b'{"task": "heading", ', b'"budget": 0}']),
                        headers={"Content-Type": "application/json"})
        assert r.status_code == 422 and r.json()["error"]["field"] == "primitive_set"


def test_bundled_sets_are_registered_at_start_under_their_names(tmp_path, humanoid_set, monkeypatch):
    from service import primitive_sets
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text("{}")
    monkeypatch.setattr(primitive_sets, "bundled_sets", lambda: {"humanoid": humanoid_set, "broken": broken})
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0))) as client:
        listed = client.get("/v1/primitive-sets").json()["items"]
        assert [(s["id"], s["bundled"]) for s in listed] == [("humanoid", True)]  # a broken one is skipped
        assert client.get("/v1/primitive-sets/humanoid").json()["manifest"]["character"] == "humanoid"
        assert client.post("/v1/jobs", json=job_body("humanoid")).status_code == 201
