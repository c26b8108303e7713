"""Benchmark: BVH "load + forward kinematics", our `motion` library against the peer bvhio.

For every BVH file under ../shared/motions/ (next to the repository) this times, in one run:

- ours:  ``motion.load_bvh(path).global_positions()``, the (F, J, 3) world positions of every
  joint in every frame, in file units;
- bvhio: ``bvhio.readAsHierarchy(path)``, then for every frame ``root.loadPose(frame)`` and each
  joint's ``PositionWorld``, gathered into the same (F, J, 3) array.

Both start from the file on disk (warm in the page cache) and end with every world position
computed. Ours takes the best of --repeat runs, bvhio the best of --peer-repeat runs. Wall time
is the measure; CPU time is printed beside it, since on a machine shared with other work the
wall time also counts waiting for a core (the load average is printed too).

Before timing, bvhio's positions are checked against ours on the first frames of a small file;
the script stops with status 1 if they differ by more than 1e-4 of the skeleton's height. Every
file's full result is compared too (column max|d|/h).

Targets: ours >= 40 MB/s over all files (total bytes / total time), and bvhio time / our time
>= 50x over all files. MB means 10**6 bytes.

Run from the repository root:  .venv/bin/python bench/bvh_load.py [--repeat N] [--json]
"""
import argparse
import json
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import load_average, machine_info, positive_int  # noqa: E402  (bench/machine.py)

import bvhio  # noqa: E402
import numpy as np  # noqa: E402

import motion  # noqa: E402

MOTIONS_DIR = REPO_ROOT.parent / "shared" / "motions"
CHECK_FILE = "cmu/07_01.bvh"
CHECK_FRAMES = 20
AGREEMENT_TOLERANCE = 1e-4  # max |ours - bvhio| as a fraction of the skeleton's height
TARGET_MB_PER_S = 40.0
TARGET_RATIO = 50.0


def ours_positions(path: Path) -> np.ndarray:
    """Load + FK with our library: (F, J, 3) world joint positions."""
    return motion.load_bvh(path).global_positions()


def bvhio_positions(path: Path, max_frames: int | None = None) -> np.ndarray:
    """Load + FK with bvhio: (F, J, 3) world joint positions, joints in file order."""
    root = bvhio.readAsHierarchy(str(path))
    joints = [joint for joint, _index, _depth in root.layout()]
    frames = len(root.Keyframes)
    if max_frames is not None:
        frames = min(frames, max_frames)
    out = np.empty((frames, len(joints), 3))
    for frame in range(frames):
        root.loadPose(frame)
        for j, joint in enumerate(joints):
            out[frame, j] = joint.PositionWorld
    return out


