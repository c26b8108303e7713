"""PPO pre-training: GAE, presets, the trainer's outputs, exact resume, primitive sets, the CLI.

Tiny budgets (4 environments x 16 steps per iteration) keep this file fast."""
import csv
import dataclasses
import json
import platform
import signal
import subprocess
import sys
import time

import mujoco
import pytest
import torch

from conftest import REPO
from imitation.learning import policies
from imitation.learning.advantages import gae
from imitation.learning.config import PPOConfig, load_preset, load_preset_file, preset_from_argument
from imitation.learning.normalizers import RunningNorm
from imitation.learning.pretrain import pretrain
from imitation.learning.primitive_set import export_primitives, load_primitives
from motion.formats import content_sha256

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json", REPO / "data_fixtures" / "humanoid" / "turn_left_fast.json"]
TINY = PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, epochs=2, budget=128, checkpoint_every=64)


def reference_gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    """The slow, obvious loop: per environment, walk back; an episode's end stops the sum."""
    T, N = rewards.shape
    adv = torch.zeros(T, N, dtype=torch.float64)
    for n in range(N):
        running = 0.0
        for t in reversed(range(T)):
            if terminated[t, n]:
                delta, running = rewards[t, n] - values[t, n], 0.0
            elif truncated[t, n]:
                delta, running = rewards[t, n] + gamma * next_values[t, n] - values[t, n], 0.0
            else:
                delta = rewards[t, n] + gamma * next_values[t, n] - values[t, n]
            running = delta + gamma * lam * running
            adv[t, n] = running
    return adv, adv + values


@pytest.mark.parametrize("case", ["none", "terminated", "truncated", "mixed"])
def test_gae_matches_reference_loop(case):
    g = torch.Generator().manual_seed(1)
    T, N = 12, 5
    r, v, nv = (torch.rand(T, N, generator=g, dtype=torch.float64) for _ in range(3))
    term = torch.zeros(T, N, dtype=torch.bool)
    trunc = torch.zeros(T, N, dtype=torch.bool)
    if case in ("terminated", "mixed"):
        term[3, 0] = term[7, 2] = term[T - 1, 4] = True
    if case in ("truncated", "mixed"):
        trunc[5, 1] = trunc[2, 2] = trunc[T - 1, 3] = True
    adv, ret = gae(r, v, nv, term, term | trunc, 0.95, 0.9)
    ref_adv, ref_ret = reference_gae(r, v, nv, term, trunc, 0.95, 0.9)
    torch.testing.assert_close(adv, ref_adv)
    torch.testing.assert_close(ret, ref_ret)
    if case == "terminated":  # no bootstrap at a fall: the advantage is r - V there
        assert adv[3, 0] == pytest.approx((r[3, 0] - v[3, 0]).item())
    if case == "truncated":  # bootstrap with the final observation's value, nothing after it
        assert adv[5, 1] == pytest.approx((r[5, 1] + 0.95 * nv[5, 1] - v[5, 1]).item())


def test_running_norm_matches_batch_statistics():
    x = torch.randn(300, 7, dtype=torch.float64) * 3 + 2
    norm = RunningNorm(7)
    for chunk in x.split(64):
        norm.update(chunk)
    torch.testing.assert_close(norm.mean, x.mean(0))
    torch.testing.assert_close(norm.var, x.var(0, unbiased=False))


def test_presets_load_and_unknown_key_errors(tmp_path):
    mcp = load_preset("mcp_humanoid")
    assert (mcp.batch_size, mcp.minibatch, mcp.optimizer, mcp.momentum) == (4096, 256, "sgd", 0.9)
    # Table 5's humanoid column: 1e-5 (2e-5 is the biped's); every preset's numbers: test_models.py
    assert (mcp.gamma, mcp.lam, mcp.clip, mcp.policy_lr, mcp.value_lr) == (0.95, 0.95, 0.02, 1e-5, 1e-2)
    assert mcp.policy == "mcp" and mcp.policy_options == {"k": 8}
    assert load_preset("scratch_humanoid").policy == "scratch"
    fast = load_preset("fast")
    assert (fast.optimizer, fast.clip, fast.policy_lr, fast.minibatch, fast.epochs) == ("adam", 0.2, 3e-4, 512, 4)
    bad = tmp_path / "bad.toml"
    bad.write_text('policy = "mcp"\nlearning_rate = 1e-3\n')
    with pytest.raises(ValueError, match="learning_rate"):
        load_preset_file(bad)
    with pytest.raises(ValueError, match="learning_rate"):
        preset_from_argument(str(bad))
    with pytest.raises(ValueError, match="unknown preset"):
        load_preset("no_such_preset")


