"""The job service under hostile input, in process: every failure is the documented error body
with the right status (out-of-range numbers, damaged archives, manifests of the wrong types, a
data dir that vanished, a bug), every number has a range, uploads are verified byte for byte."""
import gzip
import io
import json
import logging
import os
import shutil
import struct
import tarfile
import warnings
import zipfile

import pytest
from service_helpers import set_archive

from service.app import create_app
from service.config import Settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

INT64 = 2 ** 63


def _service(data_dir):
    with TestClient(create_app(Settings(data_dir=data_dir, workers=0)), raise_server_exceptions=False) as client:
        r = client.post("/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1000})
        assert r.status_code == 201, r.text
        yield client, data_dir, r.json()["id"]


@pytest.fixture
def service(tmp_path):
    """(client, data dir, job id): a service (no workers) with one queued job over the bundled set."""
    yield from _service(tmp_path / "data")


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """The same, shared by the table-driven tests, whose requests are all refused."""
    yield from _service(tmp_path_factory.mktemp("shared") / "data")


def assert_error(r, status, code, field=None, message=""):
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json")
    error = r.json()["error"]
    assert error["code"] == code and error["field"] == field and message in error["message"], error
    assert r.headers.get("X-Request-ID")


# --- numbers: every field has a range, non-finite numbers and booleans are refused --------

def raw(text: str) -> bytes:
    """A job body with a raw JSON fragment (NaN, Infinity, huge literals: what json.dumps won't write)."""
    return ('{"task": "heading", "primitive_set": "humanoid", ' + text + '}').encode()


BAD_NUMBERS = [
    # (body fragment, field, words of the message)
    ('"budget": true', "budget", "not a boolean"),
    ('"budget": 1e30', "budget", "less than or equal to 10000000000"),
    ('"budget": 10000000001', "budget", "less than or equal to 10000000000"),
    ('"budget": NaN', "budget", "finite"),
    ('"budget": Infinity', "budget", "finite"),
    ('"budget": 1e400', "budget", "finite"),  # json reads it as inf
    ('"budget": 1000.5', "budget", "whole number"),
    ('"budget": "1000"', "budget", "not a string"),
    ('"budget": 1000, "seed": true', "seed", "not a boolean"),
    ('"budget": 1000, "seed": -1', "seed", "greater than or equal to 0"),
    (f'"budget": 1000, "seed": {INT64}', "seed", f"less than or equal to {INT64 - 1}"),
    ('"budget": 1000, "overrides": {"num_envs": 1e9}', "overrides.num_envs", "less than or equal to 65536"),
    ('"budget": 1000, "overrides": {"num_envs": true}', "overrides.num_envs", "not a boolean"),
    ('"budget": 1000, "overrides": {"num_envs": null}', "overrides.num_envs", "not null"),
    ('"budget": 1000, "overrides": {"steps_per_env": 1e12}', "overrides.steps_per_env", "less than or equal to 65536"),
    ('"budget": 1000, "overrides": {"num_envs": 65536, "steps_per_env": 64}', "overrides.num_envs",
     "at most 1048576 samples"),
    ('"budget": 1000, "overrides": {"minibatch": 0}', "overrides.minibatch", "greater than or equal to 1"),
    ('"budget": 1000, "overrides": {"epochs": 1e9}', "overrides.epochs", "less than or equal to 100"),
    ('"budget": 1000, "overrides": {"gamma": 1e300}', "overrides.gamma", "less than or equal to 1"),
    ('"budget": 1000, "overrides": {"lam": -0.1}', "overrides.lam", "greater than or equal to 0"),
    ('"budget": 1000, "overrides": {"clip": NaN}', "overrides.clip", "finite"),
    ('"budget": 1000, "overrides": {"clip": 0}', "overrides.clip", "greater than 0"),
    ('"budget": 1000, "overrides": {"policy_lr": Infinity}', "overrides.policy_lr", "finite"),
    ('"budget": 1000, "overrides": {"value_lr": -Infinity}', "overrides.value_lr", "finite"),
    ('"budget": 1000, "overrides": {"momentum": 1.0}', "overrides.momentum", "less than 1"),
    ('"budget": 1000, "overrides": {"target_kl": 1e9}', "overrides.target_kl", "less than or equal to 100"),
    ('"budget": 1000, "overrides": {"checkpoint_every": 1e11}', "overrides.checkpoint_every", "less than or equal"),
    ('"budget": 1000, "overrides": {"normalize_advantages": 1}', "overrides.normalize_advantages", "boolean"),
    ('"budget": 1000, "overrides": {"optimizer": "rmsprop"}', "overrides.optimizer", "'sgd' or 'adam'"),
    ('"budget": 1000, "overrides": {"budget": 5}', "overrides.budget", "unknown or fixed setting"),
    ('"budget": 1000, "overrides": 5', "overrides", "valid dictionary"),
    ('"budget": 1000, "metadata": {"x": NaN}', "metadata.x", "not a finite number"),
    ('"budget": 1000, "metadata": {"x": Infinity}', "metadata.x", "not a finite number"),
    (f'"budget": 1000, "metadata": {{"x": {2 ** 53}}}', "metadata.x", "send it as a string"),
    ('"budget": 1000, "metadata": {"x": [1, 2]}', "metadata.x", "a string, a number, true, false or null"),
    ('"budget": 1000, "metadata": {"x": {"y": 1}}', "metadata.x", "a string, a number"),
    ('"budget": 1000, "metadata": {"x": "' + "a" * 1001 + '"}', "metadata.x", "longer than 1000"),
    ('"budget": 1000, "metadata": {' + ", ".join(f'"k{i}": {i}' for i in range(65)) + "}", "metadata",
     "at most 64"),
]


@pytest.mark.parametrize("fragment, field, message", BAD_NUMBERS, ids=[f"{b[1]}:{b[0][:50]}" for b in BAD_NUMBERS])
def test_numbers_out_of_range_non_finite_or_boolean_are_422_naming_the_field(shared, fragment, field, message):
    client, _, _ = shared
    r = client.post("/v1/jobs", content=raw(fragment), headers={"Content-Type": "application/json"})
    assert_error(r, 422, "validation_error", field, message)
    assert r.json()["error"]["message"].startswith(f"{field}: ")


@pytest.mark.parametrize("fragment", ['"budget": ' + "9" * 5000, '"budget": 5, "metadata": ' + "[" * 10 ** 5 + "]" * 10 ** 5],
                         ids=["5000 digits", "nested 100000 deep"])
def test_a_body_json_cannot_read_is_a_400_not_a_500(shared, fragment):
    client, _, _ = shared
    r = client.post("/v1/jobs", content=raw(fragment), headers={"Content-Type": "application/json"})
    assert_error(r, 400, "bad_request", None, "error parsing the body")


def test_the_ranges_are_in_the_openapi_schema(shared):
    client, _, _ = shared
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    overrides = schemas["Overrides"]["properties"]
    assert overrides["num_envs"]["maximum"] == 65536 and overrides["num_envs"]["minimum"] == 1
    assert overrides["gamma"]["maximum"] == 1 and overrides["clip"]["exclusiveMinimum"] == 0
    assert overrides["optimizer"]["enum"] == ["sgd", "adam"] and overrides["normalize_advantages"]["type"] == "boolean"
    assert set(overrides) >= {"num_envs", "steps_per_env", "minibatch", "epochs", "policy_lr", "value_lr", "gamma",
                              "lam", "clip", "momentum", "entropy_coef", "max_grad_norm", "target_kl", "obs_clip",
                              "checkpoint_every"}
    job = schemas["JobCreate"]["properties"]
    # FastAPI's OpenAPI model holds bounds as floats: 2**63 - 1 shows as 2**63
    assert job["budget"]["maximum"] == 10 ** 10 and job["seed"]["maximum"] == pytest.approx(INT64)


def test_metadata_and_overrides_come_back_exactly_as_given(service):
    client, _, _ = service
    metadata = {"int": 2 ** 53 - 1, "neg": -(2 ** 53 - 1), "float": 0.1, "whole_float": 3.0, "tiny": 5e-324,
                "yes": True, "none": None, "text": "ünïcode ✓", "empty": ""}
    r = client.post("/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1e6,
                                      "overrides": {"gamma": 1, "num_envs": 16.0}, "metadata": metadata})
    assert r.status_code == 201, r.text
    shown = json.loads(client.get(f"/v1/jobs/{r.json()['id']}").content)
    assert shown["metadata"] == metadata
    assert [type(v) for v in shown["metadata"].values()] == [type(v) for v in metadata.values()]  # 3.0 stays a float
    assert shown["budget"] == 1_000_000 and shown["overrides"] == {"gamma": 1.0, "num_envs": 16}


