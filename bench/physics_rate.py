"""Measurement: the lowest physics rate at which PD replay of the reference corpus tracks as well
as at 600 Hz, with MuJoCo's implicitfast integrator (the characters' integrator).

For each physics rate in --rates (default 240, 480, 600 Hz; each a whole multiple of the
30 Hz control rate) this builds ``ImitationEnv("humanoid", corpus, num_envs=N, seed=--seed,
config=ImitationConfig(physics_hz=rate, nthread=--threads))`` on the bundled humanoid corpus
(data_fixtures/humanoid/*.json; with --shared also the DeepMimic clips in
../shared/motions/deepmimic/*.txt), resets it (reference state initialisation: a random clip
and frame, in its reference state) and replays the reference open loop: at every control step
the PD targets are the reference's hinge angles at the frame the step ends on, the env's
current row + 1, through the action mapping, action = (q_ref - default) / (action_scale *
half range), clipped to [-1, 1] where needed (how often is reported). Then ``env.step`` runs
for --seconds of simulated time per environment; episodes end as the env ends them (a fall,
a body other than the feet on the ground, is ``terminated``; a clip's end or the time limit
is ``truncated``) and restart by reference state initialisation.

Reported per rate: episodes ended, falls (terminated episodes) per ended episode (with its
binomial standard error) and per minute of simulated time, MuJoCo failures, the mean reward
and mean reward terms over every env step, the pose error sqrt(-ln(r_pose) / k_pose) (the
root of the sum of squared joint rotation angles, rad) and end-effector error
sqrt(-ln(r_end) / k_end) (m), r_pose and pose error over each episode's first --early seconds
only (the PD tracking before open-loop replay, which has no balance feedback, diverges), the
fraction of action components clipped, and the cost: wall seconds per simulated second (all N
environments together) and relative to the highest rate.

Recommendation: the reference is the highest rate measured (600 Hz by default). A rate
qualifies when it has no MuJoCo failures, its falls per episode exceed the reference's by at
most FALL_TOLERANCE and its mean r_pose, over all steps and over the first --early seconds of
episodes, are each below the reference's by at most POSE_TOLERANCE;
the lowest qualifying rate is the recommended default. The default in the code
(imitation.envs.base.DEFAULT_PHYSICS_HZ) is printed next to it.

Run from the repository root:  .venv/bin/python bench/physics_rate.py [--shared] [--seconds S] [--json]
"""
import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from imitation.envs.imitation_env import DEFAULT_CONTROL_HZ, DEFAULT_PHYSICS_HZ, ImitationConfig, ImitationEnv  # noqa: E402

CORPUS_DIR = REPO_ROOT / "data_fixtures" / "humanoid"
SHARED_DIR = REPO_ROOT.parent / "shared" / "motions" / "deepmimic"
DEFAULT_RATES = (240.0, 480.0, 600.0)
#: A rate tracks "as well as" the reference rate when its falls per ended episode are at most
#: this much higher ...
FALL_TOLERANCE = 0.02
#: ... and its mean r_pose (DeepMimic's pose reward, in [0, 1]), over all steps and over the
#: first --early seconds of episodes, each at most this much lower.
POSE_TOLERANCE = 0.01
TINY = 1e-300  # floor for a reward term before its logarithm


class Timed:
    """A callable that forwards to ``fn`` and adds its wall time to ``seconds``."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t


def replay_actions(env: ImitationEnv, hinge_qpos: np.ndarray) -> np.ndarray:
    """Actions (N, nu) whose PD targets are the reference's hinge angles one frame ahead."""
    q_next = env.reference_qpos(ahead=1)[:, hinge_qpos]
    return env.actions_for(q_next)


