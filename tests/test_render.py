"""Offscreen rendering (motion/render.py) and ``primo render``: small images, few frames.

Tests that draw need an OpenGL context (EGL or OSMesa without a display); where none can be
made they skip, saying why. Writing GIFs, PNG sheets and the MP4 plumbing need no GL.
"""
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image

import motion
import retarget
from conftest import REPO
from motion import characters, render
from motion.characters import CharacterMotion

WALK = REPO / "data_fixtures" / "walk_cycle.bvh"
W, H = 96, 72


@pytest.fixture(scope="module")
def gl():
    try:
        render.check_rendering()
    except render.RenderUnavailableError as e:
        pytest.skip(f"no offscreen OpenGL on this machine: {e}")


@pytest.fixture(scope="module")
def humanoid():
    return characters.load("humanoid")


@pytest.fixture(scope="module")
def walk(humanoid):
    return retarget.retarget(motion.load(WALK), humanoid, fps=30)


def slide(character, metres=6.0, frames=45, axis=0):
    """The rest pose carried ``metres`` along world ``axis`` over ``frames``."""
    qpos = np.tile(character.model.qpos0, (frames, 1))
    qpos[:, axis] += np.linspace(0.0, metres, frames)
    return qpos


def centroids(masks):
    out = []
    for m in masks:
        ys, xs = np.nonzero(m)
        assert len(xs), "the character is not in the picture"
        out.append((xs.mean() / m.shape[1], ys.mean() / m.shape[0]))
    return np.array(out)


def distinct_frames(n, h=H, w=W):
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(n, h, w, 3), dtype=np.uint8)


# --- drawing --------------------------------------------------------------------------------

def test_frames_show_the_character_on_the_floor(gl, humanoid, walk):
    picks = [0, 20, 40]
    frames = render.render_frames(humanoid, walk.qpos, W, H, fps=walk.fps, indices=picks)
    masks = render.render_masks(humanoid, walk.qpos, W, H, fps=walk.fps, indices=picks)
    assert frames.shape == (3, H, W, 3) and frames.dtype == np.uint8
    assert frames.std() > 10, "a flat, blank image"
    for image, mask in zip(frames, masks):
        share = mask.mean()
        assert 0.02 < share < 0.5, f"the character covers {share:.0%} of the image"
        body, rest = image[mask].astype(float).mean(axis=0), image[~mask].astype(float).mean(axis=0)
        assert np.abs(body - rest).max() > 20, "the character does not stand out from the floor"
        # Upright: its box on screen is much taller than wide.
        ys, xs = np.nonzero(mask)
        assert ys.max() - ys.min() > 1.5 * (xs.max() - xs.min())
        # The floor fills the bottom rows; the sky (fog colour, not black) the top.
        assert image[-1].mean() > 5 and image[0].mean() > 100


def test_the_character_moved_away_leaves_only_floor(gl, humanoid, walk):
    """The same camera with the character 100 m off: the picture changes where it stood."""
    qpos = walk.qpos[:10]
    track = render.camera_track(humanoid, qpos, walk.fps)
    away = qpos.copy()
    away[:, 0] += 100.0
    near = render.render_frames(humanoid, qpos, W, H, camera=track, indices=[5])[0].astype(int)
    empty = render.render_frames(humanoid, away, W, H, camera=track, indices=[5])[0].astype(int)
    mask = render.render_masks(humanoid, qpos, W, H, camera=track, indices=[5])[0]
    assert not render.render_masks(humanoid, away, W, H, camera=track, indices=[5])[0].any()
    changed = np.abs(near - empty).max(axis=-1) > 12
    assert changed[mask].mean() > 0.8  # the character's pixels differ from the floor behind them
    assert changed[~mask].mean() < 0.1  # and little else does (its shadow and reflection)


@pytest.mark.parametrize("axis", [0, 1])
def test_follow_camera_keeps_a_sliding_character_centred(gl, humanoid, axis):
    qpos = slide(humanoid, metres=6.0, frames=45, axis=axis)
    c = centroids(render.render_masks(humanoid, qpos, W, H, fps=30))
    assert np.abs(c[:, 0] - 0.5).max() < 0.08, c[:, 0]
    assert np.abs(c[:, 1] - 0.5).max() < 0.15, c[:, 1]
    assert np.ptp(c, axis=0).max() < 0.05  # not even a drift
    fixed = centroids(render.render_masks(humanoid, qpos, W, H, fps=30, camera="fixed"))
    assert np.ptp(fixed[:, 0]) > 0.3  # a still camera sees it cross the picture...
    assert ((fixed > 0.02) & (fixed < 0.98)).all()  # ...and keeps it in view


def test_follow_camera_keeps_a_walker_centred(gl, humanoid, walk):
    root = walk.qpos[:, :2]
    assert np.linalg.norm(root[-1] - root[0]) > 2.0  # it travels
    c = centroids(render.render_masks(humanoid, walk.qpos, W, H, fps=walk.fps, indices=range(0, 61, 4)))
    assert np.abs(c[:, 0] - 0.5).max() < 0.12, c[:, 0]
    assert np.abs(c[:, 1] - 0.5).max() < 0.2, c[:, 1]


