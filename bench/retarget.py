"""Benchmark: frames per second of ``retarget.retarget`` onto the humanoid, shared CMU clips.

For every CMU BVH under ../shared/motions/cmu/ this times load-to-CharacterMotion at 30 fps
(the BVH is parsed once outside the timing: what is timed is unit and axis conversion,
resampling, forward kinematics of the source, the bone-direction solve, the MuJoCo kinematics
that set the ground height and measure quality, and the velocities). Frames are output frames.

Target: >= 2,000 frames/s on a 2-core machine. Peer: GMR (General Motion Retargeting, IK
based) reports 35 to 70 frames/s on desktop CPUs in its paper; it is not installable here,
so the ratio printed is to that published upper figure, 70 frames/s, not a measurement.

Run from the repository root:  .venv/bin/python bench/retarget.py [--repeat N] [--json]
"""
import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

import numpy as np  # noqa: E402

import motion  # noqa: E402
import retarget  # noqa: E402
from motion import characters  # noqa: E402

CMU_DIR = REPO_ROOT.parent / "shared" / "motions" / "cmu"
GMR_PUBLISHED_FPS = 70.0
TARGET_FPS = 2000.0


def best_time(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per clip; the best is kept (default 5)")
    parser.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args()
    if not CMU_DIR.exists():
        print(f"no shared data at {CMU_DIR}: nothing to measure", file=sys.stderr)
        return 0
    human = characters.load("humanoid")
    rows = []
    for path in sorted(CMU_DIR.glob("*.bvh")):
        clip = motion.load_bvh(path)
        out = retarget.retarget(clip, human, fps=args.fps)
        seconds = best_time(lambda: retarget.retarget(clip, human, fps=args.fps), args.repeat)
        rows.append({"file": path.name, "source_frames": clip.num_frames, "frames": out.num_frames,
                     "ms": seconds * 1000, "frames_per_s": out.num_frames / seconds})
    total_frames = sum(r["frames"] for r in rows)
    total_s = sum(r["ms"] for r in rows) / 1000
    overall = total_frames / total_s
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}"
    if args.json:
        print(json.dumps({"machine": machine, "rows": rows, "frames_per_s": overall,
                          "ratio_to_gmr_published": overall / GMR_PUBLISHED_FPS}))
        return 0
    print(f"machine: {machine}")
    print(f"retarget onto the humanoid at {args.fps:g} fps, best of {args.repeat}")
    print(f"{'file':<26}{'source frames':>14}{'out frames':>11}{'ms':>9}{'frames/s':>10}")
    for r in rows:
        print(f"{r['file']:<26}{r['source_frames']:>14}{r['frames']:>11}{r['ms']:>9.1f}{r['frames_per_s']:>10.0f}")
    print(f"{'TOTAL':<26}{'':>14}{total_frames:>11}{total_s * 1000:>9.1f}{overall:>10.0f}")
    print(f"ratio to GMR's published {GMR_PUBLISHED_FPS:g} frames/s (not measured here): {overall / GMR_PUBLISHED_FPS:.0f}x")
    print(f"target >= {TARGET_FPS:g} frames/s: {'PASS' if overall >= TARGET_FPS else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
