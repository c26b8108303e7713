"""``primo retarget``: mocap or keyframe clips onto a character; humanoid motion to the biped."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


import motion
import retarget
from motion import characters
from motion.characters import CharacterMotion
from retarget import joint_maps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "retarget", help="map a BVH or keyframe clip onto a character (or a humanoid motion onto the biped)",
        description="Retarget a motion onto a MuJoCo character and print its quality (end-effector error, foot "
                    "penetration and skating, clipped joint limits, heading change). IN is a BVH, a keyframe "
                    ".json/.txt or a primo .npz clip; with --to, IN is a humanoid character motion (.npz) and OUT "
                    "the biped's, made by dropping the arms and head. OUT is .npz (qpos, qvel, fps) or keyframe "
                    ".json/.txt in the character's layout. Nothing is written on failure.")
    p.add_argument("input", type=Path, help="source motion: .bvh, .json/.txt keyframes, .npz clip or character motion")
    p.add_argument("output", type=Path, help="character motion to write: .npz, or .json/.txt keyframes")
    p.add_argument("--character", default="humanoid", choices=characters.NAMES,
                   help="target character (default humanoid); mocap retargets onto the humanoid and the biped")
    p.add_argument("--map", dest="joint_map",
                   help=f"joint map: a preset ({', '.join(sorted(joint_maps.PRESETS))}) or a TOML file with a "
                        "[roles] table; guessed from the joint names by default")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of the result (default 30, the control rate)")
    p.add_argument("--units", choices=("auto",) + tuple(motion.UNIT_SCALES),
                   help="the source's length unit when the guess from its height is wrong")
    p.add_argument("--up", choices=("x", "y", "z"), help="the source's up axis when the guess is wrong")
    p.add_argument("--layout", help="keyframe layout of a .json/.txt input (default: the --character's own, so a "
                                    "T-Rex clip reads with --character trex)")
    p.add_argument("--to", choices=("biped",), help="drop joints from a humanoid character motion (IN.npz) onto this")
    p.add_argument("--json", action="store_true", help="print the quality report as one JSON object")
    p.set_defaults(run=run_retarget)


def run_retarget(args) -> int:
    if args.output.suffix.lower() not in (".npz", ".json", ".txt"):
        raise ValueError(f"{args.output}: write a character motion as .npz or keyframe .json/.txt")
    if args.to:
        source = CharacterMotion.load(args.input)
        result, quality = retarget.drop_joints(source, to=args.to), None
        target = characters.load(args.to)
    else:
        target = characters.load(args.character)
        layout = args.layout or (target.layout.name if target.layout is not None else "humanoid")
        clip = motion.load(args.input, layout=layout)
        result, quality = retarget.retarget_with_quality(clip, target, args.joint_map, args.fps, args.units, args.up)
    result.save(args.output, target)
    report = {"output": str(args.output), "character": result.character, "frames": result.num_frames, "fps": result.fps,
              "exact": quality is None, "quality": quality.as_dict() if quality else None}
    if args.json:
        print(json.dumps(report))
        return 0
    how = "dropped joints" if args.to else ("exact keyframe conversion" if quality is None else "retargeted")
    print(f"wrote {args.output}: {result.num_frames} frames at {result.fps:g} fps on the {result.character} ({how})")
    for line in quality.lines() if quality else []:
        print(f"  {line}")
    return 0
