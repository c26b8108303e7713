"""Transfer training over frozen primitives: request validation, frozen weights, artifacts,
stopping and exact resume. Tiny budgets (4 environments x 16 steps per iteration)."""
import dataclasses
import json

import pytest
import torch
from safetensors.torch import load_file

from conftest import REPO
from imitation.learning.config import PPOConfig
from imitation.learning.pretrain import pretrain
from imitation.learning.transfer import FieldError, evaluate_gating, load_gating, train_transfer, validate_request

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json"]
TINY = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "epochs": 2, "checkpoint_every": 64}


@pytest.fixture(scope="module")
def primitive_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("pretrain")
    config = PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, budget=64, policy_options={"k": 4})
    pretrain("humanoid", CLIPS, config, out, progress=False)
    return out / "primitives"


@pytest.fixture(scope="module")
def gating_run(primitive_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("gating")
    result = train_transfer("heading", primitive_set, out, budget=128, seed=3, overrides=TINY)
    return out, result


@pytest.mark.parametrize("change, field", [
    ({"task": "juggle"}, "task"),
    ({"mode": "everything"}, "mode"),
    ({"budget": 0}, "budget"),
    ({"budget": -5}, "budget"),
    ({"primitive_set": "no/such/set"}, "primitive_set"),
    ({"task": "holdout"}, "primitive_set"),  # the Ant's task over humanoid primitives
    ({"preset": "no_such_preset"}, "preset"),
    ({"overrides": {"learning_rate": 1e-3}}, "overrides.learning_rate"),
    ({"overrides": {"policy": "scratch"}}, "overrides.policy"),
    ({"overrides": {"num_envs": "many"}}, "overrides.num_envs"),
    ({"overrides": {"num_envs": 0}}, "overrides.num_envs"),
])
def test_bad_requests_name_their_field(primitive_set, change, field):
    request = {"task": "heading", "primitive_set": primitive_set, "mode": "gating", "budget": 100,
               "preset": "fast_transfer", "overrides": {}, **change}
    with pytest.raises(FieldError) as e:
        validate_request(**request)
    assert e.value.field == field and str(e.value).startswith(field)


def test_a_good_request_returns_the_sets_manifest(primitive_set):
    manifest = validate_request("heading", primitive_set, "gating", 100, "mcp_transfer_humanoid", {"num_envs": 8})
    assert manifest["character"] == "humanoid" and manifest["k"] == 4


def test_gating_only_leaves_the_primitives_bit_identical(primitive_set, gating_run):
    out, result = gating_run
    assert result["samples"] == 128 and not result["stopped"]
    before = load_file(str(primitive_set / "primitives.safetensors"))
    after = {k[7:]: v for k, v in load_file(str(out / "checkpoint.safetensors")).items() if k.startswith("policy.")}
    names = [k for k in before if k.startswith("primitive_")]
    assert names and all(torch.equal(before[k], after[k]) for k in names)
    checkpoint = load_file(str(out / "checkpoint.safetensors"))
    assert torch.equal(checkpoint["state_norm.mean"], before["state_norm.mean"])  # the set's scaling, kept
    artifact = out / "gating"
    manifest = json.loads((artifact / "manifest.json").read_text())
    assert manifest["task"] == "heading" and manifest["goal_size"] == 2 and manifest["files"]["primitives"] is None
    assert not (artifact / "primitives.safetensors").exists()
    gating = load_file(str(artifact / "gating.safetensors"))
    assert {k.split(".")[0] for k in gating} == {"gate_state", "gate_goal", "gate_out", "goal_norm"}
    assert gating["gate_goal.0.weight"].shape == (512, 2)


def test_gating_and_primitives_mode_tunes_the_primitives(primitive_set, tmp_path):
    result = train_transfer("heading", primitive_set, tmp_path, mode="gating+primitives", budget=64, overrides=TINY)
    before = load_file(str(primitive_set / "primitives.safetensors"))
    tuned = load_file(str(tmp_path / "gating" / "primitives.safetensors"))
    assert result["artifact"] and not torch.equal(before["primitive_hidden"], tuned["primitive_hidden"])
    act, manifest = load_gating(tmp_path / "gating", primitive_set="nowhere")  # its own primitives
    assert manifest["mode"] == "gating+primitives"


def test_artifact_loads_and_evaluates(primitive_set, gating_run, tmp_path):
    out, _ = gating_run
    report = evaluate_gating(out / "gating", episodes=2, num_envs=2, random_baseline=True)
    for r in (report, report["random"]):   # falls are whole episodes (the CLI test below checks the figures)
        assert r["episodes"] >= 2 and r["fall_rate"] * r["episodes"] == pytest.approx(round(r["fall_rate"] * r["episodes"]))
    assert report["mean_reward_per_step"] != report["random"]["mean_reward_per_step"]   # not random actions
    other = tmp_path / "other_set"
    other.mkdir()
    for f in ("manifest.json", "primitives.safetensors"):
        (other / f).write_bytes((primitive_set / f).read_bytes())
    tensors = load_file(str(other / "primitives.safetensors"))
    tensors["primitive_hidden"] += 1
    from safetensors.torch import save_file
    save_file(tensors, str(other / "primitives.safetensors"))
    with pytest.raises(ValueError, match="not the primitive set"):
        load_gating(out / "gating", primitive_set=other)


def test_stop_then_resume_equals_a_straight_run(primitive_set, gating_run, tmp_path):
    straight, _ = gating_run
    seen = []

    def stop_after_first(row):
        seen.append(row)
        return True

    result = train_transfer("heading", primitive_set, tmp_path, budget=128, seed=3, overrides=TINY,
                            on_iteration=stop_after_first)
    assert result["stopped"] and result["artifact"] is None and result["samples"] == 64
    assert set(seen[0]) >= {"iteration", "samples", "budget", "reward", "episode_length", "samples_per_s", "eta_s"}
    assert seen[0]["budget"] == 128
    result = train_transfer("heading", primitive_set, tmp_path, budget=128, seed=3, overrides=TINY, resume=True)
    assert result["samples"] == 128 and result["artifact"]
    a, b = load_file(str(straight / "checkpoint.safetensors")), load_file(str(tmp_path / "checkpoint.safetensors"))
    assert [k for k in a if not torch.equal(a[k], b[k])] == []
    with pytest.raises(ValueError, match="mode"):
        train_transfer("heading", primitive_set, tmp_path, mode="gating+primitives", budget=192, seed=3,
                       overrides=TINY, resume=True)


def test_transfer_config_overrides_apply(primitive_set):
    from imitation.learning.transfer_request import transfer_config
    cfg = transfer_config("mcp_transfer_humanoid", {"num_envs": 8, "policy_lr": 1e-4, "epochs": 2.0}, 1000, 7, {"k": 4})
    assert (cfg.num_envs, cfg.policy_lr, cfg.epochs, cfg.gamma, cfg.seed, cfg.budget) == (8, 1e-4, 2, 0.99, 7, 1000)
    assert cfg.policy_options == {"k": 4}
    preset = dataclasses.asdict(transfer_config("mcp_transfer_humanoid", None, 1000, 7, {"k": 4}))   # what is not overridden stays
    assert {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("num_envs", "policy_lr", "epochs")} == \
        {k: v for k, v in preset.items() if k not in ("num_envs", "policy_lr", "epochs")}
    assert (preset["num_envs"], preset["policy_lr"]) != (8, 1e-4)


def test_holdout_reports_its_reward_in_the_unit_range(tmp_path):
    """The Ant trains on Ant-v3's reward; jobs and evaluations report the normalised figure."""
    pre = tmp_path / "ant"
    pretrain("ant", [], PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, budget=64, policy_options={"k": 4}),
          pre, progress=False)
    rows = []
    result = train_transfer("holdout", pre / "primitives", tmp_path / "holdout", budget=64, overrides=TINY,
                            on_iteration=lambda row: rows.append(row))
    assert rows[0]["reward"] == rows[0]["normalized_reward"] != rows[0]["training_reward"]
    assert result["reward"] == rows[-1]["normalized_reward"]   # the normalised figure, not Ant-v3's
    report = evaluate_gating(result["artifact"], episodes=2, num_envs=2)
    assert report["mean_reward_per_step"] == report["diagnostics"]["normalized_reward"]
    assert report["training_reward_per_step"] != report["mean_reward_per_step"]


def test_cli_eval_of_a_gating_artifact_equals_evaluate_gating(primitive_set, gating_run):
    import subprocess
    import sys

    def primo(*args):
        r = subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True,
                           cwd=REPO, timeout=300)
        assert "Traceback" not in r.stderr, r.stderr
        return r

    out, _ = gating_run
    r = primo("eval", "--gating", out / "gating", "--primitive-set", primitive_set, "--task", "heading",
              "--episodes", "2", "--num-envs", "2", "--seed", "1", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    expected = evaluate_gating(out / "gating", episodes=2, num_envs=2, seed=1, primitive_set=primitive_set,
                               random_baseline=True)
    assert report["random"] == expected.pop("random") and report["policy"] == expected
    for args, message in [(["--task", "carry"], "is for the heading task"),
                          (["--clips", CLIPS[0]], "--clips and --per-clip are for imitation"),
                          (["--character", "biped"], "not the biped")]:
        r = primo("eval", "--gating", out / "gating", "--primitive-set", primitive_set, *args)
        assert r.returncode != 0 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = primo("eval", "--primitives", primitive_set, "--primitive-set", primitive_set)
    assert r.returncode != 0 and "--primitive-set goes with --gating" in r.stderr