@pytest.mark.parametrize("name", ["/etc/passwd", "../presets/fast", "fast.toml", "presets/fast", "", "fast/"])
def test_load_preset_takes_names_never_paths(name, tmp_path):
    """A preset name never reaches the filesystem: paths, even to a valid preset, are refused."""
    with pytest.raises(ValueError, match="unknown preset"):
        load_preset(name)
    good = tmp_path / "mine.toml"
    good.write_text('policy = "mcp"\n')
    with pytest.raises(ValueError, match="unknown preset"):
        load_preset(str(good))
    assert preset_from_argument(str(good)).policy == "mcp"   # the CLI may read a file of the user's


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = pretrain("humanoid", CLIPS, TINY, out, progress=False)
    return out, result


def test_train_writes_metrics_curve_checkpoint_and_primitives(tiny_run):
    out, result = tiny_run
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["samples"]) for r in rows] == [64, 128]
    for column in ("samples_per_s", "reward", "episode_length", "r_pose", "r_vel", "r_end", "r_com",
                   "policy_loss", "value_loss"):
        assert column in rows[0]
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "checkpoint.safetensors").exists()
    manifest = json.loads((out / "primitives" / "manifest.json").read_text())
    assert manifest["character"] == "humanoid" and manifest["k"] == 8 and manifest["normaliser"]
    assert (manifest["state_size"], manifest["action_size"]) == (196, 28)
    assert [c["file"] for c in manifest["clips"]] == [str(c) for c in CLIPS] and manifest["budget"] == 128
    assert [c["content_sha256"] for c in manifest["clips"]] == [content_sha256(c) for c in CLIPS]
    assert len(set(c["content_sha256"] for c in manifest["clips"])) == 2   # two clips, two hashes
    assert manifest["versions"]["mujoco"] == mujoco.__version__ and manifest["versions"]["torch"] == torch.__version__
    assert manifest["versions"]["python"] == platform.python_version()
    assert result["samples"] == 128
    with pytest.raises(ValueError, match="--resume"):  # a run folder is not overwritten by accident
        pretrain("humanoid", CLIPS, TINY, out, progress=False)


def test_resume_is_exact(tiny_run, tmp_path):
    from safetensors.torch import load_file
    out, _ = tiny_run
    pretrain("humanoid", CLIPS, dataclasses.replace(TINY, budget=64), tmp_path, progress=False)
    pretrain("humanoid", CLIPS, TINY, tmp_path, resume=True, progress=False)
    straight, resumed = load_file(out / "checkpoint.safetensors"), load_file(tmp_path / "checkpoint.safetensors")
    assert straight.keys() == resumed.keys()
    differ = [k for k in straight if not torch.equal(straight[k], resumed[k])]
    assert differ == []
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert [int(r["samples"]) for r in rows] == [64, 128]


def test_primitive_set_round_trip_and_mismatches(tmp_path):
    torch.manual_seed(0)
    policy = policies.build("mcp", 196, 392, 28, k=4)
    norm = RunningNorm(196)
    norm.update(torch.randn(10, 196))
    info = {"character": "humanoid", "state_size": 196, "goal_size": 392, "action_size": 28, "clips": [],
            "budget": 1, "final_metrics": {"reward": float("nan")}}
    export_primitives(policy, norm, info, tmp_path)
    tensors, manifest = load_primitives(tmp_path, character="humanoid", state_size=196, action_size=28)
    assert manifest["k"] == 4
    for name, p in policy.named_parameters():
        if name.startswith("primitive_"):
            assert torch.equal(tensors[name], p.detach())
        else:
            assert name not in tensors
    assert torch.equal(tensors["state_norm.mean"], norm.mean)
    for field, kwargs in (("character", {"character": "biped"}), ("state_size", {"state_size": 105}),
                          ("action_size", {"action_size": 17})):
        with pytest.raises(ValueError, match=field):
            load_primitives(tmp_path / "manifest.json", **kwargs)
    with pytest.raises(ValueError, match="primitive_"):
        export_primitives(policies.build("scratch", 196, 392, 28), norm, info, tmp_path / "scratch")


