"""Benchmark: imitation environment steps per second against the raw physics of the same model.

For each N in --sizes (default 64, 128, 256, 512) this builds, on the humanoid with the
bundled keyframe corpus (data_fixtures/humanoid/*.json), ``ImitationEnv(num_envs=N, seed=0,
config=ImitationConfig(nthread=--threads))`` at its default physics and control rates, resets
it, warms it up with --warmup random steps, and then times, in the same run:

- env: K calls of ``env.step(actions)`` with uniform random actions in [-1, 1] (generated
  before the timing); env steps/s = N K / seconds. Everything is included: PD targets, the
  physics, the reference advance, the reward, contact termination, resets and observations.
  The time spent inside ``env.sim.step`` (the ``Batch.step`` call and the ctrl copy) is
  measured by wrapping it, which splits each env step into physics and the Python/numpy rest.
- raw: a separate ``mujoco.batch.Batch(env.sim.model, nsim=N, nthread=--threads)`` started
  from the same states (the env's qpos/qvel at the start of the timed env run), K calls of
  ``batch.step(nstep=env.sim.substeps, stage=mjSTAGE_VEL)`` (the stage the env asks for) with
  ``ctrl`` set to the same PD targets, ``env.targets(actions)``. This is the physics limit:
  no resets, no observations, no reward.

The raw batch is not reset: its simulations that fall stay on the ground (more contacts),
while the env resets them to reference states. The column "phys/env" (physics time inside the
env / env time) is the same ratio on exactly the env's states, so both are printed.

Each measurement is the best of --repeat runs, env and raw runs alternating. K is --steps if
given, otherwise ceil(--env-steps / N) (at least 10), about 1 s per run on 2 cores: this
machine's speed drifts by up to 2x over seconds (the same raw Batch.step call measured 44 to
90 ms in consecutive runs), so many short alternating runs are kept rather than a few long ones.
A per-part split of the env's step (one more, separately timed env run per N, each part wrapped
with time.perf_counter) shows where the non-physics time goes.

With --task T (default imitation) the same for any task of the registry on its first
character (carry, dribble, heading: the humanoid, standing starts; direction, holdout: the Ant),
``tasks.make(T, ..., config=<the task's default with nthread=--threads>)``; the raw batch then
also starts from the env's scene state (mocap poses, active equalities: carry's tables), and
the per-part split, which names ImitationEnv's parts, is left out.

Target: env steps/s >= 0.8 x raw physics steps/s at every N.

Run from the repository root:  .venv/bin/python bench/env_throughput.py [--task T] [--sizes 64 512] [--json]
"""
import argparse
import dataclasses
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
from mujoco import batch  # noqa: E402

import imitation.envs.imitation_env as imitation_env  # noqa: E402
from imitation.envs import tasks  # noqa: E402
from imitation.envs.imitation_env import ImitationConfig, ImitationEnv  # noqa: E402

CORPUS_DIR = REPO_ROOT / "data_fixtures" / "humanoid"
TARGET_RATIO = 0.8
DEFAULT_SIZES = (64, 128, 256, 512)
MIN_STEPS = 10


class Timed:
    """A callable that forwards to ``fn`` and adds its wall time to ``seconds``."""

    def __init__(self, fn):
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t
            self.calls += 1


def build_env(task: str, n: int, threads: int, corpus: list[Path]):
    if task == "imitation":
        return ImitationEnv("humanoid", [str(p) for p in corpus], num_envs=n, seed=0,
                            config=ImitationConfig(nthread=threads))
    entry = tasks.get(task)
    config = dataclasses.replace(entry.default_config(), nthread=threads)
    return tasks.make(task, entry.characters[0], n, 0, config=config)


def scene_state(env) -> dict[str, np.ndarray]:
    """The scene's state beyond qpos and qvel (mocap poses, active equalities), as snapshotted."""
    snapshot = env.sim.snapshot()
    return {k: snapshot[k] for k in ("mocap_pos", "mocap_quat", "eq_active") if k in snapshot}


