"""Every BVH under ../shared/motions: FK against an independent computation, round trips,
resampling, mirroring and unit/axis conversion."""
import re

import numpy as np
import pytest

import motion
from conftest import needs_shared, shared_bvh_files

FILES = shared_bvh_files()
pytestmark = needs_shared()


def elemental(axis: str, deg: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotation matrices about one axis."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(deg.shape + (3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    m[:, i, i] = 1
    m[:, j, j] = c
    m[:, k, k] = c
    m[:, j, k] = -s
    m[:, k, j] = s
    return m


def reference_positions(path):
    """World joint positions computed here with rotation matrices, from the raw text."""
    text = path.read_text(errors="replace").replace("\r", "")
    header, motion_text = re.split(r"\nMOTION\n", text, maxsplit=1)
    rows = motion_text.split("\n")[2:]
    values = np.array(" ".join(rows).split(), dtype=float)
    names, parents, offsets, channels, stack = [], [], [], [], []
    for raw in header.split("\n"):
        tok = raw.replace("{", " { ").replace("}", " } ").split()
        if not tok:
            continue
        if tok[0] in ("ROOT", "JOINT"):
            names.append(" ".join(t for t in tok[1:] if t != "{"))
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append([])
            stack.append(len(names) - 1)
        elif tok[0] == "End":
            stack.append(None)
        elif tok[0] == "OFFSET" and stack[-1] is not None:
            offsets[stack[-1]] = np.array(tok[1:4], dtype=float)
        elif tok[0] == "CHANNELS":
            channels[stack[-1]] = tok[2:]
        elif tok[0] == "}":
            stack.pop()
    C = sum(len(c) for c in channels)
    values = values.reshape(-1, C)
    F = len(values)
    R = [None] * len(names)
    P = [None] * len(names)
    col = 0
    for j, chans in enumerate(channels):
        local_r = np.tile(np.eye(3), (F, 1, 1))
        local_t = np.tile(offsets[j], (F, 1))
        for c in chans:
            if c.endswith("rotation"):
                local_r = local_r @ elemental(c[0], values[:, col])
            else:
                local_t[:, "XYZ".index(c[0])] = values[:, col]
            col += 1
        if parents[j] < 0:
            R[j], P[j] = local_r, local_t
        else:
            p = parents[j]
            R[j] = R[p] @ local_r
            P[j] = P[p] + np.einsum("fab,fb->fa", R[p], local_t)
    return names, np.stack(P, axis=1)


@pytest.fixture(scope="module", params=FILES, ids=[f.name for f in FILES])
def loaded(request):
    return request.param, motion.load_bvh(request.param)


def test_shared_files_exist():
    assert len(FILES) >= 9


def test_forward_kinematics_matches_independent_computation(loaded):
    path, clip = loaded
    names, expected = reference_positions(path)
    assert list(clip.joint_names) == names
    assert clip.num_frames == expected.shape[0]
    h = clip.height()
    np.testing.assert_allclose(clip.global_positions(), expected, atol=1e-9 * h)
    rot = clip.global_rotations()
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0, atol=1e-12)


def test_save_load_round_trip(loaded, tmp_path):
    path, clip = loaded
    out = tmp_path / "out.bvh"
    motion.save_bvh(clip, out)
    again = motion.load_bvh(out)
    assert again.joint_names == clip.joint_names
    assert again.skeleton.channels == clip.skeleton.channels
    assert again.num_frames == clip.num_frames and abs(again.frame_time - clip.frame_time) < 1e-12
    err = np.abs(again.global_positions() - clip.global_positions()).max()
    assert err <= 1e-6 * clip.height()


def test_npz_round_trip_is_exact(loaded, tmp_path):
    _, clip = loaded
    out = tmp_path / "clip.npz"
    motion.save_clip(clip.to_metres(), out)
    again = motion.load_clip(out)
    assert again.units == "m" and again.joint_names == clip.joint_names
    np.testing.assert_array_equal(again.global_positions(), clip.to_metres().global_positions())


def test_resample_keeps_original_frames_exactly(loaded):
    _, clip = loaded
    # Down to 30 fps or the nearest rate above it that the file's rate divides (120 -> 30,
    # 100 -> 50, 60 -> 30 (iClone's 0.016667 s is 60 fps), 30 -> 30).
    assert clip.fps in (30.0, 60.0, 100.0, 120.0), clip.fps
    factor = next(f for f in (4, 3, 2, 1) if clip.fps % f == 0 and clip.fps / f >= 30)
    low = clip.resample(clip.fps / factor)
    assert low.num_frames == (clip.num_frames - 1) // factor + 1
    np.testing.assert_array_equal(low.rotations, clip.rotations[::factor])
    np.testing.assert_array_equal(low.root_translation, clip.root_translation[::factor])


