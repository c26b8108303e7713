"""Offscreen rendering of a character motion with MuJoCo: frames, contact sheets, GIF, MP4.

``render_frames(character, qpos)`` gives (F, H, W, 3) uint8 images of the character playing
``qpos`` (F, nq) on its checkered floor, seen by a camera that follows the root body
horizontally at a fixed distance, azimuth and elevation (``camera="follow"``, smoothed without
lag so it neither jitters nor trails), or by one still camera that frames the whole motion
(``camera="fixed"``). ``save`` writes frames by extension: an animated ``.gif`` (Pillow), an
``.mp4`` (an ``ffmpeg`` on PATH or the ``imageio_ffmpeg`` package's, when either exists; a
``.png`` contact sheet otherwise) or a ``.png`` contact sheet of evenly spaced stills. Every file
is written atomically (``primo.files``).

Headless: without a display, ``MUJOCO_GL`` defaults to ``egl`` (Mesa's software EGL works); set
``MUJOCO_GL=osmesa`` to use OSMesa instead. MuJoCo picks its OpenGL backend once per process, so
a backend that fails cannot be swapped for another in the same process: the failure is reported
as ``RenderUnavailableError`` naming the variable and the packages to install.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (after MUJOCO_GL is chosen)
import numpy as np  # noqa: E402
from scipy.ndimage import gaussian_filter1d  # noqa: E402
from tqdm import tqdm  # noqa: E402

from primo.files import atomic_open, atomic_write_bytes  # noqa: E402

from .characters import Character  # noqa: E402

DEFAULT_WIDTH, DEFAULT_HEIGHT = 480, 360
MAX_SIZE = 4096
SHEET_STILLS = 12
MAX_STILLS = 100
GIF_MAX_FPS = 50.0  # GIF delays are in 1/100 s and players slow anything under 2/100 s down
CAMERAS = ("follow", "fixed")

# The camera: 30 degrees round from a side view towards the character's front, 25 degrees
# above the horizon (which keeps the horizon, and the black behind it, out of the picture:
# MuJoCo's default field of view is 45 degrees high), far enough that the character fills
# about 60% of the image's height.
AZIMUTH_FROM_SIDE = 30.0
ELEVATION = -25.0
DISTANCE_PER_SIZE = 2.0
FOLLOW_SMOOTHING_S = 0.3  # Gaussian sigma of the followed root position, seconds
MIN_TRAVEL = 0.5  # metres: less than this and the camera faces the root's mean heading instead

# Light and sky: the characters' one light shines straight down; the headlight lights what
# the camera sees. Fog of the sky's colour starts past the character and fades the floor out.
HEADLIGHT_AMBIENT = 0.35
HEADLIGHT_DIFFUSE = 0.6
HEADLIGHT_SPECULAR = 0.2
SKY_RGBA = (0.75, 0.82, 0.9, 1.0)
FOG_DEPTH_PER_DISTANCE = 4.0

SHEET_BORDER = 2
SHEET_BORDER_RGB = (235, 235, 235)

GL_PACKAGES = "libegl1 and libgl1-mesa-dri for EGL, or libosmesa6 for OSMesa"


class RenderUnavailableError(OSError):
    """No OpenGL context could be made on this machine (no display, EGL or OSMesa)."""


# --------------------------------------------------------------------------------------------
# OpenGL backend


def gl_backend() -> str:
    """The backend this process renders with: "egl", "osmesa", or "glfw" (a window system:
    MUJOCO_GL unset with a display, or "glfw")."""
    from mujoco.rendering.classic import gl_context

    name = getattr(gl_context, "_MUJOCO_GL", None)
    name = os.environ.get("MUJOCO_GL", "") if name is None else name
    return name.strip().lower() if name.strip().lower() in ("egl", "osmesa") else "glfw"


def _use_backend(name: str) -> None:
    """Hand MuJoCo's renderer the "egl" or "osmesa" context. MuJoCo reads MUJOCO_GL when it
    is first imported, which may be before this module chose "egl" (no display)."""
    from mujoco.rendering.classic import gl_context

    if name == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    gl_context.GLContext = GLContext
    gl_context._MUJOCO_GL = name


def _wanted_backend() -> str:
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    return wanted if wanted in ("egl", "osmesa") else "glfw"


def _unavailable(error: BaseException, warned: list, backend: str) -> RenderUnavailableError:
    import re

    messages = [str(w.message) for w in warned] + [str(error)]
    detail = next((m.strip().splitlines()[0] for m in messages if m.strip()), type(error).__name__)
    detail = re.sub(r"^\(\d+\) b'(.*)'$", r"\1", detail)  # glfw's "(65550) b'X11: ...'"
    setting = os.environ.get("MUJOCO_GL")
    return RenderUnavailableError(
        f"cannot render: no OpenGL context from {backend} "
        f"({'MUJOCO_GL=' + setting if setting else 'MUJOCO_GL unset'}: {detail}); to render without a display "
        f"set MUJOCO_GL=egl or MUJOCO_GL=osmesa, with the Debian packages {GL_PACKAGES}")


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A mujoco.Renderer, or RenderUnavailableError. No second backend is tried after a failure:
    MuJoCo cannot make a context of another kind once one has failed in the process."""
    import warnings

    with warnings.catch_warnings(record=True) as warned:  # glfw warns instead of raising
        warnings.simplefilter("always")
        try:
            if gl_backend() != _wanted_backend():
                _use_backend(_wanted_backend())
            return mujoco.Renderer(model, height, width)
        except (ValueError, TypeError):
            raise
        except Exception as e:  # ImportError, RuntimeError, FatalError, EGL errors: all "no GL here"
            raise _unavailable(e, warned, gl_backend()) from None


