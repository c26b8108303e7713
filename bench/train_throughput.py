"""Benchmark: end-to-end PPO training samples per second on the humanoid, MCP with k = 8.

Runs ``imitation.learning.pretrain.pretrain`` (the paper's ``mcp_humanoid`` preset, batch 4096, one epoch of
minibatches of 256, unless --preset says otherwise; ``--preset fast`` runs our 4-epoch preset,
whose update costs four times as much) on the bundled
humanoid corpus for a few iterations and splits each iteration's wall time into physics
(``Simulation.step``: MuJoCo's batched substeps), the rest of the environment step (features,
reward, resets), policy inference and buffering (the rest of collection), and the PPO update.
In the same run it times raw ``Batch.step`` of the same model, substeps and N (the physics
limit) and prints training samples/s as a ratio to it.

Target: >= 3,000 samples/s on a 2-core machine (DeepMimic's README: about 60 million samples a
day with 16 workers, about 700 samples/s).

Run from the repository root:  .venv/bin/python bench/train_throughput.py [--iterations N] [--json]
"""
import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from machine import machine_info, positive_int  # noqa: E402  (bench/machine.py)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import batch  # noqa: E402

import imitation.envs.imitation_env as imitation_env  # noqa: E402
import imitation.envs.sim as sim_module  # noqa: E402
from imitation.learning.config import preset_from_argument  # noqa: E402
from imitation.learning.pretrain import pretrain  # noqa: E402
from imitation.learning.run_folder import RunFolder  # noqa: E402

CORPUS = sorted((REPO_ROOT / "data_fixtures" / "humanoid").glob("*.json"))
TARGET = 3000.0


class Timer:
    """Wraps a method on its class, adding up wall time across calls."""

    def __init__(self, owner, name: str):
        self.owner, self.name, self.seconds = owner, name, 0.0
        self.original = getattr(owner, name)
        timer = self

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return timer.original(*args, **kwargs)
            finally:
                timer.seconds += time.perf_counter() - t

        setattr(owner, name, timed)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.original)


def raw_physics(model: mujoco.MjModel, n: int, substeps: int, steps: int, threads: int) -> float:
    """Control steps x simulations per second of plain Batch.step from standing, random targets."""
    sims = batch.Batch(model, nsim=n, nthread=threads)
    ctrl = sims.bind("ctrl")
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    targets = rng.uniform(lo, hi, size=(steps, n, model.nu)) * 0.3
    sims.step(nstep=substeps, stage=mujoco.mjtStage.mjSTAGE_VEL)
    t = time.perf_counter()
    for target in targets:
        ctrl[:] = target
        try:
            sims.step(nstep=substeps, stage=mujoco.mjtStage.mjSTAGE_VEL)
        except batch.SimulationError:
            pass
    return n * steps / (time.perf_counter() - t)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="mcp_humanoid", help="PPO preset (default mcp_humanoid, the paper's)")
    p.add_argument("--iterations", type=positive_int, default=12, help="timed iterations (default 12)")
    p.add_argument("--warmup", type=int, default=2, help="iterations before timing (default 2)")
    p.add_argument("--threads", type=positive_int, default=2, help="MuJoCo threads of the raw-physics run (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    cfg = preset_from_argument(args.preset)
    total = args.warmup + args.iterations
    cfg = type(cfg)(**{**cfg.__dict__, "budget": total * cfg.batch_size, "checkpoint_every": 10 ** 12})
    physics = Timer(sim_module.Simulation, "step")
    env_step = Timer(imitation_env.ImitationEnv, "step")
    try:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            pretrain("humanoid", CORPUS, cfg, out, progress=False)
            wall = time.perf_counter() - start
            rows = list(csv.DictReader(open(RunFolder(out).metrics)))
    finally:
        physics.restore()
        env_step.restore()
    timed = rows[args.warmup:]
    B = cfg.batch_size
    total_s = sum(B / float(r["samples_per_s"]) for r in timed)
    collect_s = sum(B / float(r["collect_samples_per_s"]) for r in timed)
    # The timers ran over every iteration, warm-up included: scale them to the timed ones.
    share = total_s / sum(B / float(r["samples_per_s"]) for r in rows)
    physics_s, env_s = physics.seconds * share, env_step.seconds * share
    samples = B * len(timed)
    env = imitation_env.ImitationEnv("humanoid", CORPUS[:1], num_envs=cfg.num_envs, seed=0)
    raw = raw_physics(env.sim.model, cfg.num_envs, env.sim.substeps, 60, args.threads)
    result = {
        "machine": machine_info("mujoco", "torch"), "preset": args.preset, "num_envs": cfg.num_envs,
        "batch": B, "iterations": len(timed), "samples_per_s": samples / total_s,
        "split_s_per_iteration": {"physics": physics_s / len(timed), "env_rest": (env_s - physics_s) / len(timed),
                                  "inference_and_buffers": (collect_s - env_s) / len(timed),
                                  "update": (total_s - collect_s) / len(timed)},
        "raw_physics_samples_per_s": raw, "wall_s": wall,
    }
    result["ratio_to_raw_physics"] = result["samples_per_s"] / raw
    if args.json:
        print(json.dumps(result))
        return 0
    m = result["machine"]
    print(f"machine: {m['cpu']}, {m['cpu_count']} CPUs; python {m['python']}, torch {m['torch']}, mujoco {m['mujoco']}")
    print(f"humanoid, MCP k=8, preset {args.preset}: {cfg.num_envs} envs x {cfg.steps_per_env} steps = {B} samples "
          f"per iteration, {len(timed)} timed iterations after {args.warmup} warm-up")
    split = result["split_s_per_iteration"]
    per = sum(split.values())
    for k, v in split.items():
        print(f"  {k:<24}{v * 1000:>9.0f} ms/iteration  {100 * v / per:>5.1f}%")
    print(f"training: {result['samples_per_s']:,.0f} samples/s; raw physics (Batch.step, same N and substeps): "
          f"{raw:,.0f} samples/s; ratio {result['ratio_to_raw_physics']:.2f}")
    print(f"target >= {TARGET:,.0f} samples/s: {'PASS' if result['samples_per_s'] >= TARGET else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
