"""The learner on a device (``run_ppo(..., device=)``, ``pretrain``/``train_transfer``/``primo
pretrain|transfer --device``): the device is checked first, with one clear error where torch sees
no CUDA; checkpoints and exported sets are device-independent (CPU copies), and a checkpoint
whose generator was another device's resumes, with a warning, as a run of its own.

The CUDA tests run only where torch sees a GPU; on the CPU the same code path runs with
device "cpu" (``tests/test_ppo.py``'s exact-resume tests go through it too)."""
import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from imitation.learning.config import PPOConfig
from imitation.learning.pretrain import pretrain
from imitation.learning.ppo import learner_device, physics_device
from primo import cli

TINY = PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, epochs=2, budget=128, checkpoint_every=64)
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="torch sees no CUDA device here")
without_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="torch sees a CUDA device here")


def primo(capsys, *args):
    """``primo ARGS`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def test_devices_are_checked():
    assert learner_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="unknown device 'tpu'; known: cpu, cuda"):
        learner_device("tpu")
    # the native backend's physics runs on the CPU; the warp backend's on the learner's device
    assert physics_device("native", "cuda") == "cpu" and physics_device("warp", "cuda") == "cuda"


@without_cuda
def test_cuda_without_cuda_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(ValueError, match="device 'cuda': torch .* sees no CUDA device"):
        learner_device("cuda")
    code, _, err = primo(capsys, "pretrain", "--character", "ant", "--preset", "fast_ant", "--budget", "64",
                         "--out", tmp_path / "run", "--device", "cuda", "--no-progress")
    assert code == 1 and len(err.strip().splitlines()) == 1 and "sees no CUDA device" in err, err
    assert not (tmp_path / "run").exists()  # refused before anything was built or written
    code, _, err = primo(capsys, "transfer", "--task", "heading", "--from", "humanoid", "--budget", "64",
                         "--out", tmp_path / "transfer", "--device", "cuda", "--no-progress")
    assert code == 1 and "sees no CUDA device" in err, err


def set_generator_device(path, device: str, state: torch.Tensor) -> None:
    """Rewrite a checkpoint as one whose loop generator lived on ``device`` (state ``state``)."""
    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()["primo"])
    tensors = load_file(path)
    tensors["torch_generator"] = state
    save_file(tensors, path, metadata={"primo": json.dumps({**meta, "generator_device": device})})


def test_a_checkpoint_of_another_devices_generator_resumes_with_a_warning(tmp_path):
    """A run checkpointed with its learner on CUDA (a Philox state, 16 bytes) resumes on the CPU:
    the parameters, optimiser and environments continue, the loop's draws from a stream of its
    own (the resume warns that the run is not the one it would have been)."""
    half = dataclasses.replace(TINY, budget=64)
    pretrain("ant", [], half, tmp_path, progress=False)
    before = load_file(tmp_path / "checkpoint.safetensors")
    philox = torch.zeros(16, dtype=torch.uint8)  # what a CUDA generator's get_state() gives
    set_generator_device(tmp_path / "checkpoint.safetensors", "cuda", philox)
    with pytest.warns(UserWarning, match="checkpointed with the learner on 'cuda', resumed on 'cpu'"):
        result = pretrain("ant", [], TINY, tmp_path, resume=True, progress=False)
    assert result["samples"] == 128 and np.isfinite(result["reward"])
    after = load_file(tmp_path / "checkpoint.safetensors")
    assert after["torch_generator"].numel() > 16  # the CPU's own generator state again
    with safe_open(str(tmp_path / "checkpoint.safetensors"), "pt") as f:
        assert "generator_device" not in json.loads(f.metadata()["primo"])  # a CPU run's checkpoint, as before
    assert any(not torch.equal(after[k], before[k]) for k in before if k.startswith("policy.primitive_"))


@needs_cuda
def test_pretraining_on_cuda_resumes_exactly_there_and_on_the_cpu(tmp_path):
    """The learner on CUDA (native physics on the CPU): checkpoints hold CPU tensors; a run
    stopped halfway and resumed on CUDA ends bit for bit as the straight one; resumed on the
    CPU it continues (with a warning), and the set it exports evaluates on the CPU."""
    from imitation.learning.evaluate import load_run

    straight = pretrain("ant", [], TINY, tmp_path / "straight", progress=False, device="cuda")
    assert straight["samples"] == 128 and np.isfinite(straight["reward"])
    with safe_open(str(tmp_path / "straight" / "checkpoint.safetensors"), "pt") as f:
        assert json.loads(f.metadata()["primo"])["generator_device"] == "cuda"
    half = dataclasses.replace(TINY, budget=64)
    pretrain("ant", [], half, tmp_path / "resumed", progress=False, device="cuda")
    pretrain("ant", [], TINY, tmp_path / "resumed", resume=True, progress=False, device="cuda")
    a, b = (load_file(tmp_path / d / "checkpoint.safetensors") for d in ("straight", "resumed"))
    assert a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []
    pretrain("ant", [], half, tmp_path / "moved", progress=False, device="cuda")
    with pytest.warns(UserWarning, match="resumed on 'cpu'"):
        moved = pretrain("ant", [], TINY, tmp_path / "moved", resume=True, progress=False, device="cpu")
    assert moved["samples"] == 128 and np.isfinite(moved["reward"])
    act, _ = load_run(tmp_path / "straight")
    sizes = json.loads((tmp_path / "straight" / "primitives" / "manifest.json").read_text())
    actions = act(np.zeros((2, sizes["state_size"])), np.zeros((2, sizes["goal_size"])))
    assert actions.shape == (2, sizes["action_size"]) and np.isfinite(actions).all()


@needs_cuda
@pytest.mark.parametrize("model", ["moe", "latent"])
def test_other_models_train_on_cuda(tmp_path, model):
    """MOE's draws (multinomial, rows) and the latent model's noise on the device."""
    cfg = dataclasses.replace(TINY, policy=model, policy_options={"k": 4} if model == "moe" else {}, budget=64)
    result = pretrain("ant", [], cfg, tmp_path, progress=False, device="cuda")
    assert result["samples"] == 64 and np.isfinite(result["reward"]) and result["primitives"]


class TorchArrays:
    """An env as one with ``torch_arrays`` would be (the warp backend's torch env logic): the
    wrapped env's numpy arrays as torch tensors (sharing memory), torch actions taken."""

    torch_arrays = True

    def __init__(self, env):
        self.env = env
        for name in ("num_envs", "state_size", "goal_size", "action_size", "diagnostics", "device"):
            setattr(self, name, getattr(env, name))

    def reset(self, seed=None):
        return tuple(map(torch.from_numpy, self.env.reset(seed=seed)))

    def step(self, actions):
        assert torch.is_tensor(actions) and actions.device.type == self.device
        *out, info = self.env.step(actions.numpy())
        info = {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in info.items()}
        return (*map(torch.from_numpy, out), info)

    def snapshot(self):
        return self.env.snapshot()

    def restore(self, arrays, meta):
        self.env.restore(arrays, meta)


def test_the_loop_takes_an_env_of_torch_arrays_and_trains_exactly_as_on_numpy(tmp_path):
    """The PPO loop on an env that gives and takes torch tensors (observations, rewards,
    terminations, reward terms, finished episodes' ids and last observations) trains bit for bit
    as on the same env's numpy arrays, and resumes exactly."""
    from imitation.envs import tasks
    from imitation.learning import policies
    from imitation.learning.normalizers import RunningNorm
    from imitation.learning.ppo import run_ppo

    def run(out, torch_io: bool, cfg=TINY, resume=False):
        short = dataclasses.replace(tasks.get("direction").default_config(), episode_seconds=0.2)  # 6 steps
        env = tasks.make("direction", "ant", cfg.num_envs, cfg.seed, config=short)
        torch.manual_seed(cfg.seed)
        policy = policies.build(cfg.policy, env.state_size, env.goal_size, env.action_size, **cfg.policy_options)
        norms = {k: RunningNorm(n, cfg.obs_clip) for k, n in (("state_norm", env.state_size),
                                                              ("goal_norm", env.goal_size))}
        return run_ppo(TorchArrays(env) if torch_io else env, policy, cfg, out, **norms,
                       meta={"character": "ant", "task": "direction"}, resume=resume, progress=False)

    numpy_run, torch_run = run(tmp_path / "numpy", False), run(tmp_path / "torch", True)
    assert numpy_run["rows"][-1]["episodes"] > 0  # finished episodes crossed as tensors too
    untimed = lambda rows: [{k: v for k, v in r.items() if not k.endswith("per_s")} for r in rows]  # noqa: E731
    assert untimed(torch_run["rows"]) == untimed(numpy_run["rows"])
    run(tmp_path / "resumed", True, dataclasses.replace(TINY, budget=64))
    run(tmp_path / "resumed", True, resume=True)
    a, b, c = (load_file(tmp_path / d / "checkpoint.safetensors") for d in ("numpy", "torch", "resumed"))
    assert a.keys() == b.keys() == c.keys()
    assert [k for k in a if not (torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]))] == []
