"""``primo retarget``: mocap or keyframe clips onto a character, one file or a whole folder;
humanoid motion to the biped."""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import motion
import retarget
from motion import characters
from motion.characters import Character, CharacterMotion
from primo.commands.train_commands import clip_files
from primo.files import atomic_write_text
from retarget import joint_maps
from retarget.quality import Quality, Thresholds

REPORT = "retarget_report.csv"  # not a clip suffix: `primo pretrain --clips OUTDIR` skips it


def register(sub: argparse._SubParsersAction) -> None:
    t = Thresholds()
    p = sub.add_parser(
        "retarget", help="map a BVH or keyframe clip, or a folder of them, onto a character (or a humanoid "
                         "motion onto the biped)",
        description="Retarget a motion onto a MuJoCo character and print its quality (end-effector error, foot "
                    "penetration and skating, clipped joint limits, heading change). IN is a BVH, a keyframe "
                    ".json/.txt or a primo .npz clip; with --to, IN is a humanoid character motion (.npz) and OUT "
                    "the biped's, made by dropping the arms and head. OUT is .npz (qpos, qvel, fps) or keyframe "
                    ".json/.txt in the character's layout. Nothing is written on failure. "
                    "When IN is a folder, OUT is a folder (made if missing): every clip file of IN (.bvh, .json, "
                    ".txt, .npz; not recursive) becomes OUT/<name>.npz, with a progress bar, one quality line "
                    "per clip, and OUT/" + REPORT + " listing every input with its status. A clip whose quality "
                    f"breaks a threshold (mean end-effector error > {t.end_effector_error_mean * 100:.0f} cm, "
                    f"foot penetration > {t.foot_penetration * 1000:.0f} mm, foot skating > {t.foot_skating} m/s, "
                    f"heading off the source's by > {math.degrees(t.heading_error):.0f} deg, a joint range clipping the source by > "
                    f"{t.limit_excess} rad) is not written (unless --keep-unclean) and is listed with the reason; "
                    "a file that cannot be read or mapped is listed with its error and the exit status is 1.")
    p.add_argument("input", type=Path, help="source motion: .bvh, .json/.txt keyframes, .npz clip or character "
                                            "motion; or a folder of them")
    p.add_argument("output", type=Path, help="character motion to write: .npz, or .json/.txt keyframes; a folder "
                                             "when IN is one")
    p.add_argument("--character", default="humanoid", choices=characters.NAMES,
                   help="target character (default humanoid); mocap retargets onto the humanoid and the biped")
    p.add_argument("--map", dest="joint_map",
                   help=f"joint map: a preset ({', '.join(sorted(joint_maps.PRESETS))}) or a TOML file with a "
                        "[roles] table; guessed from each file's joint names by default")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of the result (default 30, the control rate)")
    p.add_argument("--units", choices=("auto",) + tuple(motion.UNIT_SCALES),
                   help="the source's length unit when the guess from its height is wrong")
    p.add_argument("--up", choices=("x", "y", "z"), help="the source's up axis when the guess is wrong")
    p.add_argument("--layout", help="keyframe layout of a .json/.txt input (default: the --character's own, so a "
                                    "T-Rex clip reads with --character trex)")
    p.add_argument("--to", choices=("biped",), help="drop joints from a humanoid character motion (IN.npz) onto this")
    p.add_argument("--keep-unclean", action="store_true",
                   help="folder mode: write the clips that break a quality threshold too (still listed)")
    p.add_argument("--no-progress", action="store_true", help="folder mode: no progress bar")
    p.add_argument("--json", action="store_true", help="print the quality report (folder mode: every clip's) as one "
                                                       "JSON object")
    p.set_defaults(run=run_retarget)


def run_retarget(args) -> int:
    if not args.input.exists():
        raise ValueError(f"{args.input}: no such file or folder")
    if args.input.is_dir():
        return run_folder(args)
    if args.output.suffix.lower() not in (".npz", ".json", ".txt"):
        raise ValueError(f"{args.output}: write a character motion as .npz or keyframe .json/.txt")
    if args.to:
        source = CharacterMotion.load(args.input)
        result, quality = retarget.drop_joints(source, to=args.to), None
        target = characters.load(args.to)
    else:
        target = characters.load(args.character)
        result, quality = _retarget_file(args.input, target, args)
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


def _retarget_file(path: Path, target: Character, args) -> tuple[CharacterMotion, Quality | None]:
    return retarget.motion_from_file_with_quality(path, target, args.fps, args.joint_map, args.units, args.up,
                                                  args.layout)


# --- a folder -------------------------------------------------------------------------------

@dataclass
class ClipResult:
    """One input of a folder run. status: "written", "unclean" (breaks a threshold; written only
    with --keep-unclean) or "failed" (could not be read or mapped: ``reason`` is the error)."""

    input: Path
    output: Path
    status: str
    reason: str = ""
    frames: int = 0
    seconds: float = 0.0
    quality: Quality | None = None
    written: bool = False

    def as_dict(self) -> dict:
        return {"input": str(self.input), "output": str(self.output) if self.written else None,
                "status": self.status, "reason": self.reason, "frames": self.frames, "seconds": self.seconds,
                "quality": self.quality.as_dict() if self.quality else None}

    def line(self) -> str:
        if self.status == "failed":
            return f"FAILED   {self.input.name}: {self.reason}"
        tag = "ok      " if self.status == "written" else ("UNCLEAN " if self.written else "SKIPPED ")
        head = f"{tag} {self.input.name}: {self.frames} frames, {self.seconds:.1f} s"
        q = self.quality
        if q is None:
            return head + " (exact keyframe conversion)" + (f"; {self.reason}" if self.reason else "")
        clipped = max(q.limit_clipped.values(), default=0.0)
        head += (f", map {q.joint_map}: end effectors {q.end_effector_error_mean * 100:.1f} cm, penetration "
                 f"{q.foot_penetration * 1000:.0f} mm, skating {q.foot_skating:.2f} m/s, heading "
                 f"{math.degrees(q.heading_change):+.0f} deg (source {math.degrees(q.source_heading_change):+.0f}), "
                 f"limits clipped {clipped:.2f} rad")
        return head + "".join(f"; {n}" for n in q.notes) + (f"; {self.reason}" if self.reason else "")