def measure(rate: float, corpus: list[str], num_envs: int, seconds: float, seed: int, threads: int,
            early: float) -> dict:
    env = ImitationEnv("humanoid", corpus, num_envs=num_envs, seed=seed,
                       config=ImitationConfig(physics_hz=rate, nthread=threads))
    model = env.sim.model
    hinge_qpos = model.jnt_qposadr[model.actuator_trnid[:, 0]]
    k_pose, k_end = env.config.reward.k_pose, env.config.reward.k_end
    steps = int(round(seconds * env.sim.control_hz))
    early_steps = int(round(early * env.sim.control_hz))
    env.reset()
    timed = Timed(env.sim.step)
    env.sim.step = timed
    terms = {k: np.zeros(num_envs) for k in ("reward", "pose", "vel", "end", "com", "pose_err", "end_err")}
    early_pose = early_pose_err = 0.0
    early_count = 0
    falls = truncations = failures = clipped = clipped_steps = 0
    wall = 0.0
    try:
        for _ in range(steps):
            actions = replay_actions(env, hinge_qpos)
            over = np.abs(actions) > 1.0
            clipped += int(over.sum())
            clipped_steps += int(over.any(axis=1).sum())
            fresh = env.steps < early_steps  # this step is in its episode's first `early` seconds
            t = time.perf_counter()
            _s, _g, reward, terminated, truncated, info = env.step(np.clip(actions, -1.0, 1.0))
            wall += time.perf_counter() - t
            terms["reward"] += reward
            for k in ("pose", "vel", "end", "com"):
                terms[k] += info[k]
            terms["pose_err"] += np.sqrt(-np.log(np.maximum(info["pose"], TINY)) / k_pose)
            terms["end_err"] += np.sqrt(-np.log(np.maximum(info["end"], TINY)) / k_end)
            early_count += int(fresh.sum())
            early_pose += float(info["pose"][fresh].sum())
            early_pose_err += float(np.sqrt(-np.log(np.maximum(info["pose"][fresh], TINY)) / k_pose).sum())
            falls += int(terminated.sum())
            truncations += int(truncated.sum())
            failures += len(info["errors"])
    finally:
        del env.sim.step
    per_env = {k: v / steps for k, v in terms.items()}  # each env's mean over its steps
    episodes = falls + truncations
    p = falls / episodes if episodes else float("nan")
    env_steps = steps * num_envs
    sim_minutes = num_envs * seconds / 60.0
    return {
        "physics_hz": rate, "substeps": env.sim.substeps, "integrator": mujoco.mjtIntegrator(model.opt.integrator).name,
        "timestep": float(model.opt.timestep), "num_envs": num_envs, "seconds": seconds, "steps": steps,
        "episodes": episodes, "falls": falls, "truncations": truncations,
        "falls_per_episode": p, "falls_per_episode_se": math.sqrt(p * (1 - p) / episodes) if episodes else float("nan"),
        "falls_per_minute": falls / sim_minutes, "mujoco_failures": failures,
        "mean": {k: float(v.mean()) for k, v in per_env.items()},
        "early_seconds": early, "early_pose": early_pose / early_count if early_count else float("nan"),
        "early_pose_err": early_pose_err / early_count if early_count else float("nan"),
        "pose_se": float(per_env["pose"].std(ddof=1) / math.sqrt(num_envs)) if num_envs > 1 else float("nan"),
        "clipped_fraction": clipped / (env_steps * model.nu), "clipped_step_fraction": clipped_steps / env_steps,
        "wall_seconds": wall, "physics_seconds": timed.seconds,
        "wall_per_sim_second": wall / seconds, "physics_share": timed.seconds / wall,
    }


def recommend(rows: list[dict]) -> tuple[dict, dict | None, dict]:
    """The reference row (highest rate), the lowest qualifying row, and each rate's verdict."""
    ref = max(rows, key=lambda r: r["physics_hz"])
    verdict = {}
    for r in rows:
        fall_ok = r["falls_per_episode"] <= ref["falls_per_episode"] + FALL_TOLERANCE
        pose_ok = (r["mean"]["pose"] >= ref["mean"]["pose"] - POSE_TOLERANCE
                   and r["early_pose"] >= ref["early_pose"] - POSE_TOLERANCE)
        stable = r["mujoco_failures"] == 0
        verdict[r["physics_hz"]] = {"fall_ok": fall_ok, "pose_ok": pose_ok, "stable": stable,
                                    "ok": fall_ok and pose_ok and stable}
    ok = [r for r in sorted(rows, key=lambda r: r["physics_hz"]) if verdict[r["physics_hz"]]["ok"]]
    return ref, (ok[0] if ok else None), verdict