def time_env(env: ImitationEnv, actions: np.ndarray) -> dict:
    """Time env.step over ``actions`` (K, N, nu); physics inside measured by wrapping sim.step."""
    timed = Timed(env.sim.step)
    env.sim.step = timed
    dones = terminated = 0
    try:
        start = time.perf_counter()
        for a in actions:
            _s, _g, _r, term, trunc, _info = env.step(a)
            terminated += int(term.sum())
            dones += int((term | trunc).sum())
        seconds = time.perf_counter() - start
    finally:
        del env.sim.step  # back to the class's method
    return {"seconds": seconds, "physics_seconds": timed.seconds, "terminated": terminated, "done": dones}


def time_raw(raw: batch.Batch, qpos: np.ndarray, qvel: np.ndarray, targets: np.ndarray, substeps: int,
             scene: dict[str, np.ndarray]) -> dict:
    """Time K raw Batch.step calls from state (qpos, qvel) and ``scene`` with ctrl = targets[k]."""
    raw.reset(None, stage=mujoco.mjtStage.mjSTAGE_NONE)
    for k, v in scene.items():
        raw.bind(k)[:] = v
    raw.bind("qpos")[:] = qpos
    raw.bind("qvel")[:] = qvel
    raw.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
    ctrl = raw.bind("ctrl")
    errors = 0
    start = time.perf_counter()
    for c in targets:
        ctrl[:] = c
        try:
            raw.step(nstep=substeps, stage=mujoco.mjtStage.mjSTAGE_VEL)
        except batch.SimulationError as e:
            errors += len(e.ids)
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "errors": errors}


#: The parts of ImitationEnv.step, wrapped for the split; nested parts (set_state inside
#: _reset_envs, reward inside _finish) are reported on their own and inside their parent.
PARTS = {
    "sim.step (physics)": ("sim", "step"),
    "targets": ("env", "targets"),
    "_advance_reference": ("env", "_advance_reference"),
    "imitation_reward": ("module", "imitation_reward"),
    "ground_contact": ("sim", "ground_contact"),
    "_bodies (body velocities)": ("env", "_bodies"),
    "_features (reference alignment, features)": ("env", "_features"),
    "_reset_envs (resets)": ("env", "_reset_envs"),
    "  sim.set_state (in resets)": ("sim", "set_state"),
}


def time_parts(env: ImitationEnv, actions: np.ndarray) -> dict:
    """Time env.step over ``actions`` with each part of it wrapped; seconds per part."""
    wrapped = {}
    owners = {"env": env, "sim": env.sim}
    for name, (owner, attr) in PARTS.items():
        if owner == "module":
            wrapped[name] = Timed(getattr(imitation_env, attr))
            setattr(imitation_env, attr, wrapped[name])
        else:
            wrapped[name] = Timed(getattr(owners[owner], attr))
            setattr(owners[owner], attr, wrapped[name])
    try:
        start = time.perf_counter()
        for a in actions:
            env.step(a)
        total = time.perf_counter() - start
    finally:
        for name, (owner, attr) in PARTS.items():
            if owner == "module":
                setattr(imitation_env, attr, wrapped[name].fn)
            else:
                delattr(owners[owner], attr)
    parts = {name: t.seconds for name, t in wrapped.items()}
    top = [n for n in PARTS if not n.startswith(" ") and n != "imitation_reward"]
    # imitation_reward is called from _finish directly, not from a wrapped method: a top part.
    top.append("imitation_reward")
    parts["rest of step (asarray, finite checks, masks, info)"] = total - sum(parts[n] for n in top)
    return {"seconds": total, "parts": parts, "calls": {n: t.calls for n, t in wrapped.items()}}


