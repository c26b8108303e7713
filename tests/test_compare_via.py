"""`primo compare --via URL`: a grid's transfer runs trained as jobs of a real `primo serve` on
loopback (its local worker pool), downloaded, evaluated and tabulated here; run again with a run
folder gone, the grid submits no job twice (idempotency keys) and gets the run back."""
import json
import os
import shutil
import subprocess
import sys

from conftest import REPO
from service_helpers import TINY, Server

from imitation.learning import comparison
from primo.cli import main
from service.client import Client


def primo(*args):
    env = {k: v for k, v in os.environ.items() if k != "PRIMO_API_KEY"}
    r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO,
                       timeout=600, env=env)
    assert "Traceback" not in r.stderr, r.stderr
    return r


def test_compare_via_a_service_trains_the_grid_as_jobs_and_submits_none_twice(tmp_path, capsys):
    out = tmp_path / "cmp"
    server = Server(tmp_path / "data", workers=2).start()
    try:
        grid = ["compare", "--tasks", "heading", "--sets", "humanoid", "--seeds", "0", "1", "--budget", "512",
                "--out", out, *[a for k, v in TINY.items() for a in ("--override", f"{k}={v}")],
                "--episodes", "2", "--eval-envs", "2", "--via", server.url, "--json"]
        r = primo(*grid)
        assert r.returncode == 0, r.stderr
        [cell] = json.loads(r.stdout)["cells"]
        assert cell["seeds"] == [0, 1] and cell["budget"] == 512 and cell["primitive_set"] == "humanoid"
        assert all(0 <= cell["per_seed"][s]["reward_per_step"] <= 1 for s in ("0", "1")), cell
        with Client(server.url) as client:
            jobs = client.jobs()["items"]
            assert [j["status"] for j in jobs] == ["succeeded", "succeeded"]
            assert max(j["created_at"] for j in jobs) < min(j["finished_at"] for j in jobs)  # fanned out
            folders = {str(f.resolve()) for f in (out / "heading_humanoid" / "humanoid").iterdir()}
            assert {j["metadata"]["compare"] for j in jobs} == folders
            run = comparison.read_run(out / "heading_humanoid" / "humanoid" / "seed_1")
            assert (run.samples, run.seed, run.set_label) == (512, 1, "humanoid")
            assert json.loads((out / "manifest.json").read_text())["runs"][1]["training_minutes"] > 0

            shutil.rmtree(out / "heading_humanoid" / "humanoid" / "seed_1")
            r = primo(*grid)
            assert r.returncode == 0, r.stderr
            assert json.loads(r.stdout)["cells"][0]["per_seed"] == cell["per_seed"]  # the same runs, evaluated
            assert len(client.jobs()["items"]) == 2  # none submitted again

        # Pre-training is refused, in process (the same main() as the command's).
        assert main(["compare", "--tasks", "heading", "--models", "mcp", "--characters", "humanoid", "--budget",
                     "512", "--out", str(tmp_path / "pre"), "--via", server.url]) == 1
        assert "--via" in (err := capsys.readouterr().err) and "does not pre-train" in err, err
        assert main(["compare", "--tasks", "heading", "--sets", "scratch:humanoid", "--budget", "512", "--seeds",
                     "0", "--out", str(tmp_path / "scratch"), "--via", server.url]) == 1
        assert "scratch:humanoid" in (err := capsys.readouterr().err) and "without --via" in err, err
    finally:
        server.stop()