def print_report(machine: dict, rows: list[dict], corpus: list[str], args) -> None:
    print(f"machine: {machine['cpu']}, {machine['cpu_count']} CPUs, {machine['platform']}")
    print(f"python {machine['python']}, numpy {machine['numpy']}, mujoco {machine['mujoco']}")
    names = [Path(c).stem for c in corpus]
    print(f"humanoid, {len(corpus)} clips ({', '.join(names)}); integrator {rows[0]['integrator']}; "
          f"control {DEFAULT_CONTROL_HZ:g} Hz")
    print(f"open-loop PD replay of the reference (targets = reference hinge angles at the next frame); "
          f"N = {args.envs} envs x {args.seconds:g} s simulated each; seed {args.seed}; {args.threads} threads")
    print()
    header = (f"{'Hz':>5} {'sub':>4} {'episodes':>8} {'falls':>6} {'falls/ep':>14} {'falls/min':>9} "
              f"{'mj fail':>7} {'reward':>7} {'r_pose':>14} {'r_vel':>6} {'r_end':>6} {'r_com':>6} "
              f"{'pose err':>9} {'end err':>8} {'early r_pose':>12} {'early err':>9} {'clip %':>7} {'wall s/sim s':>12} {'phys %':>7} {'cost':>6}")
    print(header)
    print("-" * len(header))
    top = max(rows, key=lambda r: r["physics_hz"])
    for r in rows:
        m = r["mean"]
        print(f"{r['physics_hz']:>5g} {r['substeps']:>4} {r['episodes']:>8} {r['falls']:>6} "
              f"{r['falls_per_episode']:>7.3f} ±{r['falls_per_episode_se']:>5.3f} {r['falls_per_minute']:>9.2f} "
              f"{r['mujoco_failures']:>7} {m['reward']:>7.4f} {m['pose']:>7.4f} ±{r['pose_se']:>5.4f} "
              f"{m['vel']:>6.3f} {m['end']:>6.3f} {m['com']:>6.3f} {m['pose_err']:>9.4f} {m['end_err']:>8.4f} "
              f"{r['early_pose']:>12.4f} {r['early_pose_err']:>9.4f} "
              f"{100 * r['clipped_fraction']:>7.3f} {r['wall_per_sim_second']:>12.3f} "
              f"{100 * r['physics_share']:>7.1f} {r['wall_seconds'] / top['wall_seconds']:>5.2f}x")
    print("-" * len(header))
    print("falls/ep: falls / ended episodes (± binomial s.e.); falls/min: per minute of simulated time; "
          "r_*: mean over env steps (r_pose ± s.e. over envs);")
    print("pose err: mean sqrt(-ln r_pose / k_pose), rad; end err: mean sqrt(-ln r_end / k_end), m; "
          "clip %: action components clipped to [-1, 1];")
    print(f"early r_pose / early err: r_pose and pose err over the steps in each episode's first {args.early:g} s "
          "(PD tracking before the open-loop replay loses balance);")
    print(f"wall s/sim s: wall seconds of env.step per simulated second ({args.envs} envs together), "
          f"phys %: its share in env.sim.step; cost: wall time relative to {top['physics_hz']:g} Hz")
    print()
    ref, best, verdict = recommend(rows)
    print(f"tolerance vs {ref['physics_hz']:g} Hz: falls/episode at most +{FALL_TOLERANCE:g}, mean r_pose and early "
          f"r_pose each at most -{POSE_TOLERANCE:g}, no MuJoCo failures")
    for r in sorted(rows, key=lambda r: r["physics_hz"]):
        v = verdict[r["physics_hz"]]
        d_fall = r["falls_per_episode"] - ref["falls_per_episode"]
        d_pose = r["mean"]["pose"] - ref["mean"]["pose"]
        d_early = r["early_pose"] - ref["early_pose"]
        print(f"  {r['physics_hz']:>5g} Hz: falls/ep {d_fall:+.3f} {'ok' if v['fall_ok'] else 'too many'}, "
              f"r_pose {d_pose:+.4f}, early r_pose {d_early:+.4f} {'ok' if v['pose_ok'] else 'too low'}, "
              f"{'stable' if v['stable'] else 'MuJoCo failures'}: {'QUALIFIES' if v['ok'] else 'does not qualify'}")
    if best is None:
        print("recommended default physics rate: none of the rates qualifies")
    else:
        print(f"recommended default physics rate: {best['physics_hz']:g} Hz "
              f"(cost {best['wall_seconds'] / ref['wall_seconds']:.2f}x of {ref['physics_hz']:g} Hz)")
    print(f"current default (imitation.envs.base.DEFAULT_PHYSICS_HZ): {DEFAULT_PHYSICS_HZ:g} Hz")