def measure(task: str, n: int, steps: int, warmup: int, repeat: int, threads: int, corpus: list[Path],
            rng: np.random.Generator) -> dict:
    env = build_env(task, n, threads, corpus)
    env.reset()
    warm = rng.uniform(-1.0, 1.0, size=(warmup, n, env.action_size))
    for a in warm:
        env.step(a)
    actions = rng.uniform(-1.0, 1.0, size=(steps, n, env.action_size))
    targets = env.targets(actions)
    raw = batch.Batch(env.sim.model, nsim=n, nthread=threads)
    # Warm the raw batch (thread pool, caches) from the env's current state.
    time_raw(raw, env.sim.qpos.copy(), env.sim.qvel.copy(), targets[:min(steps, 5)], env.sim.substeps,
             scene_state(env))
    best_env = best_raw = None
    for _ in range(repeat):
        qpos, qvel, scene = env.sim.qpos.copy(), env.sim.qvel.copy(), scene_state(env)
        e = time_env(env, actions)
        r = time_raw(raw, qpos, qvel, targets, env.sim.substeps, scene)
        if best_env is None or e["seconds"] < best_env["seconds"]:
            best_env = e
        if best_raw is None or r["seconds"] < best_raw["seconds"]:
            best_raw = r
    split = time_parts(env, actions) if task == "imitation" else None  # the parts are ImitationEnv's
    k_total = n * steps
    env_rate = k_total / best_env["seconds"]
    raw_rate = k_total / best_raw["seconds"]
    per_step_us = 1e6 / steps
    return {
        "num_envs": n, "steps": steps, "warmup": warmup, "repeat": repeat, "substeps": env.sim.substeps,
        "physics_hz": env.sim.physics_hz, "control_hz": env.sim.control_hz,
        "env_steps_per_s": env_rate, "raw_steps_per_s": raw_rate, "ratio": env_rate / raw_rate,
        "env_ms_per_step": best_env["seconds"] * per_step_us / 1e3,
        "env_physics_ms_per_step": best_env["physics_seconds"] * per_step_us / 1e3,
        "env_rest_ms_per_step": (best_env["seconds"] - best_env["physics_seconds"]) * per_step_us / 1e3,
        "raw_ms_per_step": best_raw["seconds"] * per_step_us / 1e3,
        "physics_fraction": best_env["physics_seconds"] / best_env["seconds"],
        "episodes_ended": best_env["done"], "terminated": best_env["terminated"],
        "raw_errors": best_raw["errors"],
        "ok": env_rate / raw_rate >= TARGET_RATIO,
    } | ({} if split is None else {
        "split_ms_per_step": {k: v * per_step_us / 1e3 for k, v in split["parts"].items()},
        "split_total_ms_per_step": split["seconds"] * per_step_us / 1e3,
        "split_calls_per_step": {k: v / steps for k, v in split["calls"].items()},
    })






def print_report(machine: dict, rows: list[dict], args, corpus: list[Path]) -> None:
    print(f"machine: {machine['cpu']}, {machine['cpu_count']} CPUs, {machine['platform']}")
    print(f"python {machine['python']}, numpy {machine['numpy']}, mujoco {machine['mujoco']}")
    r0 = rows[0]
    what = (f"humanoid, {len(corpus)} bundled clips" if args.task == "imitation"
            else f"{args.task}, {tasks.get(args.task).characters[0]}")
    print(f"{what}; physics {r0['physics_hz']:g} Hz, control {r0['control_hz']:g} Hz "
          f"({r0['substeps']} substeps); {args.threads} threads; uniform random actions in [-1, 1]; "
          f"best of {args.repeat}, after {args.warmup} warm-up steps")
    print()
    header = (f"{'N':>5} {'K':>5} {'env steps/s':>12} {'raw steps/s':>12} {'ratio':>6} {'target':>7} "
              f"{'env ms/step':>12} {'physics':>8} {'rest':>7} {'raw ms':>7} {'phys/env':>9} {'ended':>6}")
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['num_envs']:>5} {r['steps']:>5} {r['env_steps_per_s']:>12.0f} {r['raw_steps_per_s']:>12.0f} "
              f"{r['ratio']:>6.3f} {'PASS' if r['ok'] else 'FAIL':>7} {r['env_ms_per_step']:>12.2f} "
              f"{r['env_physics_ms_per_step']:>8.2f} {r['env_rest_ms_per_step']:>7.2f} {r['raw_ms_per_step']:>7.2f} "
              f"{r['physics_fraction']:>9.3f} {r['episodes_ended']:>6}")
    print("-" * len(header))
    print("env ms/step = physics (inside env.sim.step) + rest (Python/numpy); raw ms = one raw Batch.step call; "
          "phys/env = physics share of the env step; ended = episodes ended in the timed run")
    print()
    if "split_ms_per_step" in r0:
        print_split(rows)
    ok = all(r["ok"] for r in rows)
    worst = min(rows, key=lambda r: r["ratio"])
    print(f"target env/raw >= {TARGET_RATIO:g} at every N: {'PASS' if ok else 'FAIL'} "
          f"(lowest {worst['ratio']:.3f} at N={worst['num_envs']})")