def test_resample_up_interpolates_between_frames(loaded):
    _, clip = loaded
    up = clip.slice(0, 40).resample(clip.fps * 2)
    assert up.num_frames == 79
    np.testing.assert_array_equal(up.rotations[::2], clip.rotations[:40])
    mid = up.root_translation[1::2]
    np.testing.assert_allclose(mid, 0.5 * (clip.root_translation[:39] + clip.root_translation[1:40]), atol=1e-12)
    # The midpoint rotation is halfway along the arc: equal angles to both neighbours.
    from motion import quaternion as quat
    a = quat.angle(quat.multiply(quat.conjugate(clip.rotations[:39]), up.rotations[1::2]))
    b = quat.angle(quat.multiply(quat.conjugate(up.rotations[1::2]), clip.rotations[1:40]))
    np.testing.assert_allclose(a, b, atol=1e-7)


def test_mirror_reflects_world_positions_and_swaps_sides(loaded):
    _, clip = loaded
    sk = clip.skeleton
    axis = clip.lateral_axis()
    # The mirror plane is vertical: the lateral axis is the rest pose's hip separation where that
    # is horizontal (x for these T-pose rests) and never the up axis: Bandai Namco's
    # bones-along-X rest pose has its hips apart along y, the up axis, and then the first
    # frame's hip (upper leg) separation decides, found here by name.
    up = "xyz".index(clip.up or motion.guess_up_axis(clip))
    left = [j for j, n in enumerate(sk.joint_names) if re.search(r"(left|_l)_?(up_?leg|upperleg|thigh|hip)|"
                                                                r"(up_?leg|upperleg|thigh|hip)_?(left|_?l)$", n, re.I)]
    assert left, sk.joint_names
    hip, other = left[0], sk.mirror_map[left[0]]
    rest = sk.rest_positions()[0]
    first = clip.slice(0, 1).global_positions()[0]
    rest_axis = int(np.argmax(np.abs(rest[hip] - rest[other])))
    first_axis = int(np.argmax(np.abs(first[hip] - first[other])))
    assert axis != up and axis == (rest_axis if rest_axis != up else first_axis)
    if sk.joint_names[0] == "joint_Root":   # Bandai Namco: the case the rest pose cannot decide
        assert rest_axis == up
    perm = sk.mirror_map
    for j, name in enumerate(sk.joint_names):
        if re.search(r"left", name, re.I):
            assert re.search(r"right", sk.joint_names[perm[j]], re.I), name
    m = clip.mirror()
    sign = np.ones(3)
    sign[axis] = -1
    expected = (clip.global_positions() * sign)[:, perm]
    np.testing.assert_allclose(m.global_positions(), expected, atol=1e-9 * clip.height())
    back = m.mirror()
    np.testing.assert_allclose(back.global_positions(), clip.global_positions(), atol=1e-9 * clip.height())


#: Units and up axis by source, from each folder's INDEX.md (None: not stated there).
SOURCES = {"cmu": ("cmu", "y"), "cmu-iclone": ("cm", "y"), "bandai": ("cm", "y"), "rokoko": ("cm", None),
           "meta": (None, None)}


def source_of(path) -> str:
    """The source of a shared file: its folder for cmu/ (cgspeed files), else its name's prefix."""
    return "cmu" if path.parent.name == "cmu" else path.name.split("_")[0]


def test_metres_and_z_up(loaded):
    path, clip = loaded
    unit, height_m = motion.guess_units(clip)
    expected_unit, expected_up = SOURCES[source_of(path)]
    if expected_unit:
        assert unit == expected_unit
    if expected_up:
        assert motion.guess_up_axis(clip) == expected_up
    z = clip.to_metres(unit).to_z_up()
    assert z.units == "m" and z.up == "z"
    from_up = motion.guess_up_axis(clip)
    p = clip.global_positions() * motion.UNIT_SCALES[unit]
    if from_up == "y":
        p = np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)  # +90 deg about x
    np.testing.assert_allclose(z.global_positions(), p, atol=1e-9)
    assert 1.3 < z.height() < 2.6
