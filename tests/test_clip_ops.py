"""Clip operations on small clips built here: slice, concatenate, resample, units, axes."""
import numpy as np
import pytest

import motion
from conftest import REPO
from motion import Clip, Skeleton
from motion import quaternion as quat

WALK = REPO / "data_fixtures" / "walk_cycle.bvh"


@pytest.fixture
def walk():
    return motion.load_bvh(WALK)


def test_slice_and_concatenate_round_trip(walk):
    a, b = walk.slice(0, 50), walk.slice(50)
    assert a.num_frames == 50 and b.num_frames == walk.num_frames - 50
    joined = motion.concatenate([a, b])
    np.testing.assert_array_equal(joined.rotations, walk.rotations)
    np.testing.assert_array_equal(joined.root_translation, walk.root_translation)
    assert a.concatenate(b).num_frames == walk.num_frames
    every_other = walk.slice(0, None, 2)
    assert every_other.fps == 30 and every_other.num_frames == 61


def test_concatenate_refuses_mismatches(walk):
    with pytest.raises(ValueError, match="resample first"):
        motion.concatenate([walk, walk.resample(30)])
    with pytest.raises(ValueError, match="skeleton differs"):
        motion.concatenate([walk, walk.scaled(2)])
    with pytest.raises(ValueError):
        motion.concatenate([])


def test_resample_edges(walk):
    assert walk.resample(60).num_frames == walk.num_frames
    np.testing.assert_array_equal(walk.resample(60).rotations, walk.rotations)
    odd = walk.resample(47)
    assert odd.num_frames == int(2.0 * 47) + 1 and odd.fps == 47
    np.testing.assert_allclose(np.linalg.norm(odd.rotations, axis=-1), 1, atol=1e-12)
    one = walk.slice(0, 1).resample(10)
    assert one.num_frames == 1
    with pytest.raises(ValueError, match="fps"):
        walk.resample(0)


def test_units_and_axes(walk):
    metres = walk.to_metres("cm")
    np.testing.assert_allclose(metres.global_positions(), walk.global_positions() * 0.01)
    assert walk.to_metres().units == "m"  # the guess: centimetres
    np.testing.assert_allclose(walk.to_metres(0.5).global_positions(), walk.global_positions() * 0.5)
    with pytest.raises(ValueError, match="unknown unit"):
        walk.to_metres("furlong")
    z = walk.to_up("z", from_up="y")
    back = z.to_up("y")
    np.testing.assert_allclose(back.global_positions(), walk.global_positions(), atol=1e-9)
    # Rest pose stands upright along +z after conversion: head above hips.
    rest, _ = z.skeleton.rest_positions()
    assert rest[z.skeleton.index("Head"), 2] > rest[0, 2] + 40
    with pytest.raises(ValueError, match="up axis"):
        walk.to_up("w")


def test_mirror_needs_pairs_or_axis():
    sk = Skeleton(("a", "b"), [-1, 0], [[0, 0, 0], [0, 1, 0]], [("Zrotation",), ("Xrotation",)])
    clip = Clip(sk, 0.1, np.zeros((3, 3)), np.tile(quat.IDENTITY, (3, 2, 1)))
    with pytest.raises(ValueError, match="axis"):
        clip.mirror()
    m = clip.mirror(axis="x")
    np.testing.assert_allclose(m.global_positions(), clip.global_positions() * [-1, 1, 1])


def test_side_names():
    from motion.skeleton import swap_side_candidates
    cases = {"LeftArm": "RightArm", "mixamorig:LeftHand": "mixamorig:RightHand", "LHipJoint": "RHipJoint",
             "lhand": "rhand", "left_knee": "right_knee", "Hip_L": "Hip_R", "thigh.l": "thigh.r", "L_Foot": "R_Foot"}
    for a, b in cases.items():
        assert b in swap_side_candidates(a), a
        assert a in swap_side_candidates(b), b


def test_clip_validation():
    sk = Skeleton(("a",), [-1], [[0, 0, 0]], [()])
    with pytest.raises(ValueError, match="frame_time"):
        Clip(sk, 0.0, np.zeros((1, 3)), np.tile(quat.IDENTITY, (1, 1, 1)))
    with pytest.raises(ValueError, match="root"):
        Skeleton(("a", "b"), [-1, -1], np.zeros((2, 3)), [(), ()])
