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