def primo(*args):
    r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO)
    assert "Traceback" not in r.stderr, r.stderr
    return r


def test_cli_pretrain_tiny_budget_and_bad_preset(tmp_path):
    preset = tmp_path / "tiny.toml"
    preset.write_text('policy = "mcp"\nsteps_per_env = 16\nminibatch = 32\n[policy_options]\nk = 4\n')
    out = tmp_path / "run"
    r = primo("pretrain", "--clips", CLIPS[0].parent, "--preset", preset, "--budget", "64", "--num-envs", "4",
              "--out", out, "--no-progress", "--licence", "CC BY-NC 4.0 (a test's terms)")
    assert r.returncode == 0, r.stderr
    assert "trained 64 samples" in r.stdout and (out / "primitives" / "primitives.safetensors").exists()
    assert json.loads((out / "primitives" / "manifest.json").read_text())["licence"] == "CC BY-NC 4.0 (a test's terms)"
    r = primo("pretrain", "--clips", CLIPS[0], "--licence", " ", "--out", tmp_path / "no_terms")
    assert r.returncode == 1 and "--licence" in r.stderr and not (tmp_path / "no_terms").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("epochz = 3\n")
    r = primo("pretrain", "--clips", CLIPS[0], "--preset", bad, "--out", tmp_path / "bad_run")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "epochz" in r.stderr
    help_text = primo("pretrain", "--help").stdout
    for flag in ("--character", "--clips", "--preset", "--budget", "--out", "--seed", "--resume", "--num-envs"):
        assert flag in help_text


