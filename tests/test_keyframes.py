"""DeepMimic keyframe clips: every shared clip loads, FK matches DeepMimic's skeleton, mirror
matches DeepMimic's own mirroring, and broken files are refused with the field named."""
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import motion
from conftest import REPO, SHARED, deepmimic_clips, needs_shared
from motion import MotionFormatError
from motion import quaternion as quat
from motion.keyframes import HUMANOID, keyframe_frames

CLIPS = deepmimic_clips()
CHARACTER = SHARED / "characters" / "deepmimic_humanoid3d.txt"


def deepmimic_joints():
    doc = json.loads(CHARACTER.read_text())
    return doc["Skeleton"]["Joints"]


def deepmimic_fk(frames: np.ndarray) -> np.ndarray:
    """World joint positions (F, 15, 3) from raw 44-number frames, per DeepMimic's joint table."""
    joints = deepmimic_joints()
    F = len(frames)
    R, P = {}, {}
    col = 8
    for j in joints:
        i, kind, parent = j["ID"], j["Type"], j["Parent"]
        if parent < 0:
            R[i] = Rotation.from_quat(frames[:, 4:8], scalar_first=True).as_matrix()
            P[i] = frames[:, 1:4]
            continue
        if kind == "spherical":
            local = Rotation.from_quat(frames[:, col:col + 4], scalar_first=True).as_matrix()
            col += 4
        elif kind == "revolute":
            local = Rotation.from_rotvec(np.outer(frames[:, col], [0, 0, 1])).as_matrix()
            col += 1
        else:
            local = np.tile(np.eye(3), (F, 1, 1))
        offset = np.array([j["AttachX"], j["AttachY"], j["AttachZ"]])
        R[i] = R[parent] @ local
        P[i] = P[parent] + R[parent] @ offset
    assert col == 44
    return np.stack([P[i] for i in range(len(joints))], axis=1)


def deepmimic_mirror(frames: np.ndarray, right, left) -> np.ndarray:
    """DeepMimic's cKinTree::MirrorPoseStance on raw frames: across the x-y plane."""
    joints = deepmimic_joints()
    spans, col = {}, 8
    for j in joints[1:]:
        n = {"spherical": 4, "revolute": 1, "fixed": 0}[j["Type"]]
        spans[j["ID"]] = slice(col, col + n)
        col += n
    out = frames.copy()
    out[:, 3] *= -1
    for r, l in zip(right, left):
        out[:, spans[r]], out[:, spans[l]] = frames[:, spans[l]], frames[:, spans[r]]
    flip = np.array([1, -1, -1, 1])
    out[:, 4:8] *= flip
    for j in joints[1:]:
        if j["Type"] == "spherical":
            out[:, spans[j["ID"]]] *= flip
    return out


def canonical_rows(rows: np.ndarray) -> np.ndarray:
    """Quaternion blocks with w >= 0, so rows compare as rotations."""
    rows = rows.copy()
    col = 4
    for kind in HUMANOID.kinds:
        n = {"root": 4, "spherical": 4, "revolute": 1, "fixed": 0}[kind]
        if n == 4:
            rows[:, col:col + 4] = quat.canonical(quat.normalize(rows[:, col:col + 4]))
        col += n
    return rows


@needs_shared(CHARACTER)
def test_layout_matches_deepmimic_character():
    joints = deepmimic_joints()
    assert HUMANOID.joint_names == tuple(j["Name"] for j in joints)
    assert HUMANOID.parents == tuple(j["Parent"] for j in joints)
    assert HUMANOID.kinds[1:] == tuple(j["Type"] for j in joints[1:])
    np.testing.assert_allclose(HUMANOID.offsets, [[j["AttachX"], j["AttachY"], j["AttachZ"]] for j in joints])
    assert HUMANOID.frame_size == 44


@needs_shared()
@pytest.mark.parametrize("path", CLIPS, ids=[p.name for p in CLIPS])
def test_every_deepmimic_clip_loads_and_fk_matches(path):
    raw = json.loads(path.read_text())
    frames = np.array(raw["Frames"])
    clip = motion.load_keyframes(path)
    assert clip.num_frames == len(frames)
    assert clip.loop == (raw["Loop"] == "wrap")
    assert clip.units == "m" and clip.up == "y"
    assert abs(clip.frame_time - frames[0, 0]) < 1e-6
    # DeepMimic's files hold quaternions to 6-10 digits; normalising moves joints by < 1e-5 m.
    np.testing.assert_allclose(clip.global_positions(), deepmimic_fk(frames), atol=2e-5)
    np.testing.assert_allclose(canonical_rows(keyframe_frames(clip))[:, 1:], canonical_rows(frames)[:, 1:], atol=2e-6)


@needs_shared()
@pytest.mark.parametrize("path", CLIPS, ids=[p.name for p in CLIPS])
def test_mirror_reproduces_deepmimic_mirror(path):
    raw = json.loads(path.read_text())
    frames = np.array(raw["Frames"])
    right = raw.get("RightJoints", [3, 4, 5, 6, 7, 8])
    left = raw.get("LeftJoints", [9, 10, 11, 12, 13, 14])
    clip = motion.load_keyframes(path)
    assert clip.skeleton.lateral_axis() == 2  # DeepMimic's hips are apart along z
    mirrored = keyframe_frames(clip.mirror())
    expected = deepmimic_mirror(frames, right, left)
    np.testing.assert_allclose(canonical_rows(mirrored)[:, 1:], canonical_rows(expected)[:, 1:], atol=2e-6)
    np.testing.assert_allclose(clip.mirror().global_positions(), deepmimic_fk(expected), atol=2e-5)