def print_split(rows: list[dict]) -> None:
    print("per-part split of one env step, ms (separate timed run, each part wrapped):")
    names = list(rows[0]["split_ms_per_step"])
    width = max(len(n) for n in names) + 2
    print(f"{'part':<{width}}" + "".join(f"{'N=' + str(r['num_envs']):>10}" for r in rows))
    for name in names:
        print(f"{name:<{width}}" + "".join(f"{r['split_ms_per_step'][name]:>10.3f}" for r in rows))
    print(f"{'total (with wrapping)':<{width}}" + "".join(f"{r['split_total_ms_per_step']:>10.3f}" for r in rows))
    for name in ("_features (reference alignment, features)", "_reset_envs (resets)"):
        print(f"{'calls/step ' + name.split()[0]:<{width}}"
              + "".join(f"{r['split_calls_per_step'][name]:>10.2f}" for r in rows))
    print()




def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=tasks.names(), default="imitation",
                        help="the task to step (default imitation; others on their first character)")
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=list(DEFAULT_SIZES),
                        help="numbers of environments N to measure (default 64 128 256 512)")
    parser.add_argument("--steps", type=positive_int, default=None,
                        help="timed control steps K per N (default: ceil(--env-steps / N), at least 10)")
    parser.add_argument("--env-steps", type=positive_int, default=6000,
                        help="env steps N*K per timed run when --steps is not given (default 6000)")
    parser.add_argument("--warmup", type=positive_int, default=60,
                        help="random-action steps before timing, so that falls and resets are under way "
                             "(default 60, 2 s at 30 Hz)")
    parser.add_argument("--repeat", type=positive_int, default=5,
                        help="timed runs of env and raw each, alternating; the best is kept (default 5)")
    parser.add_argument("--threads", type=positive_int, default=2,
                        help="MuJoCo batch threads for both env and raw (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions (default 0)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (machine, rows, target) instead of the tables")
    return parser.parse_args()


def main() -> int:
    args = parse_args()
    corpus = sorted(CORPUS_DIR.glob("*.json"))
    if not corpus:
        print(f"no humanoid clips under {CORPUS_DIR}; nothing to benchmark", file=sys.stderr)
        return 0
    rng = np.random.default_rng(args.seed)
    rows = []
    for n in args.sizes:
        steps = args.steps or max(MIN_STEPS, math.ceil(args.env_steps / n))
        rows.append(measure(args.task, n, steps, args.warmup, args.repeat, args.threads, corpus, rng))
    machine = machine_info("mujoco")
    if args.json:
        print(json.dumps({"machine": machine, "task": args.task, "threads": args.threads, "corpus": [p.name for p in corpus],
                          "rows": rows, "target_ratio": TARGET_RATIO,
                          "ok": all(r["ok"] for r in rows)}, indent=2))
    else:
        print_report(machine, rows, args, corpus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