_CHECKED: RenderUnavailableError | bool = False


def check_rendering() -> None:
    """Raise RenderUnavailableError unless this process can render (tried once, remembered)."""
    global _CHECKED
    if _CHECKED is True:
        return
    if isinstance(_CHECKED, RenderUnavailableError):
        raise _CHECKED
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    model = spec.compile()
    try:
        with _renderer(model, 8, 8) as r:
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            r.update_scene(data)
            r.render()
    except RenderUnavailableError as e:
        _CHECKED = e
        raise
    except Exception as e:  # a context that is made but cannot draw
        _CHECKED = _unavailable(e, [], gl_backend())
        raise _CHECKED from None
    _CHECKED = True


# --------------------------------------------------------------------------------------------
# Camera


@dataclass
class CameraTrack:
    """Per frame: the point looked at (F, 3), and the fixed distance, azimuth and elevation
    (degrees, MuJoCo's free camera convention) it is seen from."""

    lookat: np.ndarray
    distance: float
    azimuth: float
    elevation: float


def root_body(character: Character) -> int:
    """The body holding the character's free joint (its root)."""
    m = character.model
    for j in range(m.njnt):
        if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            return int(m.jnt_bodyid[j])
    return 1


def character_size(character: Character) -> float:
    """The larger of the character's standing height and its horizontal span at rest (m)."""
    m = character.model
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    solid = m.geom_type != int(mujoco.mjtGeom.mjGEOM_PLANE)
    xy = data.geom_xpos[solid, :2]
    r = m.geom_rbound[solid, None]
    span = float(((xy + r).max(axis=0) - (xy - r).min(axis=0)).max()) if solid.any() else 1.0
    return max(character.standing_height(), span, 0.2)


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 without lag or end bias: the ends are extended by point
    reflection, which a constant velocity passes through unchanged."""
    if sigma <= 0 or len(x) < 3:
        return x.copy()
    n = min(len(x) - 1, int(math.ceil(4 * sigma)))
    head = 2 * x[0] - x[1:n + 1][::-1]
    tail = 2 * x[-1] - x[-n - 1:-1][::-1]
    padded = np.concatenate([head, x, tail])
    # The kernel reaches no further than the padding (short clips get a shorter one).
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest", truncate=n / sigma)[n:n + len(x)]


def camera_track(character: Character, qpos: np.ndarray, fps: float = 30.0, camera: str = "follow",
                 aspect: float = DEFAULT_WIDTH / DEFAULT_HEIGHT) -> CameraTrack:
    """Where the camera looks in each frame of ``qpos`` (F, nq). "follow": at the smoothed root
    position (horizontally) and the smoothed middle of the character's height; "fixed": at the
    middle of the whole motion, from far enough to keep all of it in view (``aspect``: W / H)."""
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; expected one of {', '.join(CAMERAS)}")
    qpos = np.asarray(qpos, dtype=np.float64).reshape(-1, character.model.nq)
    F = len(qpos)
    if F == 0:
        raise ValueError("no frames to render")
    m = character.model
    fk = character.forward_kinematics(qpos)
    root = fk["xpos"][:, root_body(character)]
    solid = m.geom_type != int(mujoco.mjtGeom.mjGEOM_PLANE)
    if solid.any():
        gz = fk["geom_xpos"][:, solid, 2]
        r = m.geom_rbound[solid]
        mid_z = 0.5 * ((gz - r).min(axis=1) + (gz + r).max(axis=1))
    else:
        mid_z = root[:, 2]
    sigma = FOLLOW_SMOOTHING_S * fps
    xy = _smooth(root[:, :2], sigma)
    z = _smooth(mid_z, 3 * sigma)
    size = character_size(character)
    distance = DISTANCE_PER_SIZE * size

    # Face the side of the overall direction of travel (or of the root's mean heading when the
    # motion stays in place), turned a little towards the front.
    travel = xy[-1] - xy[0]
    if np.linalg.norm(travel) >= MIN_TRAVEL:
        heading = math.degrees(math.atan2(travel[1], travel[0]))
    else:
        w, x, y, zq = fk["xquat"][:, root_body(character)].T
        fwd = np.stack([1 - 2 * (y * y + zq * zq), 2 * (x * y + w * zq)], axis=-1).mean(axis=0)
        heading = math.degrees(math.atan2(fwd[1], fwd[0])) if np.linalg.norm(fwd) > 1e-6 else 0.0
    azimuth = (heading + 90.0 + AZIMUTH_FROM_SIDE + 180.0) % 360.0 - 180.0

    lookat = np.concatenate([xy, z[:, None]], axis=1)
    if camera == "fixed":
        lo, hi = lookat.min(axis=0), lookat.max(axis=0)
        centre = 0.5 * (lo + hi)
        a = math.radians(azimuth)
        right = np.array([math.sin(a), -math.cos(a)])  # the image's right, horizontally
        along = np.array([math.cos(a), math.sin(a)])
        half_w = np.abs((lookat[:, :2] - centre[:2]) @ right).max() + 0.6 * size
        depth = np.abs((lookat[:, :2] - centre[:2]) @ along).max()
        tan_v = math.tan(math.radians(m.vis.global_.fovy) / 2)
        distance = max(distance, half_w / (tan_v * aspect) + depth)
        lookat = np.tile(centre, (F, 1))
    return CameraTrack(lookat, float(distance), float(azimuth), ELEVATION)


# --------------------------------------------------------------------------------------------
# Frames


def _check_size(width: int, height: int) -> None:
    for name, v in (("width", width), ("height", height)):
        if not (isinstance(v, (int, np.integer)) and 1 <= v <= MAX_SIZE):
            raise ValueError(f"{name} must be a whole number of pixels from 1 to {MAX_SIZE}, got {v}")


def _render_model(character: Character, track: CameraTrack, width: int, height: int) -> mujoco.MjModel:
    """A copy of the character's model to render with: an offscreen buffer of at least the
    image's size, a brighter headlight, and fog of the sky's colour that starts behind the
    character and hides where the floor meets the black background."""
    import copy

    m = copy.deepcopy(character.model)
    m.vis.global_.offwidth = max(width, m.vis.global_.offwidth)
    m.vis.global_.offheight = max(height, m.vis.global_.offheight)
    m.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
    m.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
    m.vis.headlight.specular[:] = HEADLIGHT_SPECULAR
    m.vis.rgba.fog[:] = SKY_RGBA
    extent = max(float(m.stat.extent), 1e-3)
    start = track.distance + 1.5 * character_size(character)
    m.vis.map.fogstart = start / extent
    m.vis.map.fogend = (start + FOG_DEPTH_PER_DISTANCE * track.distance) / extent
    return m


def _render(character: Character, qpos: np.ndarray, width: int, height: int, camera, fps: float,
            progress: bool, segmentation: bool, indices=None) -> np.ndarray:
    _check_size(width, height)
    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != character.model.nq:
        raise ValueError(f"qpos must be (frames, {character.model.nq}) for the {character.name}, "
                         f"got {qpos.shape}")
    if not np.isfinite(qpos).all():
        raise ValueError("qpos holds NaN or infinite values")
    if isinstance(camera, CameraTrack):
        track = camera
        if track.lookat.shape != (len(qpos), 3):
            raise ValueError(f"the camera track has {len(track.lookat)} frames, the motion {len(qpos)}")
    else:
        track = camera_track(character, qpos, fps, camera, aspect=width / height)
    indices = np.arange(len(qpos)) if indices is None else np.asarray(indices, dtype=int).reshape(-1)
    if len(indices) and (indices.min() < -len(qpos) or indices.max() >= len(qpos)):
        raise ValueError(f"frame indices must lie in 0..{len(qpos) - 1}")
    model = _render_model(character, track, width, height)
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = track.distance, track.azimuth, track.elevation
    shape = (len(indices), height, width) if segmentation else (len(indices), height, width, 3)
    out = np.zeros(shape, dtype=bool if segmentation else np.uint8)
    planes = np.flatnonzero(model.geom_type == int(mujoco.mjtGeom.mjGEOM_PLANE))
    with _renderer(model, width, height) as renderer:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = True
        if segmentation:
            renderer.enable_segmentation_rendering()
        bar = tqdm(indices, desc="rendering", unit="frame", leave=False,
                   disable=not (progress and sys.stderr.isatty()))
        for k, i in enumerate(bar):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            cam.lookat[:] = track.lookat[i]
            renderer.update_scene(data, cam)
            image = renderer.render()
            if segmentation:
                ids, types = image[..., 0], image[..., 1]
                out[k] = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0) & ~np.isin(ids, planes)
            else:
                out[k] = image
        bar.close()
    return out


def render_frames(character: Character, qpos: np.ndarray, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                  camera: str | CameraTrack = "follow", fps: float = 30.0, progress: bool = False,
                  indices=None) -> np.ndarray:
    """(F, H, W, 3) uint8 images of ``character`` in each pose of ``qpos`` (F, nq), played at
    ``fps`` (which sets how much the follow camera smooths). ``camera``: "follow", "fixed"
    (see ``camera_track``) or a ``CameraTrack`` of F frames. ``indices``: render only these
    frames (the camera still follows the whole motion). ``progress``: a tqdm bar on stderr
    when it is a terminal. Raises RenderUnavailableError when there is no OpenGL."""
    return _render(character, qpos, width, height, camera, fps, progress, False, indices)


def render_masks(character: Character, qpos: np.ndarray, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 camera: str | CameraTrack = "follow", fps: float = 30.0, indices=None) -> np.ndarray:
    """(F, H, W) bool: the pixels showing the character (not the floor, not the sky), seen by
    the same camera as ``render_frames``."""
    return _render(character, qpos, width, height, camera, fps, False, True, indices)


def subsample_step(motion_fps: float, fps: float | None) -> int:
    """Every how many frames a motion at ``motion_fps`` is shown to play at ``fps`` (None:
    every frame); a higher ``fps`` than the motion's shows every frame."""
    if fps is None:
        return 1
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    return max(1, int(round(motion_fps / fps)))