def rate_arg(text: str) -> float:
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError("must be positive")
    substeps = value / DEFAULT_CONTROL_HZ
    if abs(substeps - round(substeps)) > 1e-9 or round(substeps) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole multiple of the control rate {DEFAULT_CONTROL_HZ:g} Hz")
    return value




def positive_float(text: str) -> float:
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError("must be positive")
    return value


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", type=rate_arg, nargs="+", default=list(DEFAULT_RATES),
                        help="physics rates in Hz, whole multiples of 30 (default 240 480 600); the highest is "
                             "the reference")
    parser.add_argument("--seconds", type=positive_float, default=30.0,
                        help="simulated seconds per environment at each rate (default 30)")
    parser.add_argument("--envs", type=positive_int, default=128, help="environments N (default 128)")
    parser.add_argument("--shared", action="store_true",
                        help="add the DeepMimic clips in ../shared/motions/deepmimic/*.txt to the corpus")
    parser.add_argument("--early", type=positive_float, default=0.5,
                        help="seconds at the start of each episode over which r_pose is also averaged on its own "
                             "(default 0.5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the environments' starts (default 0)")
    parser.add_argument("--threads", type=positive_int, default=2, help="MuJoCo batch threads (default 2)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (machine, corpus, rows, tolerances, recommendation)")
    return parser.parse_args()


def main() -> int:
    args = parse_args()
    corpus = [str(p) for p in sorted(CORPUS_DIR.glob("*.json"))]
    if not corpus:
        print(f"no humanoid clips under {CORPUS_DIR}; nothing to measure", file=sys.stderr)
        return 0
    if args.shared:
        shared = [str(p) for p in sorted(SHARED_DIR.glob("*.txt"))]
        if not shared:
            print(f"no shared data at {SHARED_DIR} (--shared): nothing to measure", file=sys.stderr)
            return 0
        corpus += shared
    rows = [measure(rate, corpus, args.envs, args.seconds, args.seed, args.threads, args.early)
            for rate in sorted(set(args.rates))]
    machine = machine_info("mujoco")
    if args.json:
        ref, best, verdict = recommend(rows)
        print(json.dumps({"machine": machine, "corpus": corpus, "envs": args.envs, "seconds": args.seconds,
                          "seed": args.seed, "rows": rows,
                          "tolerance": {"falls_per_episode": FALL_TOLERANCE, "r_pose": POSE_TOLERANCE},
                          "reference_hz": ref["physics_hz"],
                          "verdict": {f"{k:g}": v for k, v in verdict.items()},
                          "recommended_hz": best["physics_hz"] if best else None,
                          "current_default_hz": DEFAULT_PHYSICS_HZ}, indent=2))
    else:
        print_report(machine, rows, corpus, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
