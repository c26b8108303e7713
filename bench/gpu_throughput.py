"""Benchmark: imitation env steps per second on the MuJoCo Warp backend (a GPU) against the
native backend (the CPU) in the same run.

For each N in --sizes (default 1024 2048 4096 8192) this builds the humanoid's imitation task
on the bundled keyframe corpus (data_fixtures/humanoid/*.json) twice, ``ImitationEnv(num_envs=N,
seed=0, backend=..., device=...)`` at the default rates (240 Hz physics, 30 Hz control): once on
``backend="warp", device=--device`` (default cuda) and once on ``backend="native"`` (the CPU,
--threads threads, 0: all cores), resets both, warms each up with --warmup steps of uniform
random actions in [-1, 1], then times K env steps of the same actions (K = --steps, or
ceil(--env-steps / N), at least 5). env steps/s = N K / seconds, everything included (PD
targets, physics, reference, reward, termination, resets, observations; on the warp backend
the env logic runs in torch on the device, without host copies of the state). The time inside
``env.sim.step`` is measured too: the physics' share of the step, whose rest is the env logic.
On CUDA, kernels run asynchronously: the physics share there counts launches, not their work.

Printed: the machine (CPU, cores, GPU by Warp's name for it), per N the build time, env
steps/s on each backend, the physics share and the ratio warp / native. The first warp build
compiles MuJoCo Warp's kernels (minutes on a cold cache; Warp caches them on disk, so the
first size's build time includes it and the next sizes' do not).

Run from the repository root:  .venv/bin/python bench/gpu_throughput.py [--sizes 1024 8192] [--json]
Smoke check on a CPU (no GPU):  .venv/bin/python bench/gpu_throughput.py --device cpu --sizes 4 --steps 2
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

import numpy as np  # noqa: E402

from imitation.envs.imitation_env import ImitationConfig, ImitationEnv  # noqa: E402

CORPUS = sorted((REPO_ROOT / "data_fixtures" / "humanoid").glob("*.json"))
DEFAULT_SIZES = (1024, 2048, 4096, 8192)
MIN_STEPS = 5


def gpu_name(device: str) -> str | None:
    """The CUDA device's name as Warp reports it (None on the CPU)."""
    if device != "cuda":
        return None
    import warp
    warp.config.quiet = True
    return warp.get_device("cuda").name


def measure(backend: str, device: str, n: int, steps: int, warmup: int, threads: int) -> dict:
    """Env steps/s of ``n`` humanoid imitation envs on ``backend``/``device`` over ``steps`` timed
    steps, with the build time and the share of the time spent in the physics' ``step``."""
    t = time.perf_counter()
    env = ImitationEnv("humanoid", CORPUS, num_envs=n, seed=0, config=ImitationConfig(nthread=threads),
                       backend=backend, device=device)
    env.reset()
    build = time.perf_counter() - t
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (warmup + steps, n, env.action_size))
    for a in actions[:warmup]:
        env.step(a)
    physics = 0.0
    step = env.sim.step

    def timed_step(ctrl):
        nonlocal physics
        start = time.perf_counter()
        try:
            return step(ctrl)
        finally:
            physics += time.perf_counter() - start

    env.sim.step = timed_step
    t = time.perf_counter()
    for a in actions[warmup:]:
        env.step(a)
    seconds = time.perf_counter() - t
    return {"backend": backend, "device": device, "num_envs": n, "steps": steps, "build_s": round(build, 2),
            "env_steps_per_s": round(n * steps / seconds, 1), "physics_share": round(physics / seconds, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=positive_int, nargs="+", default=list(DEFAULT_SIZES))
    parser.add_argument("--device", choices=("cuda", "cpu"), default="cuda", help="the warp backend's device")
    parser.add_argument("--threads", type=int, default=0, help="the native backend's threads (0: all cores)")
    parser.add_argument("--steps", type=positive_int, help="timed env steps per measurement (default from --env-steps)")
    parser.add_argument("--env-steps", type=positive_int, default=40_000,
                        help="env steps (N x steps) per measurement when --steps is not given")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    args = parser.parse_args()

    info = machine_info("mujoco", "mujoco-warp", "warp-lang")
    info["gpu"] = gpu_name(args.device)
    rows = []
    if not args.json:
        print(f"CPU {info['cpu']} ({info['cpu_count']} cores), GPU {info['gpu'] or 'none (warp on the CPU)'}; "
              f"mujoco {info['mujoco']}, mujoco-warp {info['mujoco-warp']}, warp {info['warp-lang']}")
        print(f"{'N':>6} {'warp build s':>12} {'warp env st/s':>14} {'phys share':>10} {'native build s':>14} "
              f"{'native env st/s':>16} {'phys share':>10} {'warp/native':>11}")
    for n in args.sizes:
        steps = args.steps or max(MIN_STEPS, math.ceil(args.env_steps / n))
        warp = measure("warp", args.device, n, steps, args.warmup, args.threads)
        native = measure("native", "cpu", n, steps, args.warmup, args.threads)
        ratio = warp["env_steps_per_s"] / native["env_steps_per_s"]
        rows.append({"num_envs": n, "warp": warp, "native": native, "ratio": round(ratio, 2)})
        if not args.json:
            print(f"{n:>6} {warp['build_s']:>12.1f} {warp['env_steps_per_s']:>14,.0f} {warp['physics_share']:>10.2f} "
                  f"{native['build_s']:>14.1f} {native['env_steps_per_s']:>16,.0f} {native['physics_share']:>10.2f} "
                  f"{ratio:>11.2f}", flush=True)
    if args.json:
        print(json.dumps({"machine": info, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