# --------------------------------------------------------------------------------------------
# Stills and files


def still_indices(num_frames: int, count: int = SHEET_STILLS, every: int | None = None) -> np.ndarray:
    """Which frames a contact sheet shows: ``count`` evenly spaced from the first to the last,
    or every ``every``-th from the first."""
    if num_frames <= 0:
        return np.zeros(0, dtype=int)
    if every is not None:
        if every < 1:
            raise ValueError(f"every must be at least 1, got {every}")
        idx = np.arange(0, num_frames, every)
    else:
        idx = np.unique(np.round(np.linspace(0, num_frames - 1, min(count, num_frames))).astype(int))
    if len(idx) > MAX_STILLS:
        raise ValueError(f"a contact sheet of {len(idx)} stills is too large (at most {MAX_STILLS}); "
                         f"take every {math.ceil(num_frames / MAX_STILLS)}th frame or more")
    return idx


def sheet_columns(count: int, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> int:
    """Columns of a contact sheet of ``count`` stills: about as wide as 16:9."""
    if count <= 1:
        return 1
    return max(1, min(count, math.ceil(math.sqrt(count * (16 / 9) * height / width))))


def contact_sheet(frames: np.ndarray, columns: int | None = None, border: int = SHEET_BORDER,
                  colour: tuple[int, int, int] = SHEET_BORDER_RGB) -> np.ndarray:
    """One image of ``frames`` (N, H, W, 3) in a grid, row by row, ``border`` pixels of
    ``colour`` around and between them; empty cells are ``colour`` too."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"a contact sheet needs frames (N, H, W, 3) with N >= 1, got {frames.shape}")
    n, h, w, _ = frames.shape
    columns = sheet_columns(n, w, h) if columns is None else int(columns)
    if columns < 1:
        raise ValueError(f"columns must be at least 1, got {columns}")
    columns = min(columns, n)
    rows = math.ceil(n / columns)
    sheet = np.empty((rows * h + (rows + 1) * border, columns * w + (columns + 1) * border, 3), dtype=np.uint8)
    sheet[:] = np.asarray(colour, dtype=np.uint8)
    for k, frame in enumerate(frames):
        r, c = divmod(k, columns)
        y, x = border + r * (h + border), border + c * (w + border)
        sheet[y:y + h, x:x + w] = frame
    return sheet


def _pil():
    try:
        from PIL import Image
    except ImportError as e:  # Pillow is a dependency; a broken install still gets one line
        raise OSError(f"writing images needs Pillow (pip install pillow): {e}") from None
    return Image


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write one (H, W, 3) uint8 image as PNG, atomically."""
    Image = _pil()
    path = Path(path)
    with atomic_open(path, "wb") as f:
        Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), "RGB").save(f, format="PNG", optimize=True)
    return path