def best_time(fn, path: Path, repeat: int) -> tuple[float, float, np.ndarray]:
    """Best wall time and best CPU time (this process's, all threads) in seconds of `repeat`
    calls of fn(path), and the last result. Both libraries run on one thread, so on an idle
    machine the two agree; on a shared one the CPU time leaves out the time spent waiting for
    a core."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn(path)
        best_cpu = min(best_cpu, time.process_time() - cpu)
        best_wall = min(best_wall, time.perf_counter() - wall)
    return best_wall, best_cpu, result


def relative_error(ours: np.ndarray, peer: np.ndarray, height: float) -> float:
    """Largest |ours - peer| over all frames, joints and axes, as a fraction of height."""
    if ours.shape != peer.shape:
        raise SystemExit(f"shape mismatch: ours {ours.shape}, bvhio {peer.shape}")
    return float(np.abs(ours - peer).max() / height)


def check_agreement(path: Path) -> dict:
    """Compare bvhio's world positions with ours on the first frames of `path`; stop with
    status 1 if they disagree."""
    clip = motion.load_bvh(path)
    peer = bvhio_positions(path, max_frames=CHECK_FRAMES)
    ours = clip.global_positions()[: len(peer)]
    height = clip.height()
    error = relative_error(ours, peer, height)
    result = {"file": path.relative_to(MOTIONS_DIR).as_posix(), "frames": len(peer),
              "height": height, "max_abs_diff": error * height, "max_rel_diff": error,
              "tolerance": AGREEMENT_TOLERANCE, "ok": error < AGREEMENT_TOLERANCE}
    if not result["ok"]:
        raise SystemExit(f"AGREEMENT CHECK FAILED: {json.dumps(result)}")
    return result


def measure_file(path: Path, repeat: int, peer_repeat: int) -> dict:
    """Time both libraries on one file and compare their full results."""
    ours_s, ours_cpu_s, ours = best_time(ours_positions, path, repeat)
    peer_s, peer_cpu_s, peer = best_time(bvhio_positions, path, peer_repeat)
    height = motion.load_bvh(path).height()
    size = path.stat().st_size
    return {"file": path.relative_to(MOTIONS_DIR).as_posix(), "bytes": size,
            "frames": ours.shape[0], "joints": ours.shape[1],
            "ours_ms": ours_s * 1e3, "ours_mb_s": size / 1e6 / ours_s,
            "bvhio_ms": peer_s * 1e3, "bvhio_mb_s": size / 1e6 / peer_s,
            "ratio": peer_s / ours_s, "ours_cpu_ms": ours_cpu_s * 1e3, "bvhio_cpu_ms": peer_cpu_s * 1e3,
            "max_rel_diff": relative_error(ours, peer, height)}


def summarize(rows: list[dict]) -> dict:
    """Totals over all files (total bytes / total time) and the target check."""
    total_bytes = sum(r["bytes"] for r in rows)
    ours_s = sum(r["ours_ms"] for r in rows) / 1e3
    peer_s = sum(r["bvhio_ms"] for r in rows) / 1e3
    totals = {"files": len(rows), "bytes": total_bytes, "frames": sum(r["frames"] for r in rows),
              "ours_ms": ours_s * 1e3, "ours_mb_s": total_bytes / 1e6 / ours_s,
              "bvhio_ms": peer_s * 1e3, "bvhio_mb_s": total_bytes / 1e6 / peer_s,
              "ratio": peer_s / ours_s, "max_rel_diff": max(r["max_rel_diff"] for r in rows)}
    ours_cpu_s = sum(r["ours_cpu_ms"] for r in rows) / 1e3
    peer_cpu_s = sum(r["bvhio_cpu_ms"] for r in rows) / 1e3
    totals.update({"ours_cpu_ms": ours_cpu_s * 1e3, "ours_cpu_mb_s": total_bytes / 1e6 / ours_cpu_s,
                   "bvhio_cpu_ms": peer_cpu_s * 1e3, "cpu_ratio": peer_cpu_s / ours_cpu_s})
    targets = {"ours_mb_s": {"target": TARGET_MB_PER_S, "value": totals["ours_mb_s"],
                             "ok": totals["ours_mb_s"] >= TARGET_MB_PER_S},
               "ratio": {"target": TARGET_RATIO, "value": totals["ratio"],
                         "ok": totals["ratio"] >= TARGET_RATIO}}
    return {"totals": totals, "targets": targets}


def print_report(machine: dict, check: dict, rows: list[dict], summary: dict, args) -> None:
    print(f"machine: {machine['cpu']}, {machine['cpu_count']} CPUs, "
          f"{machine['platform']}; load average (1 min) {machine['load_average_1min_at_start']} at the "
          f"start, {machine['load_average_1min']} at the end")
    print(f"python {machine['python']}, numpy {machine['numpy']}, bvhio {machine['bvhio']}")
    print(f"timing: ours best of {args.repeat}, bvhio best of {args.peer_repeat}; "
          f"all frames of every file; MB = 10^6 bytes")
    print(f"agreement check ({check['file']}, first {check['frames']} frames): "
          f"max |ours - bvhio| = {check['max_abs_diff']:.3g} file units = "
          f"{check['max_rel_diff']:.2e} x height {check['height']:.4g} "
          f"(tolerance {check['tolerance']:.0e}): {'OK' if check['ok'] else 'FAILED'}")
    print()
    header = (f"{'file':<30} {'size MB':>8} {'frames':>7} {'joints':>6} {'ours ms':>9} "
              f"{'ours MB/s':>10} {'bvhio ms':>10} {'bvhio MB/s':>11} {'ratio':>7} {'max|d|/h':>9}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['file']:<30} {r['bytes'] / 1e6:>8.3f} {r['frames']:>7} {r['joints']:>6} "
              f"{r['ours_ms']:>9.2f} {r['ours_mb_s']:>10.1f} {r['bvhio_ms']:>10.1f} "
              f"{r['bvhio_mb_s']:>11.2f} {r['ratio']:>6.1f}x {r['max_rel_diff']:>9.1e}")
    print("-" * len(header))
    t = summary["totals"]
    print(f"{'TOTAL (' + str(t['files']) + ' files)':<30} {t['bytes'] / 1e6:>8.3f} {t['frames']:>7} "
          f"{'':>6} {t['ours_ms']:>9.2f} {t['ours_mb_s']:>10.1f} {t['bvhio_ms']:>10.1f} "
          f"{t['bvhio_mb_s']:>11.2f} {t['ratio']:>6.1f}x {t['max_rel_diff']:>9.1e}")
    print(f"in CPU time (robust to other work on the machine): ours {t['ours_cpu_ms']:.2f} ms = "
          f"{t['ours_cpu_mb_s']:.1f} MB/s, bvhio {t['bvhio_cpu_ms']:.1f} ms, ratio {t['cpu_ratio']:.1f}x")
    print()
    speed, ratio = summary["targets"]["ours_mb_s"], summary["targets"]["ratio"]
    print(f"target ours >= {speed['target']:.0f} MB/s: {speed['value']:.1f} MB/s "
          f"{'PASS' if speed['ok'] else 'FAIL'}")
    print(f"target ratio >= {ratio['target']:.0f}x: {ratio['value']:.1f}x "
          f"{'PASS' if ratio['ok'] else 'FAIL'}")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=positive_int, default=5,
                        help="runs per file for our library; the best is reported (default 5)")
    parser.add_argument("--peer-repeat", type=positive_int, default=1,
                        help="runs per file for bvhio, which is slow; the best is reported (default 1)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (machine, agreement check, per-file rows, totals, "
                             "targets) instead of the table")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    if not MOTIONS_DIR.is_dir():
        print(f"no motion files: {MOTIONS_DIR} does not exist; nothing to benchmark", file=sys.stderr)
        sys.exit(0)
    files = sorted(MOTIONS_DIR.rglob("*.bvh"))
    if not files:
        print(f"no .bvh files under {MOTIONS_DIR}; nothing to benchmark", file=sys.stderr)
        sys.exit(0)
    check_path = MOTIONS_DIR / CHECK_FILE
    if not check_path.is_file():
        check_path = min(files, key=lambda p: p.stat().st_size)

    load_at_start = load_average()
    check = check_agreement(check_path)
    rows = [measure_file(path, args.repeat, args.peer_repeat) for path in files]
    summary = summarize(rows)
    machine = {**machine_info("bvhio"), "load_average_1min_at_start": load_at_start}
    if args.json:
        print(json.dumps({"machine": machine, "repeat": args.repeat, "peer_repeat": args.peer_repeat,
                          "agreement_check": check, "rows": rows, **summary}, indent=2))
    else:
        print_report(machine, check, rows, summary, args)


if __name__ == "__main__":
    main()