# --- out-of-range integers in queries and headers ---------------------------------------

def test_out_of_range_integers_in_queries_and_headers_are_422(shared):
    client, _, job = shared
    events, stream = f"/v1/jobs/{job}/events", f"/v1/jobs/{job}/events/stream"
    cases = [
        # (path, headers, status, code, field)
        (f"{events}?after={INT64}", {}, 422, "validation_error", "after"),
        (f"{events}?after={10 ** 30}", {}, 422, "validation_error", "after"),
        (f"{events}?after=-1", {}, 422, "validation_error", "after"),
        (f"{events}?after=\u0661", {}, 422, "validation_error", "after"),  # an Arabic-Indic digit
        (f"{stream}?after={INT64}", {}, 422, "validation_error", "after"),
        ("/v1/jobs?cursor=" + "9" * 40, {}, 422, "validation_error", "cursor"),
    ]
    for value in ("\u00b2", "\u0661\u0662", "9" * 5000, str(INT64), "-1", "1e3", ""):
        # '²' passes str.isdigit() but not int(); '١٢' passes both; neither is a sequence number
        cases.append((stream, {"Last-Event-ID": value.encode()}, 422, "validation_error",
                      "Last-Event-ID"))
    for path, headers, status, code, field in cases:
        assert_error(client.get(path, headers=headers), status, code, field)
    r = client.get(f"{events}?after={INT64 - 1}")
    assert r.status_code == 200 and r.json()["items"] == []
    assert_error(client.post("/v1/jobs", content=b"{}", headers={"Content-Length": "\u00b2".encode(),
                                                                 "Content-Type": "application/json"}),
                 400, "bad_request")