def save_sheet(frames: np.ndarray, path: str | Path, count: int = SHEET_STILLS, every: int | None = None,
               columns: int | None = None) -> Path:
    """A contact sheet of ``count`` evenly spaced frames (or every ``every``-th) as PNG."""
    return save_png(contact_sheet(np.asarray(frames)[still_indices(len(frames), count, every)], columns), path)


def gif_durations_ms(num_frames: int, fps: float) -> list[int]:
    """Per-frame delays of a GIF at ``fps`` in the 10 ms steps a GIF stores, mixed so that the
    whole plays in real time (33 fps: 30, 30, 40, 30, ... ms); never under 20 ms."""
    ends = np.round(np.arange(num_frames + 1) * (100.0 / fps)).astype(int) * 10
    return [max(20, int(d)) for d in np.diff(ends)]


def save_gif(frames: np.ndarray, path: str | Path, fps: float) -> Path:
    """An animated GIF of ``frames`` (F, H, W, 3) that loops forever, atomically."""
    Image = _pil()
    frames = np.asarray(frames, dtype=np.uint8)
    if len(frames) == 0:
        raise ValueError("no frames to write")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    # One palette for the whole animation (from a strip of stills) keeps colours from flickering.
    pick = still_indices(len(frames), min(len(frames), 16))
    palette = Image.fromarray(np.concatenate(list(frames[pick]), axis=0), "RGB").quantize(
        colors=255, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f, "RGB").quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    path = Path(path)
    with atomic_open(path, "wb") as f:
        images[0].save(f, format="GIF", save_all=True, append_images=images[1:], loop=0,
                       duration=gif_durations_ms(len(images), fps), disposal=1, optimize=False)
    return path


