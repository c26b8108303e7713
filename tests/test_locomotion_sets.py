"""The shipped set pre-trained on real motion capture (``biped_locomotion``): its corpus is the
shared locomotion mocap retargeted by ``primo retarget``, which regenerates it exactly (the
manifest's content hashes), and the set tracks its training clips and the clips held out of
training from their first frame. Skipped, saying why, where ``../shared/motions/locomotion`` is
absent."""
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import MOTIONS, REPO, needs_shared
from imitation.envs.imitation_env import ImitationEnv
from imitation.learning.evaluate import load_primitive_set, random_actor, track_clips
from imitation.learning.primitive_set import read_manifest
from motion.formats import content_sha256

LOCOMOTION = MOTIONS / "locomotion"
#: Clips kept out of pre-training (README, "Pre-training on real motion capture"): a veer, a
#: straight walk from each source, a left and a right turn.
HELD_OUT = ("cmu_16_23", "cmu-iclone_007_06", "bandai_dataset-2_walk_normal_008",
            "bandai_dataset-2_walk-turn-left_normal_012", "bandai_dataset-2_walk-turn-right_normal_012")
#: What the shipped set measured (README): clips of 46 tracked to their end without a fall.
TRAINING_CLIPS_TRACKED = 45

pytestmark = needs_shared(LOCOMOTION)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    """The locomotion corpus retargeted onto the biped, as the README's command makes it."""
    out = tmp_path_factory.mktemp("locomotion_biped")
    r = subprocess.run([sys.executable, "-m", "primo", "retarget", str(LOCOMOTION), str(out), "--character", "biped",
                        "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    return out


def test_the_corpus_regenerates_as_the_set_was_trained_on_it_and_holds_out_five_clips(corpus):
    manifest = read_manifest("biped_locomotion")
    trained = {Path(c["file"]).stem: c["content_sha256"] for c in manifest["clips"]}
    assert len(trained) == 46 and not set(HELD_OUT) & set(trained)
    assert {p.stem for p in corpus.glob("*.npz")} == set(trained) | set(HELD_OUT)
    for name, digest in trained.items():
        assert content_sha256(corpus / f"{name}.npz") == digest, name
    assert "CC BY-NC 4.0" in manifest["licence"] and manifest["initialised_from"]["set"] == "biped"


def test_the_set_tracks_the_held_out_clips_to_their_end(corpus):
    act, _ = load_primitive_set("biped_locomotion")
    clips = [corpus / f"{name}.npz" for name in HELD_OUT]
    mine = track_clips(ImitationEnv("biped", clips, num_envs=len(clips), seed=0), act)
    theirs = track_clips(ImitationEnv("biped", clips, num_envs=len(clips), seed=0), random_actor(17, seed=0))
    for m, r in zip(mine, theirs):
        assert not m["fell"] and m["seconds"] == pytest.approx(m["clip_seconds"]), m
        assert r["fell"] and m["reward"] > r["reward"] + 0.25, (m, r)  # random actions fall within 1 s


def test_the_set_tracks_its_training_clips(corpus):
    act, manifest = load_primitive_set("biped_locomotion")
    clips = [corpus / Path(c["file"]).name for c in manifest["clips"]]
    report = track_clips(ImitationEnv("biped", clips, num_envs=len(clips), seed=0), act)
    whole = [c for c in report if not c["fell"]]
    # One clip of slack: another CPU's arithmetic may tip one borderline clip.
    assert len(whole) >= TRAINING_CLIPS_TRACKED - 1, [c for c in report if c["fell"]]