def test_every_answer_has_a_request_id_and_a_sane_client_id_is_kept(shared):
    client, _, _ = shared
    assert client.get("/healthz").headers["X-Request-ID"]
    assert client.get("/v1/jobs", headers={"X-Request-ID": "abc-123"}).headers["X-Request-ID"] == "abc-123"
    given = client.get("/v1/jobs", headers={"X-Request-ID": "two words"}).headers["X-Request-ID"]
    assert given != "two words" and len(given) == 16
    assert client.get("/v1/nope").headers["X-Request-ID"]


# --- the server's own faults: 503 with Retry-After, 500 from one handler ----------------

def test_a_data_dir_that_cannot_be_opened_is_503_with_retry_after(service, caplog):
    client, data, job = service
    shutil.rmtree(data)  # the disk went away: SQLite says "unable to open database file"
    with caplog.at_level(logging.ERROR, logger="primo.service"):
        for method, path in (("GET", "/v1/jobs"), ("GET", f"/v1/jobs/{job}"), ("GET", "/v1/primitive-sets"),
                             ("POST", "/v1/jobs"), ("GET", f"/v1/jobs/{job}/events/stream")):
            body = {"task": "heading", "primitive_set": "humanoid", "budget": 10} if method == "POST" else None
            r = client.request(method, path, json=body)
            assert_error(r, 503, "unavailable", None, "try again later")
            assert int(r.headers["Retry-After"]) > 0 and str(data) not in r.text
    rid = r.headers["X-Request-ID"]
    assert rid in r.json()["error"]["message"]
    assert any(rid in rec.getMessage() and "unable to open database file" in rec.getMessage() for rec in caplog.records)


def test_an_unexpected_exception_is_a_500_body_logged_with_its_request_id(service, monkeypatch, caplog):
    from service.store import JobStore

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")
    monkeypatch.setattr(JobStore, "list_jobs", broken)
    client, _, _ = service
    with caplog.at_level(logging.ERROR, logger="primo.service"):
        r = client.get("/v1/jobs", headers={"X-Request-ID": "req-42"})
    assert_error(r, 500, "internal_error", None, "request req-42")
    assert "a bug" not in r.text and "Traceback" not in r.text
    record = next(rec for rec in caplog.records if "req-42" in rec.getMessage())
    assert "RuntimeError: a bug" in record.getMessage() and record.exc_info is not None


# --- uploads: damaged archives, manifests of the wrong types, hashes ---------------------

def _files(humanoid_set, **manifest_change):
    manifest = json.loads((humanoid_set / "manifest.json").read_text())
    manifest.update(manifest_change)
    for key in [k for k, v in manifest_change.items() if v is ...]:
        del manifest[key]
    return {"manifest.json": json.dumps(manifest).encode(),
            "primitives.safetensors": (humanoid_set / "primitives.safetensors").read_bytes()}