def find_ffmpeg() -> str | None:
    """An ffmpeg executable: the one on PATH, else the ``imageio_ffmpeg`` package's, else None."""
    exe = shutil.which("ffmpeg")
    if exe:
        return exe
    try:
        import imageio_ffmpeg
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # not installed, or installed without its binary
        return None
    return exe if exe and os.path.isfile(exe) else None


def save_video(frames: np.ndarray, path: str | Path, fps: float, ffmpeg: str | None = None) -> Path:
    """An H.264 ``.mp4`` of ``frames`` (F, H, W, 3) at ``fps`` made by ``ffmpeg`` (found by
    ``find_ffmpeg`` when None), written atomically. Raises OSError when there is no ffmpeg or
    it fails."""
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    if len(frames) == 0:
        raise ValueError("no frames to write")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    ffmpeg = ffmpeg or find_ffmpeg()
    if ffmpeg is None:
        raise OSError("no ffmpeg found on PATH and the imageio_ffmpeg package is not installed")
    path = Path(path)
    _, h, w, _ = frames.shape
    with tempfile.TemporaryDirectory(prefix="primo-render-") as tmp:
        out = Path(tmp) / "video.mp4"
        cmd = [ffmpeg, "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-framerate", f"{fps:g}", "-i", "-",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",  # yuv420p needs even sizes
               "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(out)]
        try:
            run = subprocess.run(cmd, input=frames.tobytes(), capture_output=True, check=False)
        except OSError as e:
            raise OSError(f"{ffmpeg}: cannot run ({e.strerror or e})") from None
        if run.returncode != 0 or not out.is_file():
            why = run.stderr.decode(errors="replace").strip().splitlines()
            raise OSError(f"{path}: ffmpeg failed (exit {run.returncode}){': ' + why[-1] if why else ''}")
        atomic_write_bytes(path, out.read_bytes())
    return path


OUTPUT_SUFFIXES = (".mp4", ".gif", ".png")


def output_kind(path: str | Path) -> tuple[str, Path]:
    """What ``save`` writes for ``path`` and where: ("gif", path), ("video", path), or
    ("sheet", path) for a .png, and ("sheet", path with .png) for an .mp4 without ffmpeg."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return "gif", path
    if suffix == ".mp4":
        return ("video", path) if find_ffmpeg() is not None else ("sheet", path.with_suffix(".png"))
    if suffix == ".png":
        return "sheet", path
    raise ValueError(f"{path}: unknown output type {path.suffix or '(none)'!r}; expected {', '.join(OUTPUT_SUFFIXES)}")


def save(frames: np.ndarray, path: str | Path, fps: float, every: int | None = None) -> tuple[str, Path]:
    """Write ``frames`` by the extension of ``path``: ``.gif``, ``.mp4`` (a ``.png`` contact
    sheet beside it when there is no ffmpeg) or ``.png`` (contact sheet; ``every``: every
    K-th frame instead of 12 evenly spaced). Returns ``output_kind(path)``: what was written
    and where."""
    kind, where = output_kind(path)
    if kind == "gif":
        save_gif(frames, where, fps)
    elif kind == "video":
        save_video(frames, where, fps)
    else:
        save_sheet(frames, where, every=every)
    return kind, where