def test_ctrl_c_checkpoints_the_last_iteration_and_resume_is_exact(tiny_run, tmp_path, monkeypatch):
    from safetensors.torch import load_file
    from imitation.envs.imitation_env import ImitationEnv
    out, _ = tiny_run
    step, calls = ImitationEnv.step, []

    def interrupted(self, actions):
        calls.append(1)
        if len(calls) == 20:  # in the second iteration's rollout
            raise KeyboardInterrupt
        return step(self, actions)

    monkeypatch.setattr(ImitationEnv, "step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pretrain("humanoid", CLIPS, dataclasses.replace(TINY, checkpoint_every=10 ** 6), tmp_path, progress=False)
    monkeypatch.setattr(ImitationEnv, "step", step)
    pretrain("humanoid", CLIPS, TINY, tmp_path, resume=True, progress=False)
    straight, resumed = load_file(out / "checkpoint.safetensors"), load_file(tmp_path / "checkpoint.safetensors")
    assert [k for k in straight if not torch.equal(straight[k], resumed[k])] == []


def test_divergence_stops_training_with_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(policies.ActionDistribution, "log_prob",
                        lambda self, action: torch.full(action.shape[:1], float("nan")))
    with pytest.raises(FloatingPointError, match="diverged at iteration 1"):
        pretrain("humanoid", CLIPS, TINY, tmp_path / "run", progress=False)


def test_primitive_log_std_is_bounded():
    policy = policies.build("mcp", 196, 392, 28, k=2)
    with torch.no_grad():
        policy.primitive_heads_bias[:, 28:] = -50.0
    _, variance = policy.primitives(torch.zeros(1, 196))
    assert variance.min().item() == pytest.approx(float(torch.exp(torch.tensor(2 * policies.LOG_STD_MIN))), rel=1e-5)


def test_eval_reports_policy_and_random(tiny_run):
    out, _ = tiny_run
    r = subprocess.run([sys.executable, "-m", "primo", "eval", "--run", str(out), "--clips", *map(str, CLIPS),
                        "--episodes", "4", "--num-envs", "4", "--json"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    for name in ("policy", "random"):
        assert set(report[name]) >= {"mean_reward_per_step", "mean_episode_length", "fall_rate", "terms"}
        episodes = report[name]["episodes"]   # fall_rate counts whole episodes: falls / episodes
        assert episodes >= 4 and report[name]["fall_rate"] * episodes == pytest.approx(round(report[name]["fall_rate"] * episodes))
        assert set(report[name]["terms"]) == {"pose", "vel", "end", "com"}
    r = subprocess.run([sys.executable, "-m", "primo", "eval", "--run", str(out), "--character", "trex",
                        "--clips", *map(str, CLIPS)], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 1 and "trained on the humanoid" in r.stderr and "Traceback" not in r.stderr


def test_eval_of_a_primitive_set_equals_eval_of_its_run(tiny_run):
    """A set's primitives under its pre-training gating are the run's final policy: same figures."""
    out, _ = tiny_run
    base = [sys.executable, "-m", "primo", "eval", "--clips", *map(str, CLIPS), "--episodes", "4",
            "--num-envs", "4", "--json"]
    by_run = subprocess.run(base + ["--run", str(out)], capture_output=True, text=True, cwd=REPO)
    by_set = subprocess.run(base + ["--primitives", str(out / "primitives")], capture_output=True, text=True, cwd=REPO)
    assert by_run.returncode == 0 and by_set.returncode == 0, by_set.stderr
    assert json.loads(by_set.stdout)["policy"] == json.loads(by_run.stdout)["policy"]
    r = subprocess.run(base + ["--primitives", "no_such_set"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 1 and "not a primitive set folder" in r.stderr and "Traceback" not in r.stderr


def test_a_set_without_pretraining_gating_cannot_be_evaluated(tmp_path):
    from imitation.learning.evaluate import load_primitive_set
    policy = policies.build("mcp", 196, 392, 28, k=2)
    info = {"character": "humanoid", "state_size": 196, "goal_size": 392, "action_size": 28, "clips": [], "budget": 1}
    export_primitives(policy, RunningNorm(196), info, tmp_path)
    with pytest.raises(ValueError, match="no pre-training gating"):
        load_primitive_set(tmp_path)


def tensorboard_steps(folder) -> dict[str, list[int]]:
    """Each scalar tag of the event files in ``folder`` with the steps it was logged at."""
    import struct
    from tensorboardX.proto.event_pb2 import Event
    steps = {}
    for f in folder.iterdir():
        data, at = f.read_bytes(), 0
        while at < len(data):  # TFRecord: length (8), its CRC (4), the record, its CRC (4)
            (n,) = struct.unpack("<Q", data[at:at + 8])
            event = Event.FromString(data[at + 12:at + 12 + n])
            at += 16 + n
            for v in event.summary.value:
                steps.setdefault(v.tag, []).append(event.step)
    return steps


def test_tensorboard_logs_every_iteration(tiny_run):
    out, _ = tiny_run
    steps = tensorboard_steps(out / "tensorboard")
    assert steps["reward/reward"] == [64, 128] and "reward/r_pose" in steps and "loss/approx_kl" in steps
    assert "loss/minibatches" in steps


def test_tensorboard_keeps_a_task_s_diagnostics_apart(tmp_path):
    from imitation.learning.runlog import TensorBoard
    board = TensorBoard(tmp_path, [])
    board.add({"iteration": 1, "samples": 64, "reward": 2.0, "r_forward": 1.0, "normalized_reward": 0.7,
               "approx_kl": 0.01, "samples_per_s": 5.0})
    board.close()
    assert set(tensorboard_steps(tmp_path)) == {"reward/reward", "reward/r_forward", "task/normalized_reward",
                                               "loss/approx_kl", "speed/samples_per_s"}


def test_the_ant_pretrains_on_the_direction_task_and_resumes_exactly(tmp_path):
    from safetensors.torch import load_file
    result = pretrain("ant", [], TINY, tmp_path / "straight", progress=False)
    manifest = json.loads((tmp_path / "straight" / "primitives" / "manifest.json").read_text())
    assert (manifest["character"], manifest["task"], manifest["goal_size"], manifest["action_size"]) == ("ant", "direction", 2, 8)
    rows = list(csv.DictReader(open(tmp_path / "straight" / "metrics.csv")))
    assert "r_forward" in rows[0] and "r_pose" not in rows[0] and result["samples"] == 128
    pretrain("ant", [], dataclasses.replace(TINY, budget=64), tmp_path / "resumed", progress=False)
    pretrain("ant", [], TINY, tmp_path / "resumed", resume=True, progress=False)
    a, b = (load_file(tmp_path / d / "checkpoint.safetensors") for d in ("straight", "resumed"))
    assert [k for k in a if not torch.equal(a[k], b[k])] == []
    with pytest.raises(ValueError, match="takes no clips"):
        pretrain("ant", CLIPS, TINY, tmp_path / "with_clips", progress=False)
    r = primo("eval", "--primitives", tmp_path / "straight" / "primitives", "--episodes", "2", "--num-envs", "2", "--json")
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)["policy"]["terms"]) >= {"forward", "healthy", "ctrl_cost", "contact_cost"}



def test_target_kl_ends_the_update_after_an_epoch(tmp_path):
    fast = dataclasses.replace(TINY, optimizer="adam", policy_lr=3e-4)
    per_epoch = len(range(0, fast.batch_size, fast.minibatch))
    pretrain("ant", [], fast, tmp_path / "plain", progress=False)
    assert [int(r["minibatches"]) for r in csv.DictReader(open(tmp_path / "plain" / "metrics.csv"))] == \
        [per_epoch * fast.epochs] * 2
    # After one epoch of Adam steps the policy is surely more than 1e-9 (approximate KL) away.
    pretrain("ant", [], dataclasses.replace(fast, target_kl=1e-9), tmp_path / "stop", progress=False)
    assert [int(r["minibatches"]) for r in csv.DictReader(open(tmp_path / "stop" / "metrics.csv"))] == [per_epoch] * 2


def test_resuming_a_run_whose_metrics_have_other_columns(tmp_path):
    """A run resumed by another version of primo: its rows so far have columns the new ones lack."""
    out = tmp_path / "run"
    pretrain("ant", [], dataclasses.replace(TINY, budget=64), out, progress=False)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    for row in rows:
        row["r_old_term"] = row.pop("r_forward")
    with open(out / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader(), w.writerows(rows)
    pretrain("ant", [], TINY, out, resume=True, progress=False)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["samples"]) for r in rows] == [64, 128]
    assert rows[0]["r_old_term"] and not rows[1]["r_old_term"] and rows[1]["r_forward"] and not rows[0]["r_forward"]
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("signum, rc, said", [(signal.SIGINT, 130, "interrupted"),
                                              (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_a_background_pretrain_stops_on_sigint_or_sigterm_with_its_checkpoint(tmp_path, signum, rc, said):
    """`primo pretrain ... &` in a script inherits an ignored SIGINT, and schedulers stop jobs with
    SIGTERM: either stops the run at an iteration's end with the checkpoint written, and it resumes."""
    preset = tmp_path / "tiny.toml"
    preset.write_text("num_envs = 4\nsteps_per_env = 16\nminibatch = 32\nepochs = 1\ncheckpoint_every = 64\n")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "primo", "pretrain", "--character", "humanoid", "--clips", *map(str, CLIPS),
           "--preset", str(preset), "--out", str(out), "--no-progress"]
    ignore_sigint = lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job
    proc = subprocess.Popen([*cmd, "--budget", "1G"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=ignore_sigint)
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.safetensors").exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() else "slow"
            time.sleep(0.2)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == rc, stderr
    assert stderr.strip() == f"primo pretrain: {said}"
    samples = int(list(csv.DictReader(open(out / "metrics.csv")))[-1]["samples"])
    assert samples >= 64 and samples % 64 == 0  # an iteration's end
    r = subprocess.run([*cmd, "--budget", str(samples + 64), "--resume", "--json"], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["samples"] == samples + 64
