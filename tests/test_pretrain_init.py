"""Pre-training from a primitive set (``pretrain(init=...)``, ``primo pretrain --init``): the run
starts as the set acts, records where it started, and refuses a set that does not fit."""
import dataclasses
import json

import numpy as np
import pytest

from conftest import REPO
from imitation.envs.imitation_env import ImitationEnv
from imitation.learning.config import PPOConfig
from imitation.learning.evaluate import load_primitive_set
from imitation.learning.pretrain import pretrain
from imitation.learning.primitive_set import read_manifest

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json", REPO / "data_fixtures" / "humanoid" / "turn_left_fast.json"]
TINY = PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, epochs=1, budget=64, checkpoint_every=64,
                 policy_lr=1e-12, value_lr=1e-3, policy_options={"k": 8})


def observations(n=6):
    env = ImitationEnv("biped", CLIPS, num_envs=n, seed=3)
    state, goal = env.reset()
    return state, goal


def test_a_run_initialised_from_a_set_acts_as_the_set_and_says_so(tmp_path):
    """With a vanishing policy step size (Adam moves each weight by about 1e-12) the run's actor is the set's exactly (the normalisers adapt
    to the new clips, so the actions agree to a tolerance, not bit for bit); a resumed run keeps
    the provenance, and the exported set records it."""
    out = tmp_path / "run"
    pretrain("biped", CLIPS, TINY, out, progress=False, init="biped")
    manifest = read_manifest(out / "primitives")
    start = manifest["initialised_from"]
    assert start["set"] == "biped" and start["sha256"] == read_manifest("biped")["sha256"]
    # No licence given: the derived weights say they inherit the init set's terms.
    assert start["licence"] == read_manifest("biped")["licence"]
    assert "initialised from the set biped" in manifest["licence"] and start["licence"] in manifest["licence"]
    state, goal = observations()
    theirs, _ = load_primitive_set("biped")
    ours, _ = load_primitive_set(out / "primitives")
    np.testing.assert_allclose(ours(state, goal), theirs(state, goal), atol=0.05)
    pretrain("biped", CLIPS, dataclasses.replace(TINY, budget=128), out, resume=True, progress=False)
    assert read_manifest(out / "primitives")["initialised_from"] == start


def test_a_fresh_run_acts_unlike_the_set(tmp_path):
    """The counterpart: without init, the same tiny run is nowhere near the set's actions."""
    out = tmp_path / "fresh"
    pretrain("biped", CLIPS, TINY, out, progress=False)
    assert read_manifest(out / "primitives")["initialised_from"] is None
    assert read_manifest(out / "primitives")["licence"] is None  # none stated, none inherited
    state, goal = observations()
    theirs, _ = load_primitive_set("biped")
    ours, _ = load_primitive_set(out / "primitives")
    assert np.abs(ours(state, goal) - theirs(state, goal)).max() > 0.2


@pytest.mark.parametrize("character, change, message", [
    ("humanoid", {}, "character"),                            # the biped's set on the humanoid
    ("biped", {"policy_options": {"k": 4}}, "options"),       # another number of primitives
    ("biped", {"policy": "scratch", "policy_options": {}}, "scratch"),
])
def test_a_set_that_does_not_fit_is_refused_naming_why(tmp_path, character, change, message):
    with pytest.raises(ValueError, match=message):
        pretrain(character, CLIPS, dataclasses.replace(TINY, **change), tmp_path / "run", progress=False, init="biped")
    assert not (tmp_path / "run" / "checkpoint.safetensors").exists()


def test_cli_init_flag(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "primo", "pretrain", "--character", "biped", "--clips", *map(str, CLIPS),
                        "--preset", "fast", "--budget", "64", "--num-envs", "4", "--steps-per-env", "16",
                        "--init", "biped", "--out", str(out), "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "primitives" / "manifest.json").read_text())["initialised_from"]["set"] == "biped"
    assert "--init biped: its weights are under" in r.stderr  # said before training, not only in the manifest
    licensed = tmp_path / "licensed"
    r = subprocess.run([sys.executable, "-m", "primo", "pretrain", "--character", "biped", "--clips", *map(str, CLIPS),
                        "--preset", "fast", "--budget", "64", "--num-envs", "4", "--steps-per-env", "16",
                        "--init", "biped", "--licence", "CC BY 4.0 (my clips); MIT (the biped set)",
                        "--out", str(licensed), "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "its weights are under" not in r.stderr
    manifest = json.loads((licensed / "primitives" / "manifest.json").read_text())
    assert manifest["licence"] == "CC BY 4.0 (my clips); MIT (the biped set)"
    r = subprocess.run([sys.executable, "-m", "primo", "pretrain", "--character", "humanoid", "--clips", str(CLIPS[0]),
                        "--preset", "fast", "--init", "biped", "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 1 and "Traceback" not in r.stderr and "character" in r.stderr
