"""The T-Rex's authored corpus (data_fixtures/trex/): the paper's 11 s of walking and turning.

Every check runs on the committed keyframe files, through the T-Rex's own MuJoCo kinematics.
"""
import json
import sys

import mujoco
import numpy as np
import pytest

from conftest import REPO
from motion import load_keyframes
from motion.characters import geom_z_extent, qpos_from_clip
from motion import characters

CORPUS = REPO / "data_fixtures" / "trex"
NAMES = ("walk", "turn_left_slow", "turn_left_fast", "turn_right_slow", "turn_right_fast")
CONTACT = 0.01      # m: a foot's lowest point this close to the ground is in stance
SLIDE = 0.02        # m/s: most a foot in stance may move horizontally
SINK = 0.005        # m: deepest a foot may go into the ground
APEX = 0.03         # m: least a swing lifts a foot


@pytest.fixture(scope="module")
def trex():
    return characters.load("trex")


@pytest.fixture(scope="module")
def clips(trex):
    """name -> (clip, qpos, fk)."""
    out = {}
    for name in NAMES:
        clip = load_keyframes(CORPUS / f"{name}.json", layout="trex")
        qpos = qpos_from_clip(trex, clip)
        out[name] = (clip, qpos, trex.forward_kinematics(qpos))
    return out


def _feet(trex, fk):
    """(F, 2) lowest point of each foot, (F, 2, 2) its body's horizontal position, (F,) lowest other geom."""
    m = trex.model
    lo, _ = geom_z_extent(m, geom_xpos=fk["geom_xpos"], geom_xmat=fk["geom_xmat"])
    feet = [trex.body_id(f) for f in trex.feet]
    bottoms = np.stack([lo[:, m.geom_bodyid == b].min(axis=1) for b in feet], axis=1)
    xy = np.stack([fk["xpos"][:, b, :2] for b in feet], axis=1)
    others = ~np.isin(m.geom_bodyid, feet) & (m.geom_type != int(mujoco.mjtGeom.mjGEOM_PLANE))
    return bottoms, xy, lo[:, others].min(axis=1)


def _heading_rate(qpos, fps):
    """rad/s: least-squares slope of the root's yaw."""
    w, x, y, z = qpos[:, 3:7].T
    yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return float(np.polyfit(np.arange(len(yaw)) / fps, yaw, 1)[0])


def test_corpus_is_the_papers_eleven_seconds(clips):
    assert sorted(p.stem for p in CORPUS.glob("*.json")) == sorted(NAMES)
    total = sum((c.num_frames - 1) / c.fps for c, _, _ in clips.values())
    assert abs(total - 11.0) <= 0.5, total
    for clip, _, _ in clips.values():
        assert abs(clip.fps - 30.0) < 1e-6


def test_one_walk_two_left_two_right_turns_of_clearly_different_rates(clips):
    rate = {name: _heading_rate(q, c.fps) for name, (c, q, _) in clips.items()}
    assert abs(rate["walk"]) < 0.05, rate
    assert rate["turn_left_slow"] > 0.1 and rate["turn_left_fast"] > 0.1, rate
    assert rate["turn_right_slow"] < -0.1 and rate["turn_right_fast"] < -0.1, rate
    assert rate["turn_left_fast"] >= 2 * rate["turn_left_slow"], rate
    assert rate["turn_right_fast"] <= 2 * rate["turn_right_slow"], rate
    # The walk goes forward, each clip moves at a walking pace.
    for name, (c, q, _) in clips.items():
        speed = np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1).mean() * c.fps
        assert 0.3 < speed < 1.5, (name, speed)


@pytest.mark.parametrize("name", NAMES)
def test_feet_neither_slide_nor_sink_and_alternate(trex, clips, name):
    clip, _, fk = clips[name]
    bottoms, xy, others = _feet(trex, fk)
    assert bottoms.min() >= -SINK, bottoms.min()
    assert others.min() > 0.0, "only the toe boxes may reach the ground"
    contact = bottoms < CONTACT
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=-1) * clip.fps
    both = contact[1:] & contact[:-1]
    assert speed[both].max() < SLIDE, speed[both].max()
    for f in range(2):
        lifts = np.flatnonzero(contact[:-1, f] & ~contact[1:, f])
        assert len(lifts) >= 1, f"foot {f} never lifts"
        assert (~contact[:, f]).any() and contact[:, f].any()
        # Every swing that completes within the clip lifts the foot clearly.
        changes = np.flatnonzero(np.diff(contact[:, f].astype(int)))
        for a, b in zip(changes[:-1], changes[1:]):
            if not contact[a + 1, f]:
                assert bottoms[a + 1:b + 1, f].max() >= APEX, (f, a, b)
        assert bottoms[:, f].max() >= APEX


@pytest.mark.parametrize("name", NAMES)
def test_pelvis_height_agrees_with_the_legs(trex, clips, name):
    _, _, fk = clips[name]
    bottoms, _, _ = _feet(trex, fk)
    lowest = bottoms.min(axis=1)
    assert lowest.max() < CONTACT, "a frame with both feet in the air: the pelvis floats"
    assert lowest.min() >= -SINK, "a foot pushed into the floor: the pelvis is too low"


@pytest.mark.parametrize("name", NAMES)
def test_hinges_within_their_ranges_and_quaternions_unit(trex, clips, name):
    _, qpos, _ = clips[name]
    m = trex.model
    for j in range(m.njnt):
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        lo, hi = m.jnt_range[j]
        a = qpos[:, m.jnt_qposadr[j]]
        assert lo <= a.min() and a.max() <= hi, (m.joint(j).name, a.min(), a.max(), lo, hi)
    # The file's own quaternions (root first) are unit: the loader's normalisation does not hide an error.
    frames = np.array(json.loads((CORPUS / f"{name}.json").read_text())["Frames"])
    col, quats = 4, []
    for kind in trex.layout.kinds:
        if kind in ("root", "spherical"):
            quats.append(frames[:, col:col + 4])
            col += 4
        elif kind == "revolute":
            col += 1
    assert col == frames.shape[1]
    assert np.abs(np.linalg.norm(np.stack(quats, axis=1), axis=-1) - 1).max() < 1e-8


def test_keyframes_round_trip_the_generated_motion(trex, clips):
    sys.path.insert(0, str(REPO / "data_fixtures"))
    try:
        import trex_gait
    finally:
        sys.path.remove(str(REPO / "data_fixtures"))
    import retarget

    for name, (speed, turn, seconds) in trex_gait.TREX_CORPUS.items():
        generated = trex_gait.trex_walk(speed, turn, seconds, trex=trex)
        clip, qpos, fk = clips[name]
        assert qpos.shape == generated.qpos.shape
        want = trex.forward_kinematics(generated.qpos)["xpos"]
        assert np.abs(fk["xpos"] - want).max() < 1e-6, name
        # The retargeter takes the T-Rex's own keyframes as they are.
        motion = retarget.retarget(clip, "trex")
        assert np.abs(trex.forward_kinematics(motion.qpos)["xpos"] - want).max() < 1e-6, name
