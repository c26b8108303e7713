"""Benchmark: end-to-end PPO training samples per second on the humanoid, MCP with k = 8.

Runs ``imitation.learning.pretrain.pretrain`` (the paper's ``mcp_humanoid`` preset, batch 4096, one epoch of
minibatches of 256, unless --preset says otherwise; ``--preset fast`` runs our 4-epoch preset,
whose update costs four times as much) on the bundled
humanoid corpus for a few iterations and splits each iteration's wall time into physics
(``Simulation.step``: MuJoCo's batched substeps), the rest of the environment step (features,
reward, resets), policy inference and buffering (the rest of collection), and the PPO update.
In the same run it times the raw physics of the same model, substeps and N (the physics limit):
``Batch.step`` for ``--backend native``, MuJoCo Warp's own stepping of the same worlds
(``WarpSimulation.advance``: captured graphs on CUDA, no host copies) for ``--backend warp``,
and prints training samples/s as a ratio to it. ``--device cuda`` puts the learner (policy,
update) on the GPU, and with ``--backend warp`` the physics too; the native backend's physics
stays on the CPU's threads. ``--num-envs``/``--steps-per-env`` override the preset's.

It also counts the network's floating-point operations per iteration (torch's FlopCounterMode:
the rollout's policy and value passes, the update's forward and backward) and times this CPU's
single-precision matrix products at a layer's shape, on one thread (collection's setting) and on
the update's threads: dividing one by the other gives the time the network needs per iteration
at this CPU's matrix rate, a floor that no change to the loop removes, and with the measured
physics, the most samples/s this machine can give.

Target: >= 3,000 samples/s on a 2-core machine (DeepMimic's README: about 60 million samples a
day with 16 workers, about 700 samples/s).

Run from the repository root:  .venv/bin/python bench/train_throughput.py [--iterations N] [--json]
On a GPU machine:  .venv/bin/python bench/train_throughput.py --backend warp --device cuda --num-envs 4096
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

from machine import load_average, machine_info, positive_int  # noqa: E402  (bench/machine.py)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mujoco import batch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

import imitation.envs.imitation_env as imitation_env  # noqa: E402
import imitation.envs.sim as sim_module  # noqa: E402
from imitation.envs.physics import DEVICES  # noqa: E402
from imitation.learning import policies  # noqa: E402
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


def raw_warp_physics(n: int, device: str, steps: int, physics_hz: float, control_hz: float) -> float:
    """Control steps x worlds per second of MuJoCo Warp stepping the humanoid's worlds on
    ``device`` from standing at fixed random targets, without host copies per step."""
    from imitation.envs.warp_sim import WarpSimulation
    sim = WarpSimulation("humanoid", n, physics_hz, control_hz, device=device)
    lo, hi = sim.model.actuator_ctrlrange[:, 0], sim.model.actuator_ctrlrange[:, 1]
    targets = np.random.default_rng(0).uniform(lo, hi, size=(n, sim.model.nu)) * 0.3
    sim.step(targets)
    sim.advance(2)  # on CUDA: the graph's capture
    t = time.perf_counter()
    sim.advance(steps)
    return n * steps / (time.perf_counter() - t)


def network_flops(cfg, state_size: int, goal_size: int, action_size: int) -> dict:
    """Floating-point operations per sample (matrix products, as FlopCounterMode counts them) of
    the policy's forward pass, the value function's, and one update sample's forward and
    backward through both."""
    policy = policies.build(cfg.policy, state_size, goal_size, action_size, **cfg.policy_options)
    n = cfg.minibatch
    s, g = torch.zeros(n, state_size), torch.zeros(n, goal_size)

    def count(fn) -> float:
        with FlopCounterMode(display=False) as counter:
            fn()
        return counter.get_total_flops() / n

    def update():
        dist = policy(s, g)
        loss = dist.log_prob(torch.zeros(n, action_size)).mean() + dist.entropy().mean() + policy.value(s, g).mean()
        loss.backward()

    with torch.inference_mode():
        forward, value = count(lambda: policy(s, g)), count(lambda: policy.value(s, g))
    return {"policy_forward": forward, "value_forward": value, "update": count(update)}


def matmul_gflops(threads: int, m: int = 256, k: int = 588, n: int = 1024, repeat: int = 30) -> float:
    """This CPU's single-precision rate on ``threads`` threads, in GFLOPS: the best of ``repeat``
    products (m x k) @ (k x n), the shape of the value function's first layer on a minibatch."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        x, w = torch.randn(m, k), torch.randn(n, k)
        torch.nn.functional.linear(x, w)
        best = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            torch.nn.functional.linear(x, w)
            best = min(best, time.perf_counter() - t)
    finally:
        torch.set_num_threads(before)
    return 2 * m * k * n / best / 1e9


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="mcp_humanoid", help="PPO preset (default mcp_humanoid, the paper's)")
    p.add_argument("--iterations", type=positive_int, default=12, help="timed iterations (default 12)")
    p.add_argument("--warmup", type=int, default=2, help="iterations before timing (default 2)")
    p.add_argument("--threads", type=positive_int, default=2, help="MuJoCo threads of the raw-physics run (default 2)")
    p.add_argument("--torch-threads", type=positive_int, default=None,
                   help="torch threads of the value pass and the update (default torch's own: one per core); "
                        "the rollout's inference always runs on one")
    p.add_argument("--backend", choices=("native", "warp"), default="native",
                   help="physics backend (default native: MuJoCo's batch on the CPU)")
    p.add_argument("--device", choices=DEVICES, default="cpu",
                   help="the learner's device, and the warp backend's physics' (default cpu)")
    p.add_argument("--num-envs", type=positive_int, help="simulations (default: the preset's)")
    p.add_argument("--steps-per-env", type=positive_int, help="steps per simulation per iteration (default: the preset's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    load_at_start = load_average()
    cfg = preset_from_argument(args.preset)
    total = args.warmup + args.iterations
    sizes = {k: v for k, v in (("num_envs", args.num_envs), ("steps_per_env", args.steps_per_env)) if v}
    cfg = type(cfg)(**{**cfg.__dict__, **sizes})
    cfg = type(cfg)(**{**cfg.__dict__, "budget": total * cfg.batch_size, "checkpoint_every": 10 ** 10})
    if args.backend == "warp":
        from imitation.envs.warp_sim import WarpSimulation
        physics = Timer(WarpSimulation, "step")
    else:
        physics = Timer(sim_module.Simulation, "step")
    env_step = Timer(imitation_env.ImitationEnv, "step")
    try:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            ends: list[float] = []  # when each iteration's logging and snapshot were done

            def on_iteration(row):
                ends.append(time.perf_counter())
                if len(ends) == args.warmup:  # the timers count the timed iterations only
                    physics.seconds = env_step.seconds = 0.0

            pretrain("humanoid", CORPUS, cfg, out, progress=False, on_iteration=on_iteration, backend=args.backend,
                     device=args.device)
            wall = time.perf_counter() - start
            rows = list(csv.DictReader(open(RunFolder(out).metrics)))
    finally:
        physics.restore()
        env_step.restore()
    timed = rows[args.warmup:]
    B = cfg.batch_size
    total_s = sum(B / float(r["samples_per_s"]) for r in timed)
    collect_s = sum(B / float(r["collect_samples_per_s"]) for r in timed)
    # The timers count from the end of the warm-up (a warp run's first steps load its kernels).
    physics_s, env_s = physics.seconds, env_step.seconds
    samples = B * len(timed)
    env = imitation_env.ImitationEnv("humanoid", CORPUS[:1], num_envs=cfg.num_envs, seed=0)
    if args.backend == "warp":
        raw = raw_warp_physics(cfg.num_envs, args.device, 60, env.sim.physics_hz, env.sim.control_hz)
    else:
        raw = raw_physics(env.sim.model, cfg.num_envs, env.sim.substeps, 60, args.threads)
    iters = len(timed)
    split = {"physics": physics_s / iters, "env_rest": (env_s - physics_s) / iters,
             "inference_and_buffers": (collect_s - env_s) / iters, "update": (total_s - collect_s) / iters}
    # From the end of the last warm-up iteration to the end of the last: with the per-iteration
    # bookkeeping that metrics rows leave out (logging, the snapshot, files written).
    end_to_end_s = ends[-1] - ends[args.warmup - 1] if args.warmup else ends[-1] - start
    split["logging_and_snapshot"] = max(end_to_end_s - total_s, 0.0) / iters
    # The network's work per iteration: the rollout's policy pass on every sample and value passes
    # on every sample plus the observation after the rollout (and finished episodes' last ones,
    # left out: a few percent), then the update on the minibatches it ran.
    per_sample = network_flops(cfg, env.state_size, env.goal_size, env.action_size)
    updated = np.mean([float(r["minibatches"]) for r in timed]) * cfg.minibatch
    flops = {"inference": B * per_sample["policy_forward"] + (B + cfg.num_envs) * per_sample["value_forward"],
             "update": updated * per_sample["update"]}
    update_threads = torch.get_num_threads()
    rates = {threads: matmul_gflops(threads) for threads in sorted({1, update_threads})}
    floor_s = flops["inference"] / 1e9 / rates[1] + flops["update"] / 1e9 / rates[update_threads]
    result = {
        "machine": {**machine_info("mujoco", "torch"), "load_average_1min_at_start": load_at_start,
                    "gpu": torch.cuda.get_device_name() if args.device == "cuda" else None},
        "backend": args.backend, "device": args.device,
        "torch_threads": {"rollout_inference": 1, "value_pass_and_update": update_threads,
                          "interop": torch.get_num_interop_threads()},
        "preset": args.preset, "num_envs": cfg.num_envs, "batch": B, "iterations": iters,
        "samples_per_s": samples / total_s, "end_to_end_samples_per_s": samples / end_to_end_s,
        "split_s_per_iteration": split,
        "network_gflop_per_iteration": {k: v / 1e9 for k, v in flops.items()},
        "network_gflops_achieved": {"inference_and_buffers": flops["inference"] / 1e9 / split["inference_and_buffers"],
                                    "update": flops["update"] / 1e9 / split["update"]},
        "matmul_gflops_by_threads": rates,
        "network_floor_s_per_iteration": floor_s,
        "max_samples_per_s_network_and_physics": B / (floor_s + split["physics"]),
        "raw_physics_samples_per_s": raw, "wall_s": wall,
    }
    result["ratio_to_raw_physics"] = result["samples_per_s"] / raw
    if args.json:
        print(json.dumps(result))
        return 0
    m, th = result["machine"], result["torch_threads"]
    print(f"machine: {m['cpu']}, {m['cpu_count']} CPUs; python {m['python']}, torch {m['torch']}, mujoco {m['mujoco']}; "
          f"load average (1 min) {m['load_average_1min_at_start']} at the start, {m['load_average_1min']} at the end")
    print(f"torch threads: rollout inference {th['rollout_inference']}, value pass and update "
          f"{th['value_pass_and_update']}, interop {th['interop']}")
    print(f"humanoid, MCP k=8, preset {args.preset}: {cfg.num_envs} envs x {cfg.steps_per_env} steps = {B} samples "
          f"per iteration, {iters} timed iterations after {args.warmup} warm-up; backend {args.backend}, learner on "
          f"{args.device}{' (' + m['gpu'] + ')' if m['gpu'] else ''}")
    if args.device != "cpu":
        print("  (the network's GFLOP figures below are this CPU's matrix rates, not the GPU's)")
    per = sum(split.values())
    gflop, achieved = result["network_gflop_per_iteration"], result["network_gflops_achieved"]
    for k, v in split.items():
        net = (f"  {gflop['inference' if k == 'inference_and_buffers' else k]:5.1f} GFLOP of network, "
               f"{achieved[k]:5.1f} GFLOPS" if k in achieved else "")
        print(f"  {k:<24}{v * 1000:>9.0f} ms/iteration  {100 * v / per:>5.1f}%{net}")
    print(f"matrix products on this CPU ((256 x 588) @ (588 x 1024), best of 30): "
          + ", ".join(f"{v:.1f} GFLOPS on {k} thread{'s' if k > 1 else ''}" for k, v in rates.items()))
    print(f"network floor at those rates: {floor_s * 1000:.0f} ms/iteration; with the measured physics "
          f"({split['physics'] * 1000:.0f} ms) at most {result['max_samples_per_s_network_and_physics']:,.0f} samples/s "
          "were the rest free")
    print(f"training: {result['samples_per_s']:,.0f} samples/s (collection and update, as metrics.csv reports it), "
          f"{result['end_to_end_samples_per_s']:,.0f} end to end; raw physics "
          f"({'MuJoCo Warp' if args.backend == 'warp' else 'Batch.step'}, same N and substeps): "
          f"{raw:,.0f} samples/s; ratio {result['ratio_to_raw_physics']:.2f}")
    print(f"target >= {TARGET:,.0f} samples/s: {'PASS' if result['samples_per_s'] >= TARGET else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
