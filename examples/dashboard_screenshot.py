"""The dashboard's job page, as the README shows it: serve, submit a job through the page's form,
watch it train live, screenshot the job page once it has succeeded.

    python examples/dashboard_screenshot.py [--out docs/images/dashboard_job.png] [--budget 12k]
                                            [--task dribble] [--port 8766]

It starts ``primo serve`` (data in a temporary folder), drives Debian's Chromium
(/usr/bin/chromium) with Playwright for Python (the dev extra), fills in the submit form (the
bundled humanoid set, 16 environments x 32 steps per iteration), waits for the job to succeed
and saves a screenshot of the page's top. The curve is whatever that run learned: a short run, drawn as
the dashboard draws every run.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
OVERRIDES = {"num_envs": 16, "steps_per_env": 32, "minibatch": 256, "epochs": 2}


def main(argv=None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=REPO / "docs" / "images" / "dashboard_job.png")
    p.add_argument("--budget", default="12k")
    p.add_argument("--task", default="dribble")
    p.add_argument("--port", type=int, default=8766)
    args = p.parse_args(argv)
    from playwright.sync_api import expect, sync_playwright

    url = f"http://127.0.0.1:{args.port}"
    with tempfile.TemporaryDirectory() as data:
        server = subprocess.Popen([sys.executable, "-m", "primo", "serve", "--port", str(args.port), "--data-dir", data,
                                   "--log-level", "warning"], cwd=REPO)
        try:
            for _ in range(300):
                try:
                    if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.2)
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = browser.new_page(viewport={"width": 1240, "height": 800}, device_scale_factor=1)
                page.goto(f"{url}/#/submit")
                page.select_option("#task", args.task)
                page.select_option("#primitive_set", "humanoid")
                page.fill("#budget", args.budget)
                page.fill("#overrides", "\n".join(f"{k} = {v}" for k, v in OVERRIDES.items()))
                page.click("#submit")
                page.wait_for_url("**/#/jobs/*")
                expect(page.locator(".job-head .status")).to_have_text("succeeded", timeout=1800_000)
                page.wait_for_timeout(1000)  # the final curve's read
                args.out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=args.out)  # the top: the job, its curves, its artifacts
                browser.close()
        finally:
            server.terminate()
            server.wait(60)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
