"""The job service's API process imports neither torch nor MuJoCo: it lists tasks, presets and
primitive sets and validates requests from the registry, the presets and the manifests; only its
workers import the heavy modules."""
from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO

API_PROCESS = """
import json, sys
from pathlib import Path
from fastapi.testclient import TestClient
import imitation
from imitation.learning.config import preset_names
from service.app import create_app
from service.config import Settings
app = create_app(Settings(data_dir=Path(sys.argv[1]), workers=0))
with TestClient(app) as client:
    tasks = client.get("/v1/tasks").json()["items"]
    sets = client.get("/v1/primitive-sets").json()["items"]
    ok = client.post("/v1/jobs", json={"task": "heading", "primitive_set": "humanoid", "budget": 1000})
    bad = client.post("/v1/jobs", json={"task": "carry", "primitive_set": "ant", "budget": 1000})
print(json.dumps({"tasks": sorted(t["name"] for t in tasks), "sets": sorted(s["id"] for s in sets),
                  "presets": preset_names(), "ok": ok.status_code, "bad": [bad.status_code, bad.json()["error"]["field"]],
                  "heavy": sorted(m for m in ("torch", "mujoco", "imitation.envs.sim") if m in sys.modules)}))
"""


def test_the_api_process_imports_neither_torch_nor_mujoco(tmp_path):
    r = subprocess.run([sys.executable, "-c", API_PROCESS, str(tmp_path)], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["heavy"] == []
    assert out["tasks"] == ["carry", "dribble", "heading", "holdout"]
    assert out["sets"] == ["ant", "biped", "biped_locomotion", "humanoid", "humanoid_locomotion", "trex"] and "fast_transfer" in out["presets"]
    # Validation ran in this light process: a good request queued, a set for the wrong character refused.
    assert out["ok"] == 201 and out["bad"] == [422, "primitive_set"]


def test_importing_imitation_registers_every_task_with_gymnasium_lazily():
    code = ("import sys, gymnasium, imitation; from imitation.envs import tasks; "
            "print(sorted(t.gym_id for t in tasks.TASKS.values() if t.gym_id in gymnasium.registry), "
            "'torch' in sys.modules, 'mujoco' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["['primo/Carry-v0',", "'primo/Direction-v0',", "'primo/Dribble-v0',",
                                "'primo/Heading-v0',", "'primo/Holdout-v0',", "'primo/Imitation-v0']", "False", "False"]


SERVE_COMMAND = """
import json, sys
import uvicorn
def run(app, **options):  # stands in for the server: what has `primo serve` imported by now?
    print(json.dumps(sorted(m for m in ("torch", "mujoco", "motion.characters", "imitation.envs.sim")
                            if m in sys.modules)))
uvicorn.run = run
from primo import cli
sys.exit(cli.main(["serve", "--data-dir", sys.argv[1], "--port", "1"]))
"""


def test_primo_serve_imports_neither_torch_nor_mujoco_before_it_serves(tmp_path):
    """The whole `primo serve` command, parser to app, up to uvicorn.run: its parser is built
    from the service's commands alone, so neither MuJoCo nor torch is loaded in the API process."""
    r = subprocess.run([sys.executable, "-c", SERVE_COMMAND, str(tmp_path)], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