def test_follow_camera_is_smooth_and_does_not_lag(humanoid):
    # A walk's pelvis sways 5 cm side to side at the step rate and jitters by a centimetre.
    qpos = slide(humanoid, metres=4.0, frames=90)
    t = np.arange(90) / 30
    qpos[:, 1] += 0.05 * np.sin(2 * np.pi * 2 * t) + np.random.default_rng(1).normal(0, 0.01, 90)
    track = render.camera_track(humanoid, qpos, 30)
    root = humanoid.forward_kinematics(qpos)["xpos"][:, render.root_body(humanoid)]
    jerk = lambda p: np.abs(np.diff(p, 2, axis=0)).max()  # noqa: E731
    assert jerk(track.lookat[:, :2]) < 0.1 * jerk(root[:, :2])
    assert np.abs(track.lookat[:, 1]).max() < 0.02  # the sway is smoothed away
    assert np.ptp(track.lookat[:, 2]) < 0.01
    # Zero-phase: a constant velocity is followed exactly, ends included.
    qpos = slide(humanoid, metres=3.0, frames=30)
    lookat = render.camera_track(humanoid, qpos, 30).lookat
    root = humanoid.forward_kinematics(qpos)["xpos"][:, render.root_body(humanoid)]
    np.testing.assert_allclose(lookat[:, :2], root[:, :2], atol=1e-9)


def test_camera_faces_the_side_of_the_travel(humanoid):
    for axis, heading in ((0, 0.0), (1, 90.0)):
        track = render.camera_track(humanoid, slide(humanoid, 3.0, 20, axis), 30)
        expected = (heading + 90 + render.AZIMUTH_FROM_SIDE + 180) % 360 - 180
        assert track.azimuth == pytest.approx(expected)
        assert track.elevation < 0 and track.distance > 2.0


def test_bad_frames_and_sizes_are_value_errors(humanoid):
    with pytest.raises(ValueError, match="qpos"):
        render.render_frames(humanoid, np.zeros((3, 5)), W, H)
    with pytest.raises(ValueError, match="width"):
        render.render_frames(humanoid, slide(humanoid, frames=2), 0, H)
    with pytest.raises(ValueError, match="camera"):
        render.camera_track(humanoid, slide(humanoid, frames=2), camera="orbit")
    with pytest.raises(ValueError, match="no frames"):
        render.camera_track(humanoid, np.zeros((0, humanoid.model.nq)))


# --- files ------------------------------------------------------------------------------------

def test_gif_has_every_frame_loops_and_plays_in_real_time(tmp_path):
    path = render.save_gif(distinct_frames(7), tmp_path / "a.gif", fps=30)
    with Image.open(path) as im:
        assert im.n_frames == 7 and im.size == (W, H) and im.info["loop"] == 0
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
    assert sum(durations) == pytest.approx(7 * 1000 / 30, abs=10)
    assert not list(tmp_path.glob(".*.tmp"))


def test_subsample_step():
    assert render.subsample_step(30, None) == 1
    assert render.subsample_step(30, 10) == 3
    assert render.subsample_step(60, 24) == 2
    assert render.subsample_step(30, 60) == 1
    with pytest.raises(ValueError):
        render.subsample_step(30, 0)


def test_contact_sheet_grid_and_border():
    frames = distinct_frames(12)
    sheet = render.contact_sheet(frames, columns=4, border=2)
    assert sheet.shape == (3 * H + 4 * 2, 4 * W + 5 * 2, 3)
    np.testing.assert_array_equal(sheet[2:2 + H, 2:2 + W], frames[0])
    np.testing.assert_array_equal(sheet[2 + H + 2:2 + 2 * H + 2, 2 + W + 2:2 + 2 * W + 2], frames[5])
    assert (sheet[0] == render.SHEET_BORDER_RGB).all() and (sheet[:, -1] == render.SHEET_BORDER_RGB).all()
    # A short last row is padded with the border colour.
    sheet = render.contact_sheet(frames[:5], columns=4, border=2)
    assert sheet.shape == (2 * H + 3 * 2, 4 * W + 5 * 2, 3)
    assert (sheet[-2 - H:-2, -2 - W:-2] == render.SHEET_BORDER_RGB).all()