def _zip(files, method=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method) as z:
        for name, data in files.items():
            z.writestr(name, data)
    return buf.getvalue()


def _tar(files, gz=False) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz" if gz else "w") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def _middle(body: bytes, n: int = 64, offset: float = 0.5) -> bytes:
    """``body`` with ``n`` random bytes written over it at ``offset`` of its length."""
    at = int(len(body) * offset)
    return body[:at] + os.urandom(n) + body[at + n:]


def _zip_patch(body: bytes, name: bytes, patch) -> bytes:
    """Patch the local and central headers of member ``name``: patch(header bytearray, central?)."""
    out = bytearray(body)
    for sig, central in ((b"PK\x03\x04", False), (b"PK\x01\x02", True)):
        at = out.find(sig)
        while at >= 0:
            name_at, length_at = (at + 46, at + 28) if central else (at + 30, at + 26)
            (length,) = struct.unpack_from("<H", out, length_at)
            if bytes(out[name_at:name_at + length]) == name:
                patch(out, at, central)
            at = out.find(sig, at + 4)
    return bytes(out)


def _set_flag(bit):
    def patch(out, at, central):
        offset = at + (8 if central else 6)
        struct.pack_into("<H", out, offset, struct.unpack_from("<H", out, offset)[0] | bit)
    return patch


def _set_size(delta):
    def patch(out, at, central):
        offset = at + (24 if central else 22)
        struct.pack_into("<I", out, offset, struct.unpack_from("<I", out, offset)[0] + delta)
    return patch


def _stored_crc_damage(files) -> bytes:
    body = _zip(files, zipfile.ZIP_STORED)
    at = body.find(b"PK\x03\x04", body.find(b"primitives.safetensors") - 40)
    data_at = at + 30 + len(b"primitives.safetensors") + 1000
    return body[:data_at] + bytes(b ^ 0xFF for b in body[data_at:data_at + 8]) + body[data_at + 8:]


