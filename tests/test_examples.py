"""The example scripts train on primo/Imitation-v0 as CleanRL and Stable-Baselines3 users would."""
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "examples"))


def test_cleanrl_style_ppo_runs():
    import cleanrl_ppo

    out = cleanrl_ppo.main(["--num-envs", "4", "--steps", "16", "--iterations", "2"])
    assert len(out["mean_reward_per_step"]) == 2 and np.isfinite(out["mean_reward_per_step"]).all()


def test_stable_baselines3_ppo_runs():
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is in the dev extra")
    import sb3_ppo

    before = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    model = sb3_ppo.main(["--num-envs", "4", "--timesteps", "256"])
    assert model.num_timesteps >= 256
    # the example logs to stdout only: SB3's default logger would leave a folder per run in the temp dir
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == before


def test_compare_runs_draws_a_configuration_over_seeds_as_mean_and_spread(tmp_path):
    import subprocess
    runs = []
    for seed, level in enumerate((0.2, 0.4, 0.6)):  # three seeds' metrics: 12 iterations of 4,096 samples
        run = tmp_path / f"seed_{seed}"
        run.mkdir()
        rows = [f"{i},{4096 * (i + 1)},2048.0,{level + 0.01 * i},50.0" for i in range(12)]
        (run / "metrics.csv").write_text("iteration,samples,samples_per_s,reward,episode_length\n" + "\n".join(rows))
        runs.append(str(run))
    out = tmp_path / "curves.png"
    r = subprocess.run([sys.executable, str(REPO / "examples" / "compare_runs.py"), ",".join(runs), runs[0],
                        "--labels", "three", "one", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    three, one = r.stdout.splitlines()[:2]
    # first 10 iterations: 0.245 + level; last 10: 0.265 + level; over seeds, std 0.2
    assert "first 10 0.445 ± 0.200, last 10 0.465 ± 0.200" in three and "(3 runs)" in three
    assert "first 10 0.245, last 10 0.265" in one and "49152 samples in 0.4 min of iterations" in one
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_compare_runs_refuses_a_group_whose_iterations_differ(tmp_path):
    import subprocess
    for name, batch in (("a", 4096), ("b", 2048)):
        (tmp_path / name).mkdir()
        rows = [f"{i},{batch * (i + 1)},2048.0,0.5,50.0" for i in range(4)]
        (tmp_path / name / "metrics.csv").write_text("iteration,samples,samples_per_s,reward,episode_length\n"
                                                     + "\n".join(rows))
    r = subprocess.run([sys.executable, str(REPO / "examples" / "compare_runs.py"), f"{tmp_path / 'a'},{tmp_path / 'b'}",
                        "--out", str(tmp_path / "c.png")], capture_output=True, text=True)
    assert r.returncode == 1 and "b/metrics.csv: its iterations are not at the samples of" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "c.png").exists()


def test_compare_runs_third_panel_takes_any_metrics_column_and_names_a_missing_one(tmp_path):
    import subprocess
    run = tmp_path / "ant"
    run.mkdir()
    rows = [f"{i},{4096 * (i + 1)},2048.0,0.5,,{-2.0 - 0.1 * i}" for i in range(4)]  # the Ant: no episode ends
    (run / "metrics.csv").write_text("iteration,samples,samples_per_s,reward,episode_length,entropy\n" + "\n".join(rows))
    script = str(REPO / "examples" / "compare_runs.py")
    r = subprocess.run([sys.executable, script, str(run), "--panel", "entropy", "--out", str(tmp_path / "e.png")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"
    r = subprocess.run([sys.executable, script, str(run), "--panel", "approx_kl", "--out", str(tmp_path / "k.png")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "ant/metrics.csv: no column 'approx_kl' (--panel)" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "k.png").exists()
