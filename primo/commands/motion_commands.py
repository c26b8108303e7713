"""``primo inspect`` and ``primo convert``: motion files in, facts or other formats out."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

import motion
from motion.clip import UNIT_SCALES, Clip, guess_units, guess_up_axis
from motion.formats import format_of

_UNITS = ("auto",) + tuple(UNIT_SCALES)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="describe a motion file: joints, channels, frames, units, problems",
                       description="Describe a motion file (BVH, keyframe JSON/TXT or primo .npz): the joint tree "
                                   "with each joint's channels, frame count, frame rate, duration, skeleton height "
                                   "and the guessed units and up axis, and any problems found.")
    p.add_argument("file", type=Path, help="motion file (.bvh, .json or .txt keyframes, .npz)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--layout", default="humanoid",
                   help="keyframe layout for .json/.txt files (default: humanoid, DeepMimic's 15-joint humanoid)")
    p.set_defaults(run=run_inspect)

    p = sub.add_parser("convert", help="convert between BVH, keyframe JSON and primo .npz; export positions as CSV",
                       description="Convert a motion file. The output format follows OUT's extension: .bvh, "
                                   ".json/.txt (keyframes in --layout), .npz (primo's clip format) or .csv (world "
                                   "joint positions per frame). Without --units/--up, lengths and axes stay as "
                                   "in the input.")
    p.add_argument("input", type=Path, help="input motion file (.bvh, .json/.txt keyframes, .npz)")
    p.add_argument("output", type=Path, help="output file; its extension picks the format")
    p.add_argument("--fps", type=float, help="resample to this many frames per second (slerp for rotations, "
                                             "linear for translations; original frames kept exactly where times agree)")
    p.add_argument("--up", choices=("x", "y", "z"), help="make this axis the up axis of the output (e.g. z for MuJoCo)")
    p.add_argument("--from-up", choices=("x", "y", "z"),
                   help="the input's up axis, when the guess (from head and foot joints; y for BVH otherwise) is wrong")
    p.add_argument("--units", choices=_UNITS,
                   help="the input's length unit; the output is then in metres. 'auto' guesses it from the skeleton's "
                        "height (cmu = CMU's 1/0.45 inch)")
    p.add_argument("--mirror", action="store_true", help="mirror the motion left/right (sagittal plane from the hips)")
    p.add_argument("--layout", default="humanoid", help="keyframe layout for .json/.txt input or output (default: humanoid)")
    p.add_argument("--positions", action="store_true",
                   help="write world joint positions per frame (requires OUT.csv; also implied by a .csv OUT)")
    p.set_defaults(run=run_convert)


# --- inspect ------------------------------------------------------------------------------

def describe(clip: Clip, path: Path) -> dict:
    """What ``primo inspect`` reports, as plain data."""
    sk = clip.skeleton
    problems: list[str] = []
    up = clip.up or guess_up_axis(clip)
    height = clip.height(up)
    units, height_m = (clip.units, height * UNIT_SCALES[clip.units]) if clip.units in UNIT_SCALES else guess_units(clip, up)
    if clip.units is None and height > 0:
        ranked = sorted(UNIT_SCALES, key=lambda u: abs(np.log(height * UNIT_SCALES[u] / 1.7)))
        a, b = ranked[:2]
        da, db = (abs(np.log(height * UNIT_SCALES[u] / 1.7)) for u in (a, b))
        if db - da < 0.2:
            problems.append(f"units are uncertain: a height of {height:.4g} is {height * UNIT_SCALES[a]:.2f} m in {a} "
                            f"or {height * UNIT_SCALES[b]:.2f} m in {b}; pass --units")
    dupes = sorted({n for n in sk.joint_names if sk.joint_names.count(n) > 1})
    if dupes:
        problems.append(f"duplicate joint names: {', '.join(dupes)}")
    try:
        pairs = int((sk.mirror_map > np.arange(sk.num_joints)).sum())
        lateral = "xyz"[clip.lateral_axis()] if pairs else None
        if not pairs:
            problems.append("no left/right joint pairs found by name: mirror() needs an explicit axis")
    except ValueError as e:
        pairs, lateral = 0, None
        problems.append(f"cannot mirror by name: {e}")
    if clip.num_frames == 0:
        problems.append("the clip has no frames")
    if clip.fps != round(clip.fps):
        problems.append(f"frame time {clip.frame_time:g} s is not a whole number of frames per second")
    if clip.num_frames > 1:
        moving = np.abs(np.diff(clip.rotations, axis=0)).max(axis=(0, 2)) > 1e-9
        still = [n for n, m, c in zip(sk.joint_names, moving, sk.channels) if not m and any("rotation" in x for x in c)]
        if still:
            problems.append(f"{len(still)} joints have rotation channels that never change: {', '.join(still[:6])}"
                            + (" ..." if len(still) > 6 else ""))
    joints = [{"name": n, "parent": (sk.joint_names[p] if p >= 0 else None), "channels": list(c),
               "offset": [round(float(x), 6) for x in o]}
              for n, p, c, o in zip(sk.joint_names, sk.parents, sk.channels, sk.offsets)]
    return {
        "file": str(path), "format": format_of(path), "name": clip.name,
        "frames": clip.num_frames, "fps": clip.fps, "frame_time": clip.frame_time, "duration_s": clip.duration,
        "loop": clip.loop, "joints": sk.num_joints, "channels": sk.num_channels, "end_sites": len(sk.end_site_parents),
        "height": height, "up": up, "up_known": clip.up is not None,
        "units": units, "units_known": clip.units is not None, "height_m": height_m,
        "mirror_pairs": pairs, "lateral_axis": lateral, "joint_tree": joints, "problems": problems,
    }


def _tree_lines(info: dict) -> list[str]:
    depth: dict[str, int] = {}
    out = []
    for j in info["joint_tree"]:
        d = 0 if j["parent"] is None else depth[j["parent"]] + 1
        depth[j["name"]] = d
        chans = " ".join(c.replace("position", "pos").replace("rotation", "rot") for c in j["channels"]) or "-"
        out.append(f"  {'  ' * d}{j['name']}  [{chans}]")
    return out


def run_inspect(args) -> int:
    clip = motion.load(args.file, layout=args.layout)
    info = describe(clip, args.file)
    if args.json:
        print(json.dumps(info))
        return 0
    known = lambda flag: "" if flag else " (guessed)"  # noqa: E731
    print(f"{info['file']}  ({info['format']})")
    print(f"  frames {info['frames']} at {info['fps']:g} fps (frame time {info['frame_time']:g} s), "
          f"duration {info['duration_s']:.3f} s{', looping' if info['loop'] else ''}")
    print(f"  joints {info['joints']}, channels {info['channels']}, end sites {info['end_sites']}")
    print(f"  up axis {info['up']}{known(info['up_known'])}; height {info['height']:.4g} units = "
          f"{info['height_m']:.2f} m in {info['units']}{known(info['units_known'])}")
    print(f"  left/right pairs {info['mirror_pairs']}, lateral axis {info['lateral_axis']}")
    print("joint tree:")
    print("\n".join(_tree_lines(info)))
    print("problems:" if info["problems"] else "problems: none")
    for p in info["problems"]:
        print(f"  - {p}")
    return 0


# --- convert ------------------------------------------------------------------------------

def run_convert(args) -> int:
    out_kind = format_of(args.output, writing=True)
    if args.positions and out_kind != "csv":
        raise ValueError(f"{args.output}: --positions writes CSV; name the output *.csv")
    if args.fps is not None and not args.fps > 0:
        raise ValueError(f"--fps must be positive, got {args.fps:g}")
    size = args.input.stat().st_size if args.input.exists() else 0
    steps = ["read"] + (["mirror"] if args.mirror else []) + (["units"] if args.units else []) \
        + (["up axis"] if args.up else []) + (["resample"] if args.fps else []) + ["write"]
    show = size > 1_000_000 and sys.stderr.isatty()
    with tqdm(total=len(steps), desc=args.input.name, unit="step", disable=not show, leave=False) as bar:
        def step(name):
            bar.set_postfix_str(name)
            bar.update(1)

        clip = motion.load(args.input, layout=args.layout)
        step("read")
        if args.mirror:
            clip = clip.mirror()
            step("mirror")
        if args.units:
            clip = clip.to_metres(args.units)
            step("units")
        if args.up:
            clip = clip.to_up(args.up, from_up=args.from_up)
            step("up axis")
        if args.fps:
            clip = clip.resample(args.fps)
            step("resample")
        motion.save(clip, args.output, layout=args.layout)
        step("write")
    print(f"wrote {args.output} ({clip.num_frames} frames at {clip.fps:g} fps, {clip.num_joints} joints"
          f"{', metres' if clip.units == 'm' else ''}{f', {clip.up}-up' if clip.up else ''})")
    return 0
