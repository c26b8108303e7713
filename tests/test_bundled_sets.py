"""The primitive sets shipped in imitation/primitive_sets/: loadable, trained on the corpus in
this repository (by hash), and good enough to track that corpus under their pre-training gating;
the Ant's, pre-trained on the direction task, good enough to follow directions."""
import re

import pytest

from conftest import REPO
from imitation.envs import tasks
from imitation.learning.evaluate import evaluate, load_primitive_set, random_actor, track_clips
from imitation.envs.imitation_env import ImitationEnv
from imitation.learning.primitive_set import bundled_sets, load_primitives, resolve
from motion.formats import content_sha256

SIZES = {"humanoid": (196, 28), "biped": (105, 17), "trex": (261, 49)}


@pytest.mark.parametrize("name", sorted(SIZES))
def test_bundled_set_loads_and_names_its_corpus(name):
    assert name in bundled_sets(), f"imitation/primitive_sets/{name}/ is missing"
    state_size, action_size = SIZES[name]
    tensors, manifest = load_primitives(name, character=name, state_size=state_size, action_size=action_size, k=8)
    assert resolve(name) == bundled_sets()[name] and manifest["pretrain_gating"]
    assert len(manifest["clips"]) == 5
    for clip in manifest["clips"]:  # the corpus it was trained on is the one in data_fixtures/, unchanged
        assert content_sha256(REPO / clip["file"]) == clip["content_sha256"], clip["file"]


@pytest.mark.parametrize("name", sorted(bundled_sets()))
def test_every_bundled_set_states_the_terms_of_its_weights(name):
    """Weights inherit the terms of the motion they learnt from: a set trained on the Bandai Namco
    clips is non-commercial, and says so; one trained on our own motion is under primo's MIT."""
    _, manifest = load_primitives(name)
    files = " ".join(c["file"] for c in manifest.get("clips") or [])
    assert manifest["licence"].strip()
    assert ("CC BY-NC 4.0" in manifest["licence"]) == ("bandai" in files), manifest["licence"]


@pytest.mark.parametrize("name", sorted(bundled_sets()))
def test_bundled_set_was_trained_under_the_locked_mujoco_and_torch(name):
    """The lock installs the MuJoCo and torch a shipped set was trained under (a newer MuJoCo
    changed the heading task's figures)."""
    _, manifest = load_primitives(name)
    lock = dict(re.findall(r"^([\w.-]+)==(\S+)$", (REPO / "requirements.lock").read_text(), flags=re.M))
    assert manifest["versions"]["mujoco"] == lock["mujoco"]
    assert manifest["versions"]["torch"].split("+")[0] == lock["torch"]


@pytest.mark.parametrize("name", ["biped", "humanoid"])
def test_bundled_set_tracks_12_s_clips_without_a_fall(name):
    """12 s clips of the corpus's planner: longer than any clip the sets were trained on."""
    corpus = "humanoid_long"
    act, manifest = load_primitive_set(name)
    clips = sorted((REPO / "data_fixtures" / corpus).glob("*.json"))
    env = ImitationEnv(manifest["character"], clips, num_envs=len(clips), seed=0)
    for clip in track_clips(env, act):
        assert not clip["fell"] and clip["seconds"] == pytest.approx(clip["clip_seconds"]), clip


def test_bundled_trex_set_tracks_every_clip_of_its_corpus_to_the_end():
    """The T-Rex's 11 s of keyframes (a walk, two turns each way), each played from its first
    frame under the set's pre-training gating network: no fall, every clip to its end, and a
    tracking reward far above random actions'."""
    act, manifest = load_primitive_set("trex")
    clips = sorted((REPO / "data_fixtures" / "trex").glob("*.json"))
    env = ImitationEnv("trex", clips, num_envs=len(clips), seed=0)
    for clip in track_clips(env, act):
        assert not clip["fell"] and clip["seconds"] == pytest.approx(clip["clip_seconds"]), clip
        assert clip["reward"] > 0.7, clip  # random actions: about 0.1 (below)
    policy = evaluate(ImitationEnv("trex", clips, num_envs=8, seed=1), act, episodes=16)
    random = evaluate(ImitationEnv("trex", clips, num_envs=8, seed=1), random_actor(49, seed=0), episodes=16)
    assert policy["fall_rate"] == 0 and policy["mean_reward_per_step"] > 0.8 > 0.2 > random["mean_reward_per_step"]


def test_bundled_ant_set_follows_the_pretraining_directions():
    tensors, manifest = load_primitives("ant", character="ant", state_size=118, action_size=8, k=8)
    assert manifest["task"] == "direction" and manifest["clips"] == [] and manifest["pretrain_gating"]
    act, _ = load_primitive_set("ant")
    policy = evaluate(tasks.make("direction", "ant", 8, seed=0), act, episodes=8)
    random = evaluate(tasks.make("direction", "ant", 8, seed=0), random_actor(8, seed=0), episodes=8)
    # normalized_reward: the step's reward over the best a step can earn, in [0, 1].
    assert policy["diagnostics"]["normalized_reward"] > 0.8 > 0.6 > random["diagnostics"]["normalized_reward"], \
        (policy, random)
    assert "normalized_reward" not in policy["terms"]  # not a term of the reward
    assert policy["terms"]["forward"] > 1.5 > 0.2 > abs(random["terms"]["forward"])  # m/s along the direction
