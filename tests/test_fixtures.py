"""The bundled fixtures are what data_fixtures/make_fixtures.py authors, byte for byte."""
import subprocess
import sys

from conftest import REPO


def test_fixtures_regenerate_identically(tmp_path):
    script = REPO / "data_fixtures" / "make_fixtures.py"
    copy = tmp_path / "data_fixtures"
    copy.mkdir()
    (copy / "make_fixtures.py").write_text(script.read_text())
    env_path = str(REPO)
    r = subprocess.run([sys.executable, str(copy / "make_fixtures.py")], capture_output=True, text=True,
                       env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    for name in ("walk_cycle.bvh", "humanoid_wave.json"):
        assert (copy / name).read_bytes() == (REPO / "data_fixtures" / name).read_bytes(), name