W = b"primitives.safetensors"
BAD_UPLOADS = [
    # (case, builder(files) -> body, field, words of the message)
    ("tar.gz with 64 random bytes in the middle", lambda f: _middle(_tar(f, gz=True)), "archive", "gzip stream"),
    ("tar.gz with a damaged trailer CRC", lambda f: (lambda b: b[:-8] + bytes(4) + b[-4:])(_tar(f, gz=True)),
     "archive", "damaged"),
    ("tar.gz with a damaged trailer length", lambda f: (lambda b: b[:-4] + bytes(4))(_tar(f, gz=True)),
     "archive", "damaged"),
    ("truncated tar.gz", lambda f: _tar(f, gz=True)[:-100], "archive", "truncated"),
    ("tar.gz with junk after it", lambda f: _tar(f, gz=True) + b"junk", "archive", "other than gzip"),
    ("tar with random bytes in the weights", lambda f: _middle(_tar(f), 64, 0.6), "primitives.safetensors",
     "does not match the manifest"),
    ("truncated tar", lambda f: _tar(f)[:len(_tar(f)) * 3 // 4], "archive", ""),
    ("zip with a bad CRC", _stored_crc_damage, "primitives.safetensors", "CRC"),
    ("zip with corrupt deflate data", lambda f: _middle(_zip(f), 64, 0.5), "primitives.safetensors", "damaged"),
    ("zip with an encrypted member", lambda f: _zip_patch(_zip(f), W, _set_flag(0x1)), "primitives.safetensors",
     "encrypted"),
    ("zip with bzip2 compression", lambda f: _zip(f, zipfile.ZIP_BZIP2), "manifest.json", "unsupported compression"),
    ("zip with a declared size too small", lambda f: _zip_patch(_zip(f, zipfile.ZIP_STORED), W, _set_size(-10)),
     "primitives.safetensors", ""),
    ("zip with a declared size too large", lambda f: _zip_patch(_zip(f, zipfile.ZIP_STORED), W, _set_size(10)),
     "primitives.safetensors", ""),
    ("bzip2 tar", lambda f: __import__("bz2").compress(_tar(f)), "archive", "unsupported compression"),
    ("gzip of something else", lambda f: gzip.compress(b"hello"), "archive", "not a zip, tar or tar.gz"),
]


@pytest.mark.parametrize("case, build, field, message", BAD_UPLOADS, ids=[b[0] for b in BAD_UPLOADS])
def test_damaged_archives_are_422_naming_the_file_and_register_nothing(shared, humanoid_set, case, build, field,
                                                                         message):
    client, data, _ = shared
    r = client.post("/v1/primitive-sets", content=build(_files(humanoid_set)))
    assert_error(r, 422, "invalid_primitive_set", field, message)
    assert [s["id"] for s in client.get("/v1/primitive-sets").json()["items"] if not s["bundled"]] == []
    assert not [p for p in (data / "primitive_sets").iterdir()] if (data / "primitive_sets").exists() else True


BAD_MANIFESTS = [
    # (manifest change, field, words of the message)
    ({"k": "8"}, "manifest.k", "valid integer"),
    ({"k": True}, "manifest.k", "valid integer"),
    ({"k": 0}, "manifest.k", "greater than or equal to 1"),
    ({"state_size": -1}, "manifest.state_size", "greater than or equal to 1"),
    ({"state_size": 2.5}, "manifest.state_size", "valid integer"),
    ({"goal_size": "x"}, "manifest.goal_size", "valid integer"),
    ({"action_size": None}, "manifest.action_size", "valid integer"),
    ({"character": 5}, "manifest.character", "valid string"),
    ({"tensors": 5}, "manifest.tensors", "valid list"),
    ({"tensors": [1, 2]}, "manifest.tensors.0", "valid string"),
    ({"format_version": "1"}, "manifest.format_version", "valid integer"),
    ({"sha256": ...}, "manifest.sha256", "Field required"),
    ({"sha256": "XYZ"}, "manifest.sha256", "should match pattern"),
    ({"sha256": "0" * 64}, "primitives.safetensors", "does not match the manifest's"),
    ({"pretrain_gating": 7}, "manifest.pretrain_gating", "valid string"),
]


@pytest.mark.parametrize("change, field, message", BAD_MANIFESTS, ids=[b[1] + ":" + repr(b[0])[:30] for b in BAD_MANIFESTS])
def test_manifests_with_fields_of_the_wrong_type_are_422_naming_the_field(shared, humanoid_set, change, field,
                                                                          message):
    client, _, _ = shared
    r = client.post("/v1/primitive-sets", content=_zip(_files(humanoid_set, **change)))
    assert_error(r, 422, "invalid_primitive_set", field, message)


@pytest.mark.parametrize("manifest, message", [
    (b"[1, 2]", "must be a JSON object"), (b"\xff\xfe", "not valid JSON"), (b'{"k": NaN}', "NaN is not a JSON number"),
    (b"[" * 100000 + b"]" * 100000, "not valid JSON"), (b"{", "not valid JSON")])
def test_a_manifest_that_is_not_a_json_object_is_422(shared, humanoid_set, manifest, message):
    client, _, _ = shared
    files = {**_files(humanoid_set), "manifest.json": manifest}
    assert_error(client.post("/v1/primitive-sets", content=_zip(files)), 422, "invalid_primitive_set", "manifest.json",
                 message)


def test_a_verified_upload_with_its_pretraining_gating_is_registered(service, humanoid_set):
    client, _, _ = service
    files = {**_files(humanoid_set), "pretrain_gating.safetensors": (humanoid_set / "pretrain_gating.safetensors")
             .read_bytes()}
    for body in (_zip(files), _tar(files), _tar(files, gz=True), set_archive(humanoid_set)):
        r = client.post("/v1/primitive-sets", content=body)
        assert r.status_code in (200, 201), r.text
    files["pretrain_gating.safetensors"] = b"\x08" + bytes(7) + b"not safetensors"
    assert_error(client.post("/v1/primitive-sets", content=_zip(files)), 422, "invalid_primitive_set",
                 "pretrain_gating.safetensors", "not a readable safetensors file")


def test_a_job_stored_before_the_checks_still_shows(service):
    """A job an older primo stored with NaN and a 2**60 in its metadata lists without a 500."""
    from service.store import JobStore
    client, data, _ = service
    old = {"task": "heading", "primitive_set": "humanoid", "mode": "gating", "budget": 1000, "seed": 0,
           "preset": "fast_transfer", "overrides": {"clip": float("nan")}, "metadata": {"x": float("nan"), "y": 2 ** 60}}
    row, _ = JobStore(data / "jobs.sqlite3").create_job(old)
    r = client.get(f"/v1/jobs/{row['id']}")
    assert r.status_code == 200 and r.json()["metadata"] == {"x": None, "y": 2 ** 60}
    assert client.get("/v1/jobs").status_code == 200
