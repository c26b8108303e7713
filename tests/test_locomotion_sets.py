"""The shipped sets pre-trained on real motion capture (``biped_locomotion``,
``humanoid_locomotion``): their corpus is the shared locomotion mocap retargeted by ``primo
retarget``, which regenerates it exactly (the manifest's content hashes), and each set tracks its
training clips and the clips held out of training from their first frame. Skipped, saying why,
where ``../shared/motions/locomotion`` is absent."""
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
#: Each set's character and what it measured (README): of the 46 training clips and of the 5
#: held-out ones, how many it tracks to their end without a fall, and its mean tracking reward
#: per step over the held-out clips from their first frame.
SETS = {"biped_locomotion": ("biped", 45, 5, 0.697), "humanoid_locomotion": ("humanoid", 44, 4, 0.434)}

pytestmark = needs_shared(LOCOMOTION)


@pytest.fixture(scope="module", params=sorted(SETS))
def corpus(request, tmp_path_factory) -> tuple[str, Path]:
    """A set's name and the locomotion corpus retargeted onto its character, as the README's
    command makes it."""
    name = request.param
    character = SETS[name][0]
    out = tmp_path_factory.mktemp(f"locomotion_{character}")
    r = subprocess.run([sys.executable, "-m", "primo", "retarget", str(LOCOMOTION), str(out), "--character", character,
                        "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    return name, out


def test_the_corpus_regenerates_as_the_set_was_trained_on_it_and_holds_out_five_clips(corpus):
    name, folder = corpus
    manifest = read_manifest(name)
    trained = {Path(c["file"]).stem: c["content_sha256"] for c in manifest["clips"]}
    assert len(trained) == 46 and not set(HELD_OUT) & set(trained)
    assert {p.stem for p in folder.glob("*.npz")} == set(trained) | set(HELD_OUT)
    for clip, digest in trained.items():
        assert content_sha256(folder / f"{clip}.npz") == digest, clip
    assert "CC BY-NC 4.0" in manifest["licence"] and manifest["initialised_from"]["set"] == SETS[name][0]


def test_the_set_tracks_the_held_out_clips_to_their_end(corpus):
    name, folder = corpus
    character, _, held, reward = SETS[name]
    act, manifest = load_primitive_set(name)
    clips = [folder / f"{clip}.npz" for clip in HELD_OUT]
    mine = track_clips(ImitationEnv(character, clips, num_envs=len(clips), seed=0), act)
    theirs = track_clips(ImitationEnv(character, clips, num_envs=len(clips), seed=0),
                         random_actor(manifest["action_size"], seed=0))
    assert sum(not m["fell"] and m["seconds"] == pytest.approx(m["clip_seconds"]) for m in mine) >= held, mine
    assert all(r["fell"] for r in theirs), theirs  # random actions fall within 1 s
    # Slack for another CPU's arithmetic; random actions earn about 0.07.
    assert sum(m["reward"] for m in mine) / len(mine) > reward - 0.05, mine


def test_the_set_tracks_its_training_clips(corpus):
    name, folder = corpus
    character, tracked, _, _ = SETS[name]
    act, manifest = load_primitive_set(name)
    clips = [folder / Path(c["file"]).name for c in manifest["clips"]]
    report = track_clips(ImitationEnv(character, clips, num_envs=len(clips), seed=0), act)
    whole = [c for c in report if not c["fell"]]
    # One clip of slack: another CPU's arithmetic may tip one borderline clip.
    assert len(whole) >= tracked - 1, [c for c in report if c["fell"]]