@needs_shared()
def test_save_load_round_trip(tmp_path):
    clip = motion.load_keyframes(CLIPS[0])
    out = tmp_path / "clip.txt"
    motion.save_keyframes(clip, out)
    again = motion.load_keyframes(out)
    assert again.loop == clip.loop and again.num_frames == clip.num_frames
    np.testing.assert_allclose(again.global_positions(), clip.global_positions(), atol=1e-9)
    doc = json.loads(out.read_text())
    assert doc["Loop"] in ("wrap", "none") and len(doc["Frames"][0]) == 44


def test_varying_durations_interpolate_to_any_fps():
    path = REPO / "data_fixtures" / "humanoid_wave.json"
    raw = np.array(json.loads(path.read_text())["Frames"])
    times = np.concatenate([[0], np.cumsum(raw[:-1, 0])])
    clip = motion.load_keyframes(path, fps=20)
    assert clip.fps == 20 and clip.num_frames == int(round(times[-1] * 20)) + 1
    key_rows = keyframe_frames(clip)[np.round(times * 20).astype(int)]
    np.testing.assert_allclose(key_rows[:, 1:], raw[:, 1:], atol=1e-12)
    # Halfway between keyframes 1 and 2 (0.5 s and 0.85 s) the shoulder has turned halfway.
    k = clip.skeleton.index("right_shoulder")
    q1, q2 = raw[1, 25:29], raw[2, 25:29]
    mid = clip.resample(40).rotations[int(round((times[1] + times[2]) / 2 * 40)), k]
    expected = Rotation.from_quat([q1, q2], scalar_first=True)
    from scipy.spatial.transform import Slerp
    np.testing.assert_allclose(quat.canonical(mid), Slerp([0, 1], expected)(0.5).as_quat(scalar_first=True), atol=1e-9)
    default = motion.load_keyframes(path)
    assert default.fps == motion.keyframes.DEFAULT_FPS


def good_doc():
    frame = [0.1, 0, 0.9, 0, 1, 0, 0, 0] + [1, 0, 0, 0] * 2 + ([1, 0, 0, 0, 0.2, 1, 0, 0, 0] + [1, 0, 0, 0, 0.3]) * 2
    return {"Loop": "wrap", "Frames": [list(frame), list(frame)]}


@pytest.mark.parametrize("loop,expected", [("wrap", True), ("none", False), (True, True), (False, False)])
def test_loop_values(tmp_path, loop, expected):
    doc = good_doc()
    doc["Loop"] = loop
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc))
    assert motion.load_keyframes(p).loop is expected


BROKEN = [
    ("bad loop", lambda d: d.update(Loop="sometimes"), "Loop"),
    ("short frame", lambda d: d["Frames"][1].pop(), "Frames[1]"),
    ("string value", lambda d: d["Frames"][0].__setitem__(5, "x"), "Frames[0]"),
    ("zero quaternion", lambda d: d["Frames"][1].__setitem__(slice(8, 12), [0, 0, 0, 0]), "Frames[1] chest rotation"),
    ("no frames", lambda d: d.pop("Frames"), "Frames"),
    ("empty frames", lambda d: d.update(Frames=[]), "Frames"),
    ("negative duration", lambda d: d["Frames"][0].__setitem__(0, -0.1), "Frames[0][0]"),
]


@pytest.mark.parametrize("desc,mutate,field", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_keyframes_name_the_field(tmp_path, desc, mutate, field):
    doc = good_doc()
    mutate(doc)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(MotionFormatError) as e:
        motion.load_keyframes(p)
    assert e.value.field == field and str(p) in str(e.value)


def test_invalid_json_names_the_line(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{\n"Loop": "wrap",\n"Frames": [[1, 2,, 3]]\n}\n')
    with pytest.raises(MotionFormatError) as e:
        motion.load_keyframes(p)
    assert e.value.line == 3 and f"{p}:3" in str(e.value)


def test_saving_needs_the_layout_joints():
    clip = motion.load_bvh(REPO / "data_fixtures" / "walk_cycle.bvh")
    with pytest.raises(ValueError, match="retarget"):
        keyframe_frames(clip)


@needs_shared()
def test_humanoid_clip_through_bvh_keeps_every_joint(tmp_path):
    # DeepMimic lists joints breadth-wise (root, chest, neck, right_hip, ...); BVH is depth first.
    clip = motion.load_keyframes(CLIPS[0])
    motion.save_bvh(clip, tmp_path / "c.bvh")
    again = motion.load_bvh(tmp_path / "c.bvh")
    assert sorted(again.joint_names) == sorted(clip.joint_names)
    order = [again.skeleton.index(n) for n in clip.joint_names]
    np.testing.assert_allclose(again.global_positions()[:, order], clip.global_positions(), atol=1e-7)
    np.testing.assert_allclose(keyframe_frames(again)[:, 1:], keyframe_frames(clip)[:, 1:], atol=1e-7)