def test_png_sheet_of_evenly_spaced_or_every_kth_frame(tmp_path):
    idx = render.still_indices(30)
    assert len(idx) == 12 and idx[0] == 0 and idx[-1] == 29
    assert list(render.still_indices(30, every=5)) == [0, 5, 10, 15, 20, 25]
    assert list(render.still_indices(3)) == [0, 1, 2]
    with pytest.raises(ValueError, match="too large"):
        render.still_indices(10_000, every=1)
    frames = distinct_frames(30)
    for every, n in ((None, 12), (5, 6)):
        path = render.save_sheet(frames, tmp_path / f"s{every}.png", every=every)
        cols = render.sheet_columns(n, W, H)
        rows = -(-n // cols)
        b = render.SHEET_BORDER
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size == (cols * W + (cols + 1) * b, rows * H + (rows + 1) * b)
    assert render.sheet_columns(12, 480, 360) == 4


def test_mp4_without_an_encoder_writes_a_png_sheet(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "find_ffmpeg", lambda: None)
    kind, where = render.save(distinct_frames(10), tmp_path / "walk.mp4", fps=10)
    assert kind == "sheet" and where == tmp_path / "walk.png"
    assert where.is_file() and not (tmp_path / "walk.mp4").exists()
    with pytest.raises(OSError, match="no ffmpeg"):
        render.save_video(distinct_frames(2), tmp_path / "x.mp4", 10)


FAKE_FFMPEG = """\
    import sys
    args = sys.argv[1:]
    data = sys.stdin.buffer.read()
    size = args[args.index("-s") + 1]
    if {fail}:
        sys.stderr.write("Unknown encoder 'libx264'\\n")
        sys.exit(1)
    with open(args[-1], "w") as f:
        f.write(f"{{size}} {{args[args.index('-framerate') + 1]}} {{len(data)}}")
"""


def fake_ffmpeg(tmp_path, fail=False):
    exe = tmp_path / ("bad-ffmpeg" if fail else "ffmpeg")
    exe.write_text(f"#!{sys.executable}\n" + textwrap.dedent(FAKE_FFMPEG.format(fail=fail)))
    exe.chmod(0o755)
    return str(exe)


def test_mp4_pipes_raw_frames_to_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "find_ffmpeg", lambda: fake_ffmpeg(tmp_path))
    kind, where = render.save(distinct_frames(4), tmp_path / "out.mp4", fps=12.5)
    assert kind == "video" and where == tmp_path / "out.mp4"
    assert where.read_text() == f"{W}x{H} 12.5 {4 * W * H * 3}"
    with pytest.raises(OSError, match="libx264"):
        render.save_video(distinct_frames(2), tmp_path / "bad.mp4", 10, ffmpeg=fake_ffmpeg(tmp_path, fail=True))
    assert not (tmp_path / "bad.mp4").exists() and not list(tmp_path.glob(".*.tmp"))


def test_unknown_output_type():
    with pytest.raises(ValueError, match="expected .mp4, .gif, .png"):
        render.output_kind("walk.avi")


# --- the CLI ----------------------------------------------------------------------------------

def primo(*args):
    r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO)
    assert "Traceback" not in r.stderr, r.stderr
    return r


def test_cli_renders_a_bvh_to_gif(gl, tmp_path):
    out = tmp_path / "walk.gif"
    r = primo("render", WALK, "--character", "humanoid", "--out", out, "--width", W, "--height", H, "--fps", 10)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "10 fps" in r.stdout
    with Image.open(out) as im:
        assert im.size == (W, H) and im.n_frames == 21  # 2 s at 10 fps
    assert [p.name for p in tmp_path.iterdir()] == ["walk.gif"]


def test_cli_character_motion_png_sheet_and_mp4_fallback(gl, tmp_path):
    biped = characters.load("biped")
    src = tmp_path / "biped.npz"
    CharacterMotion("biped", slide(biped, 2.0, 20), np.zeros((20, biped.model.nv)), 30.0, "slide").save(src)
    out = tmp_path / "sheet.png"
    r = primo("render", src, "--out", out, "--width", W, "--height", H, "--every", 5)
    assert r.returncode == 0, r.stderr
    assert "the biped" in r.stdout and "4 of 20 frames" in r.stdout
    with Image.open(out) as im:
        cols = render.sheet_columns(4, W, H)
        assert im.size[0] == cols * W + (cols + 1) * render.SHEET_BORDER
    r = primo("render", src, "--out", tmp_path / "v.mp4", "--width", W, "--height", H)
    assert r.returncode == 0, r.stderr
    if render.find_ffmpeg() is None:
        assert "no ffmpeg" in r.stdout and (tmp_path / "v.png").is_file() and not (tmp_path / "v.mp4").exists()
    else:
        assert (tmp_path / "v.mp4").stat().st_size > 0


def one_line_error(r, *words):
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("primo render: error:"), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_cli_errors_are_one_line(tmp_path):
    one_line_error(primo("render", WALK, "--character", "robot", "--out", tmp_path / "a.gif"), "unknown character",
                   "robot")
    one_line_error(primo("render", tmp_path / "missing.bvh", "--out", tmp_path / "a.gif"), "missing.bvh")
    one_line_error(primo("render", WALK, "--out", tmp_path / "a.avi"), "a.avi")
    one_line_error(primo("render", WALK, "--out", tmp_path / "a.gif", "--every", 3), "--every")
    one_line_error(primo("render", WALK, "--out", tmp_path / "a.gif", "--width", 0), "--width")
    one_line_error(primo("render", WALK, "--out", tmp_path / "nowhere" / "a.gif"), "nowhere")
    biped = characters.load("biped")
    src = tmp_path / "biped.npz"
    CharacterMotion("biped", slide(biped, 1.0, 5), np.zeros((5, biped.model.nv)), 30.0, "slide").save(src)
    one_line_error(primo("render", src, "--character", "humanoid", "--out", tmp_path / "a.gif"), "biped", "humanoid")
    assert not list(tmp_path.glob("*.gif"))
