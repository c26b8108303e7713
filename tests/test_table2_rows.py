"""The paper's Table 2, row by row: every (task, character) pair is accepted for transfer over a
set of its character (by ``validate_request``, by the job service) and trains end to end (tiny
budgets: a set pre-trained for 64 samples per character, 64 transfer steps)."""
from __future__ import annotations

import warnings

import pytest

from conftest import REPO
from imitation.learning.config import PPOConfig
from imitation.learning.pretrain import pretrain
from imitation.learning.transfer import train_transfer, validate_request
from service_helpers import set_archive

TABLE_2 = [("heading", "biped"), ("heading", "humanoid"), ("heading", "trex"), ("carry", "biped"),
           ("dribble", "biped"), ("dribble", "humanoid"), ("dribble", "trex"), ("holdout", "ant")]
CORPUS = {"humanoid": REPO / "data_fixtures" / "humanoid" / "walk.json",
          "biped": REPO / "data_fixtures" / "humanoid" / "walk.json",
          "trex": REPO / "data_fixtures" / "trex" / "walk.json", "ant": None}
TINY = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "epochs": 1}


@pytest.fixture(scope="module")
def tiny_sets(tmp_path_factory):
    """A k = 4 set per character, pre-trained for 64 samples (its pre-training task)."""
    sets = {}
    for character, clip in CORPUS.items():
        out = tmp_path_factory.mktemp(f"set_{character}")
        config = PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, budget=64, policy_options={"k": 4})
        pretrain(character, [clip] if clip else [], config, out, progress=False)
        sets[character] = out / "primitives"
    return sets


@pytest.mark.parametrize("task,character", TABLE_2)
def test_every_row_is_a_valid_request_over_a_set_of_its_character(task, character, tiny_sets):
    manifest = validate_request(task, tiny_sets[character], "gating", 64, "fast_transfer", TINY)
    assert manifest["character"] == character
    other = "ant" if character != "ant" else "humanoid"
    with pytest.raises(ValueError, match=f"the set is for the {other}"):
        validate_request(task, tiny_sets[other], "gating", 64, "fast_transfer", TINY)


# Heading for the humanoid and holdout for the Ant train in tests/test_transfer.py; heading for
# the biped differs from the humanoid's in the character alone.
@pytest.mark.parametrize("task,character", [("heading", "trex"), ("carry", "biped"), ("dribble", "biped"),
                                            ("dribble", "humanoid"), ("dribble", "trex")])
def test_the_new_rows_train_end_to_end(task, character, tiny_sets, tmp_path):
    result = train_transfer(task, tiny_sets[character], tmp_path, budget=64, seed=0, overrides=TINY)
    assert result["samples"] >= 64 and (tmp_path / "gating" / "gating.safetensors").exists()


def test_the_service_accepts_every_row(tiny_sets, tmp_path):
    from service.app import create_app
    from service.config import Settings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # starlette's note on httpx versions
        from fastapi.testclient import TestClient
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0, max_queued=16))) as client:
        ids = {}
        for character, folder in tiny_sets.items():
            r = client.post("/v1/primitive-sets", content=set_archive(folder), headers={"Content-Type": "application/gzip"})
            assert r.status_code in (200, 201), r.text
            ids[character] = r.json()["id"]
        for task, character in TABLE_2:
            r = client.post("/v1/jobs", json={"task": task, "primitive_set": ids[character], "budget": 1000})
            assert r.status_code == 201, (task, character, r.text)
        r = client.post("/v1/jobs", json={"task": "carry", "primitive_set": ids["trex"], "budget": 1000})
        assert r.status_code == 422 and r.json()["error"]["field"] == "primitive_set"


def test_reference_start_trains_from_the_sets_corpus_and_is_recorded(tiny_sets, tmp_path):
    import json

    from imitation.learning.transfer import FieldError

    result = train_transfer("dribble", tiny_sets["biped"], tmp_path / "run", budget=64, seed=0, overrides=TINY,
                            start="reference")
    manifest = json.loads((tmp_path / "run" / "gating" / "manifest.json").read_text())
    assert result["samples"] >= 64 and manifest["start"] == "reference"
    with pytest.raises(ValueError, match="start is 'reference' in the checkpoint, 'default' now"):
        train_transfer("dribble", tiny_sets["biped"], tmp_path / "run", budget=128, seed=0, overrides=TINY, resume=True)
    with pytest.raises(FieldError, match="'holdout' starts its episodes as 'default', not 'reference'"):
        train_transfer("holdout", tiny_sets["ant"], tmp_path / "ant", budget=64, overrides=TINY, start="reference")
    with pytest.raises(FieldError, match="starts its episodes as 'default' or 'reference', not 'crouch'"):
        train_transfer("dribble", tiny_sets["biped"], tmp_path / "x", budget=64, overrides=TINY, start="crouch")


def test_the_service_takes_a_reference_start_where_the_corpus_is(tiny_sets, tmp_path):
    """A job's ``start``: "reference" over a set whose corpus is on the server is queued (and
    shown); over the Ant's set (no corpus), for holdout (no reference start) or with a corpus
    file changed since pre-training it is a 422 on ``start``."""
    import shutil

    from service.app import create_app
    from service.config import Settings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0, max_queued=16))) as client:
        ids = {}
        for character in ("biped", "ant"):
            r = client.post("/v1/primitive-sets", content=set_archive(tiny_sets[character]),
                            headers={"Content-Type": "application/gzip"})
            ids[character] = r.json()["id"]
        r = client.post("/v1/jobs", json={"task": "dribble", "primitive_set": ids["biped"], "budget": 1000,
                                          "start": "reference"})
        assert r.status_code == 201 and r.json()["start"] == "reference", r.text
        assert client.get(f"/v1/jobs/{r.json()['id']}").json()["start"] == "reference"
        r = client.post("/v1/jobs", json={"task": "dribble", "primitive_set": ids["biped"], "budget": 1000})
        assert r.json()["start"] == "default"
        for body, message in [({"task": "holdout", "primitive_set": ids["ant"]}, "'holdout' starts its episodes as 'default'"),
                              ({"task": "dribble", "primitive_set": ids["biped"], "start": "crouch"}, None)]:
            r = client.post("/v1/jobs", json={**body, "budget": 1000, "start": body.get("start", "reference")})
            assert r.status_code == 422 and r.json()["error"]["field"] == "start", r.text
            assert message is None or message in r.json()["error"]["message"]
    # A corpus file changed since the set was trained: refused, naming the clip.
    import json

    from imitation.learning.transfer import FieldError

    folder = tmp_path / "moved_set"
    shutil.copytree(tiny_sets["biped"], folder)
    changed = tmp_path / "walk.json"
    changed.write_text((REPO / "data_fixtures" / "humanoid" / "walk.json").read_text().replace("0.", "0.5", 1))
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["clips"][0]["file"] = str(changed)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FieldError, match="walk.json' is not the one the set was trained on"):
        validate_request("dribble", folder, "gating", 64, "fast_transfer", TINY, 0, "reference")
    changed.unlink()
    with pytest.raises(FieldError, match="walk.json' of the set's corpus is not found"):
        validate_request("dribble", folder, "gating", 64, "fast_transfer", TINY, 0, "reference")