def run_folder(args) -> int:
    if args.to:
        raise ValueError("--to takes one humanoid motion file, not a folder: retarget the folder with "
                         "--character biped instead")
    out = args.output
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: IN is a folder, so OUT must be a folder (this is a file)")
    if out.suffix.lower() in (".npz", ".json", ".txt", ".bvh") and not out.exists():
        raise ValueError(f"{out}: IN is a folder, so OUT must be a folder, not a {out.suffix} file")
    if out.exists() and out.resolve() == args.input.resolve():
        raise ValueError(f"{out}: write the retargeted clips to another folder than their sources")
    if not (args.fps > 0):
        raise ValueError(f"--fps must be positive, got {args.fps:g}")
    inputs = clip_files([args.input])
    stems: dict[str, Path] = {}
    for path in inputs:
        if path.stem in stems:
            raise ValueError(f"{path}: {stems[path.stem].name} has the same name: both would write "
                             f"{out / (path.stem + '.npz')}")
        stems[path.stem] = path
    if args.joint_map and args.joint_map not in joint_maps.PRESETS and not Path(args.joint_map).is_file():
        raise ValueError(f"--map {args.joint_map}: neither a preset ({', '.join(sorted(joint_maps.PRESETS))}) "
                         "nor an existing .toml file")
    out.mkdir(parents=True, exist_ok=True)
    target = characters.load(args.character)

    from tqdm import tqdm

    results: list[ClipResult] = []
    show = not (args.no_progress or args.json) and sys.stderr.isatty()
    with tqdm(inputs, desc=f"retarget onto the {target.name}", unit="clip", disable=not show) as bar:
        for path in bar:
            r = _folder_clip(path, out / f"{path.stem}.npz", target, args)
            results.append(r)
            if not args.json:
                bar.write(r.line(), file=sys.stdout)
    _write_report(out / REPORT, results)
    failed = [r for r in results if r.status == "failed"]
    unclean = [r for r in results if r.status == "unclean"]
    written = [r for r in results if r.written]
    if args.json:
        print(json.dumps({"output": str(out), "character": target.name, "written": len(written),
                          "unclean": len(unclean), "failed": len(failed),
                          "clips": [r.as_dict() for r in results]}))
    else:
        print(f"wrote {len(written)} of {len(results)} clips ({sum(r.seconds for r in written):.1f} s) onto the "
              f"{target.name} to {out}/; {len(unclean)} unclean"
              + (" (written: --keep-unclean)" if args.keep_unclean and unclean else " (not written)" if unclean else "")
              + f", {len(failed)} failed; every input listed in {out / REPORT}")
        for r in unclean + failed:
            print(f"  {r.status}: {r.input.name}: {r.reason}")
    return 1 if failed else 0


def _folder_clip(path: Path, dest: Path, target: Character, args) -> ClipResult:
    try:
        result, quality = _retarget_file(path, target, args)
    except Exception as e:  # one bad file is listed, and the others still retarget
        if isinstance(e, (ValueError, KeyError, OSError, FloatingPointError)):  # what the CLI calls bad input
            msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        else:  # not expected: say what it was, for a bug report
            msg = f"{path}: {type(e).__name__}: {e}"
        _remove_stale(dest)
        return ClipResult(path, dest, "failed", msg.replace("\n", " "))
    problems = quality.problems() if quality is not None else []
    r = ClipResult(path, dest, "unclean" if problems else "written", "; ".join(problems),
                   result.num_frames, result.duration, quality)
    if not problems or args.keep_unclean:
        result.save(dest, target)
        r.written = True
    else:
        _remove_stale(dest)
    return r


def _remove_stale(dest: Path) -> None:
    """A clip this run does not write must not stay in OUT from an earlier run: OUT then holds
    exactly the clips the report calls written."""
    if dest.is_file():
        dest.unlink()


def _write_report(path: Path, results: list[ClipResult]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["input", "status", "written", "joint_map", "frames", "seconds", "end_effector_error_mean_m",
                "end_effector_error_max_m", "foot_penetration_m", "foot_skating_m_s", "heading_change_deg",
                "source_heading_change_deg", "max_limit_clipped_rad", "toes", "reason"])
    for r in results:
        q = r.quality
        metrics = ["", "", "", "", "", "", ""] if q is None else [
            f"{q.end_effector_error_mean:.4f}", f"{q.end_effector_error_max:.4f}", f"{q.foot_penetration:.4f}",
            f"{q.foot_skating:.4f}", f"{math.degrees(q.heading_change):.2f}",
            f"{math.degrees(q.source_heading_change):.2f}",
            f"{max(q.limit_clipped.values(), default=0.0):.4f}"]
        w.writerow([r.input.name, r.status, int(r.written), q.joint_map if q else "", r.frames, f"{r.seconds:.3f}",
                    *metrics, " | ".join(q.notes) if q else "", r.reason])
    atomic_write_text(path, buf.getvalue())
