"""``primo render``: a character motion (or any clip, retargeted first) as a video, GIF or stills."""
from __future__ import annotations

import argparse
import math
from pathlib import Path


import motion
from motion import characters, render
from motion.characters import Character, CharacterMotion
from motion.characters.character_motion import is_character_motion

RETARGET_FPS = 30.0  # a clip is retargeted at --fps, or at this (the control rate) without it


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render", help="render a motion on a character offscreen: .mp4 video, animated .gif or .png contact sheet",
        description="Render a character motion offscreen with MuJoCo, on the character's checkered floor, seen by a "
                    "camera that follows the root from the side and a little in front (smoothed, no jitter). "
                    "MOTION is a character motion .npz (from `primo retarget`) or any clip primo reads (.bvh, "
                    "keyframe .json/.txt, clip .npz), which is retargeted onto --character first. The output type "
                    "is the extension of --out: .mp4 needs an ffmpeg on PATH or the imageio_ffmpeg package, and "
                    "without one a .png contact sheet is written beside it instead; .gif loops forever; .png is a "
                    f"contact sheet of {render.SHEET_STILLS} evenly spaced stills (or every --every'th frame). "
                    "Headless machines render with EGL (MUJOCO_GL=egl, the default without a display) or OSMesa "
                    "(MUJOCO_GL=osmesa).")
    p.add_argument("motion", type=Path, metavar="MOTION",
                   help="character motion .npz, or a .bvh, keyframe .json/.txt or clip .npz to retarget first")
    p.add_argument("--out", type=Path, required=True,
                   help="file to write: .mp4 (video), .gif (animated) or .png (contact sheet)")
    p.add_argument("--character", metavar="NAME",
                   help=f"character to show ({', '.join(characters.NAMES)}); default: a character motion's own, "
                        "else humanoid. A character motion for another character is an error")
    p.add_argument("--fps", type=float,
                   help="frame rate of the result (default: the motion's); a lower rate shows every "
                        "round(motion fps / FPS)-th frame, a clip is retargeted at this rate "
                        f"(default {RETARGET_FPS:g}); GIFs play at most {render.GIF_MAX_FPS:g} fps")
    p.add_argument("--width", type=int, default=render.DEFAULT_WIDTH,
                   help=f"image width in pixels (default {render.DEFAULT_WIDTH})")
    p.add_argument("--height", type=int, default=render.DEFAULT_HEIGHT,
                   help=f"image height in pixels (default {render.DEFAULT_HEIGHT})")
    p.add_argument("--every", type=int, metavar="K",
                   help=f"contact sheet only (.png, or the .mp4 fallback): every K-th frame instead of "
                        f"{render.SHEET_STILLS} evenly spaced stills")
    p.add_argument("--camera", choices=render.CAMERAS, default="follow",
                   help="follow: track the root horizontally at a fixed distance (default); fixed: one still "
                        "camera that keeps the whole motion in view")
    p.set_defaults(run=run_render)


def load_motion(path: Path, character: str | None, fps: float | None) -> tuple[Character, CharacterMotion]:
    """The character and its motion from ``path``: a character motion as it is (checked against
    ``character`` when given), or a clip retargeted onto ``character`` (default humanoid)."""
    import retarget

    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    name = character or (CharacterMotion.load(path).character if is_character_motion(path) else "humanoid")
    motion.formats.format_of(path)  # an unknown extension fails before the character is compiled
    target = characters.load(name)
    return target, retarget.motion_from_file(path, target, fps=fps or RETARGET_FPS)


def run_render(args) -> int:
    out: Path = args.out
    kind, where = render.output_kind(out)
    for name in ("width", "height"):
        v = getattr(args, name)
        if not 1 <= v <= render.MAX_SIZE:
            raise ValueError(f"--{name} must be from 1 to {render.MAX_SIZE} pixels, got {v}")
    if args.fps is not None and not (math.isfinite(args.fps) and args.fps > 0):
        raise ValueError(f"--fps must be positive, got {args.fps:g}")
    if args.every is not None and args.every < 1:
        raise ValueError(f"--every must be at least 1, got {args.every}")
    if args.every is not None and kind == "gif":
        raise ValueError("--every picks the stills of a .png contact sheet; for fewer frames in a .gif use --fps")
    if not where.parent.is_dir():
        raise FileNotFoundError(f"{where.parent}: no such folder for --out")

    character, result = load_motion(args.motion, args.character, args.fps)
    step = render.subsample_step(result.fps, args.fps)
    if kind == "gif" and result.fps / step > render.GIF_MAX_FPS:
        step = math.ceil(result.fps / render.GIF_MAX_FPS)
    qpos = result.qpos[::step]
    fps = result.fps / step
    render.check_rendering()

    size = f"{args.width}x{args.height}"
    what = f"the {character.name}, {args.camera} camera"
    if kind == "sheet":
        picked = render.still_indices(len(qpos), every=args.every)
        frames = render.render_frames(character, qpos, args.width, args.height, args.camera, fps, progress=True,
                                      indices=picked)
        columns = render.sheet_columns(len(frames), args.width, args.height)
        render.save_png(render.contact_sheet(frames, columns), where)
        rows = math.ceil(len(frames) / columns)
        report = (f"{where}: contact sheet of {len(frames)} of {len(qpos)} frames at {fps:g} fps "
                  f"({columns}x{rows} stills of {size}), {what}")
        if where != out:
            print(f"no ffmpeg found (on PATH or from the imageio_ffmpeg package) to write {out}; "
                  f"wrote {report}")
            return 0
    else:
        frames = render.render_frames(character, qpos, args.width, args.height, args.camera, fps, progress=True)
        if kind == "gif":
            render.save_gif(frames, where, fps)
        else:
            render.save_video(frames, where, fps)
        report = f"{where}: {len(frames)} frames at {fps:g} fps, {size}, {what}"
    print(f"wrote {report}")
    return 0
