"""The main job end to end: serve the bundled primitives, train a heading gating network on them
through the job service, download the result and evaluate it.

    python examples/heading_job.py [--out out] [--budget 100k] [--port 8765] [--seed 0]

It runs exactly the commands a user would: ``primo serve`` (in the background, data in
OUT/primo-data), ``primo jobs submit --task heading --primitive-set humanoid --watch`` (a live
progress bar from the event stream) and ``primo jobs download`` into OUT/heading_job/, then
evaluates the downloaded gating network over the bundled humanoid primitives next to random
actions, prints where the result and its learning curve are, and stops the server.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def primo(*args: str, capture: bool = False) -> str:
    """Run a primo command; its failure ends the job with its own message."""
    r = subprocess.run([sys.executable, "-m", "primo", *args], cwd=REPO, text=True,
                       stdout=subprocess.PIPE if capture else None)
    if r.returncode != 0:
        raise SystemExit(f"heading_job: `primo {' '.join(args)}` failed (exit {r.returncode})")
    return r.stdout if capture else ""


def wait_for(url: str, server: subprocess.Popen, seconds: float = 60.0) -> None:
    import httpx
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"heading_job: primo serve exited with {server.returncode}")
        try:
            if httpx.get(f"{url}/healthz", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"heading_job: the service did not come up at {url} within {seconds:.0f} s")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out"), help="output folder (default out)")
    p.add_argument("--budget", default="100k", help="environment steps of the job (default 100k)")
    p.add_argument("--port", type=int, default=8765, help="port of the local service (default 8765)")
    p.add_argument("--seed", type=int, default=0, help="seed of the job and of the evaluation (default 0)")
    args = p.parse_args()
    out = args.out.resolve()
    url = f"http://127.0.0.1:{args.port}"
    env = {**os.environ, "PRIMO_URL": url}
    os.environ["PRIMO_URL"] = url
    server = subprocess.Popen([sys.executable, "-m", "primo", "serve", "--port", str(args.port),
                               "--data-dir", str(out / "primo-data"), "--log-level", "warning"], cwd=REPO, env=env)
    try:
        wait_for(url, server)
        print(f"serving the bundled primitive sets at {url} (API docs: {url}/docs)")
        job = json.loads(primo("jobs", "submit", "--task", "heading", "--primitive-set", "humanoid",
                               "--budget", args.budget, "--seed", str(args.seed), "--json", capture=True))
        print(f"submitted {job['id']}: heading over the bundled humanoid primitives, {args.budget} env steps")
        primo("jobs", "watch", job["id"])
        result = out / "heading_job"
        primo("jobs", "download", job["id"], "--out", str(result), "--file", "gating.safetensors",
              "--file", "manifest.json", "--file", "learning_curve.png", "--file", "metrics.csv")
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=90)
        except subprocess.TimeoutExpired:
            server.kill()

    from imitation.learning.transfer import evaluate_gating
    report = evaluate_gating(result, episodes=16, num_envs=16, seed=args.seed, random_baseline=True)
    for name, r in (("gating network", report), ("random actions", report["random"])):
        print(f"{name:<15} reward/step {r['mean_reward_per_step']:.3f}  episode length {r['mean_episode_length']:.1f} "
              f"steps  fall rate {r['fall_rate']:.2f}")
    print(f"result (gating network + manifest): {result}")
    print(f"learning curve: {result / 'learning_curve.png'} (rows: {result / 'metrics.csv'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
