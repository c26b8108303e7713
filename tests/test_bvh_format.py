"""BVH dialects real exporters write, and broken files: each error names the file and line."""
import numpy as np
import pytest

import motion
from motion import MotionFormatError

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftLeg
  {
    OFFSET 10 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
  JOINT RightLeg
  {
    OFFSET -10 -40 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
1 90 2 0 10 0 5 0 0 -5 0 0
1 91 3 0 20 0 10 0 0 -10 0 0
"""
# 1-based lines of GOOD: 25 MOTION, 26 Frames, 27 Frame Time, 28-29 data.


def write(tmp_path, text, name="m.bvh", newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_good_file(tmp_path):
    clip = motion.load_bvh(write(tmp_path, GOOD))
    assert clip.joint_names == ("Hips", "LeftLeg", "RightLeg")
    assert list(clip.parents) == [-1, 0, 0]
    assert clip.num_frames == 2 and clip.fps == 30.0
    np.testing.assert_allclose(clip.root_translation, [[1, 90, 2], [1, 91, 3]])
    # LeftLeg's end site hangs below it: with Z then X rotation 5 deg about x at frame 0.
    ends = clip.end_site_positions()
    assert ends.shape == (2, 2, 3)


@pytest.mark.parametrize("newline", ["\r\n", "\n"])
def test_tabs_crlf_trailing_spaces_and_braces_on_name_lines(tmp_path, newline):
    text = GOOD.replace("  ", "\t").replace("ROOT Hips\n{", "ROOT Hips {").replace("JOINT LeftLeg\n\t{", "JOINT LeftLeg {")
    text = text.replace("\n", "   \n").replace("Frame Time: 0.033333", "Frame Time:\t.033333")
    a = motion.load_bvh(write(tmp_path, GOOD))
    b = motion.load_bvh(write(tmp_path, text, "b.bvh", newline))
    np.testing.assert_array_equal(a.global_positions(), b.global_positions())


def test_names_with_colons_and_scientific_numbers(tmp_path):
    text = GOOD.replace("Hips", "mixamorig:Hips").replace("LeftLeg", "mixamorig:LeftLeg").replace(
        "RightLeg", "mixamorig:RightLeg").replace("1 90 2 0 10", "1e0 9.0e+01 .2e1 0 1e+01").replace("-5 0 0\n1", "-5 1e-05 0\n1")
    clip = motion.load_bvh(write(tmp_path, text))
    assert clip.joint_names[0] == "mixamorig:Hips"
    np.testing.assert_allclose(clip.root_translation[0], [1, 90, 2])
    assert clip.skeleton.mirror_map.tolist() == [0, 2, 1]


def test_frame_wrapped_over_lines(tmp_path):
    text = GOOD.replace("1 90 2 0 10 0 5 0 0 -5 0 0", "1 90 2 0 10 0\n5 0 0\n-5 0 0")
    a = motion.load_bvh(write(tmp_path, GOOD))
    b = motion.load_bvh(write(tmp_path, text, "b.bvh"))
    np.testing.assert_array_equal(a.global_positions(), b.global_positions())


def test_zero_frames(tmp_path):
    text = GOOD.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.01\n"
    clip = motion.load_bvh(write(tmp_path, text))
    assert clip.num_frames == 0 and clip.global_positions().shape == (0, 3, 3)
    motion.save_bvh(clip, tmp_path / "again.bvh")
    assert motion.load_bvh(tmp_path / "again.bvh").num_frames == 0


def test_position_channels_replace_offset_and_zero_channel_joints(tmp_path):
    text = GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation").replace(
        "CHANNELS 3 Xrotation Yrotation Zrotation\n", "")
    text = text.replace("1 90 2 0 10 0 5 0 0 -5 0 0", "1 90 2 0 10 0 7 -30 1 5 0 0").replace(
        "1 91 3 0 20 0 10 0 0 -10 0 0", "1 91 3 0 20 0 7 -31 1 10 0 0")
    clip = motion.load_bvh(write(tmp_path, text))
    assert clip.skeleton.channels[2] == ()
    assert clip.translations is not None
    np.testing.assert_allclose(clip.translations[:, 1], [[7, -30, 1], [7, -31, 1]])
    pos = clip.global_positions()
    # The root is rotated 10 deg about x (Zrotation 0, Xrotation 10): LeftLeg sits at R(7, -30, 1).
    from scipy.spatial.transform import Rotation
    r = Rotation.from_euler("ZXY", [0, 10, 0], degrees=True)
    np.testing.assert_allclose(pos[0, 1], np.array([1, 90, 2]) + r.apply([7, -30, 1]), atol=1e-12)
    motion.save_bvh(clip, tmp_path / "again.bvh")
    again = motion.load_bvh(tmp_path / "again.bvh")
    np.testing.assert_allclose(again.global_positions(), pos, atol=1e-9)


def test_save_adds_channels_a_motion_needs(tmp_path):
    clip = motion.load_bvh(write(tmp_path, GOOD.replace("CHANNELS 3 Xrotation Yrotation Zrotation\n", "").replace(
        "5 0 0 -5 0 0", "5 0 0").replace("10 0 0 -10 0 0", "10 0 0")))
    assert clip.skeleton.channels[2] == ()
    # Mirroring gives the 0-channel RightLeg the LeftLeg's rotation: saving must keep it.
    m = clip.mirror()
    motion.save_bvh(m, tmp_path / "m.bvh")
    again = motion.load_bvh(tmp_path / "m.bvh")
    assert len(again.skeleton.channels[2]) == 3
    np.testing.assert_allclose(again.global_positions(), m.global_positions(), atol=1e-9)


BROKEN = [
    # (description, transform of GOOD, expected 1-based line, words in the message)
    ("short motion line", lambda t: t.replace("1 91 3 0 20 0 10 0 0 -10 0 0", "1 91 3 0 20 0 10 0 0 -10 0"), 29, "11 values"),
    ("long motion line", lambda t: t.replace("1 90 2 0 10 0 5 0 0 -5 0 0", "1 90 2 0 10 0 5 0 0 -5 0 0 4"), 28, "13 values"),
    ("word for a number", lambda t: t.replace("1 91 3 0 20", "1 91 3 zero 20"), 29, "'zero'"),
    ("word in OFFSET", lambda t: t.replace("OFFSET 10 -40 0", "OFFSET 10 abc 0"), 8, "'abc'"),
    ("unknown channel", lambda t: t.replace("3 Zrotation Xrotation Yrotation", "3 Zrotation Xrotation Wrotation"), 9, "Wrotation"),
    ("unbalanced: missing brace", lambda t: t.replace("    }\n  }\n  JOINT RightLeg", "    }\n  JOINT RightLeg", 1), 24, "not closed"),
    ("unbalanced: extra brace", lambda t: t.replace("}\nMOTION", "}\n}\nMOTION"), 25, "unbalanced"),
    ("frames say more", lambda t: t.replace("Frames: 2", "Frames: 3"), 26, "Frames: says 3"),
    ("frames say fewer", lambda t: t.replace("Frames: 2", "Frames: 1"), 26, "Frames: says 1"),
    ("nan", lambda t: t.replace("1 91 3 0 20", "1 91 nan 0 20"), 29, "not finite"),
    ("inf", lambda t: t.replace("1 90 2 0 10", "1 90 2 -inf 10"), 28, "not finite"),
    ("zero frame time", lambda t: t.replace("Frame Time: 0.033333", "Frame Time: 0"), 27, "positive"),
    ("negative frame time", lambda t: t.replace("Frame Time: 0.033333", "Frame Time: -0.1"), 27, "positive"),
    ("missing frame time", lambda t: t.replace("Frame Time: 0.033333\n", ""), 27, "Frame Time"),
    ("no hierarchy", lambda t: t.replace("HIERARCHY", "HIERARCHIE"), 1, "HIERARCHY"),
    ("truncated header", lambda t: t.split("  JOINT RightLeg")[0], 14, "file ends"),
    ("non-integer frames", lambda t: t.replace("Frames: 2", "Frames: two"), 26, "whole number"),
    ("wrapped frame misaligned", lambda t: t.replace("1 90 2 0 10 0 5 0 0 -5 0 0\n1 91 3 0 20 0 10 0 0 -10 0 0",
                                                     "1 90 2 0 10 0\n5 0 0 -5 0 0 1\n91 3 0 20 0 10 0 0 -10 0 0"), 29, "frame 1 ends"),
]


@pytest.mark.parametrize("desc,transform,line,words", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_files_name_file_and_line(tmp_path, desc, transform, line, words):
    p = write(tmp_path, transform(GOOD), "broken.bvh")
    with pytest.raises(MotionFormatError) as e:
        motion.load_bvh(p)
    assert isinstance(e.value, ValueError)
    assert e.value.line == line, str(e.value)
    assert str(e.value).startswith(f"{p}:{line}: "), str(e.value)
    assert words in str(e.value)


def test_empty_and_binary_files(tmp_path):
    for data in (b"", b"\x00\x01\xff\xfe garbage"):
        p = tmp_path / "x.bvh"
        p.write_bytes(data)
        with pytest.raises(MotionFormatError) as e:
            motion.load_bvh(p)
        assert str(p) in str(e.value)
