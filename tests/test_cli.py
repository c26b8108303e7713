"""The primo CLI as a user runs it: a real subprocess, exit codes, no tracebacks."""
import json
import subprocess
import sys

import numpy as np
import pytest

import motion
from conftest import MOTIONS, REPO, needs_shared

WALK = REPO / "data_fixtures" / "walk_cycle.bvh"
WAVE = REPO / "data_fixtures" / "humanoid_wave.json"


def primo(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO)
    assert "Traceback" not in r.stderr, r.stderr
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.mark.parametrize("cmd", [[], ["inspect"], ["convert"]])
def test_help_explains_every_flag(cmd):
    out = primo(*cmd, "--help").stdout
    assert "usage: primo" in out
    if cmd == ["convert"]:
        for flag in ("--fps", "--up", "--from-up", "--units", "--mirror", "--layout", "--positions"):
            assert flag in out


def test_inspect_text_and_json():
    text = primo("inspect", WALK).stdout
    assert "frames 121 at 60 fps" in text and "LeftUpLeg" in text and "cm (guessed)" in text
    info = json.loads(primo("inspect", WALK, "--json").stdout)
    assert info["frames"] == 121 and info["joints"] == 21 and info["units"] == "cm"
    assert info["up"] == "y" and info["lateral_axis"] == "x" and abs(info["height_m"] - 1.73) < 0.05
    assert info["joint_tree"][4] == {"name": "LeftToe", "parent": "LeftFoot", "channels": [], "offset": [0, -4, 12]}


def test_convert_bvh_to_npz_in_metres_z_up_30fps(tmp_path):
    out = tmp_path / "walk.npz"
    r = primo("convert", WALK, out, "--units", "auto", "--up", "z", "--fps", "30")
    assert "61 frames at 30 fps" in r.stdout
    clip = motion.load_clip(out)
    src = motion.load_bvh(WALK)
    assert clip.units == "m" and clip.up == "z" and clip.fps == 30
    p = src.global_positions()[::2] * 0.01
    np.testing.assert_allclose(clip.global_positions(), np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1), atol=1e-12)


def test_convert_positions_csv(tmp_path):
    out = tmp_path / "pos.csv"
    primo("convert", WAVE, out, "--positions")
    header = out.read_text().splitlines()[0].split(",")
    assert header[:5] == ["frame", "time", "root.x", "root.y", "root.z"]
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    clip = motion.load_keyframes(WAVE)
    np.testing.assert_allclose(table[:, 2:].reshape(clip.num_frames, -1, 3), clip.global_positions(), atol=1e-8)


def test_convert_keyframes_to_bvh_and_back(tmp_path):
    primo("convert", WAVE, tmp_path / "wave.bvh", "--fps", "30")
    primo("convert", tmp_path / "wave.bvh", tmp_path / "wave.json")
    a = motion.load_keyframes(WAVE, fps=30)
    b = motion.load_keyframes(tmp_path / "wave.json")
    np.testing.assert_allclose(b.global_positions(), a.global_positions(), atol=1e-7)


@needs_shared()
def test_convert_large_shared_file_with_mirror(tmp_path):
    out = tmp_path / "m.bvh"
    primo("convert", MOTIONS / "cmu" / "01_01.bvh", out, "--mirror")
    a, b = motion.load_bvh(MOTIONS / "cmu" / "01_01.bvh"), motion.load_bvh(out)
    sign = np.array([-1, 1, 1])
    np.testing.assert_allclose(b.global_positions(), (a.global_positions() * sign)[:, a.skeleton.mirror_map],
                               atol=1e-6 * a.height())


def test_errors_are_one_line_with_nonzero_exit(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text(WALK.read_text().replace("Frames: 121", "Frames: 120"))
    r = primo("inspect", bad, check=False)
    assert r.returncode == 1 and f"{bad}:" in r.stderr and "Frames: says 120" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = primo("convert", WALK, tmp_path / "x.json", check=False)
    assert r.returncode == 1 and "retarget" in r.stderr and not (tmp_path / "x.json").exists()
    r = primo("inspect", tmp_path / "missing.bvh", check=False)
    assert r.returncode == 1 and "missing.bvh" in r.stderr
    r = primo("convert", WALK, tmp_path / "x.xyz", check=False)
    assert r.returncode == 1 and "unknown motion file type" in r.stderr
    r = primo("convert", WALK, tmp_path / "x.npz", "--fps", "-3", check=False)
    assert r.returncode == 1 and "--fps" in r.stderr
    r = primo("convert", WALK, tmp_path / "x.npz", "--units", "furlongs", check=False)
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_failed_write_leaves_existing_output_untouched(tmp_path):
    out = tmp_path / "keep.json"
    out.write_text("precious")
    r = primo("convert", WALK, out, check=False)
    assert r.returncode == 1 and out.read_text() == "precious"
    assert list(tmp_path.iterdir()) == [out]
