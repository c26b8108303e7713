"""The hierarchical model (the supplement's E.4, Table 8): the gating's choice held for a walk
cycle (in the distribution, in the PPO loop and in evaluation), its presets, one primitive per
clip list pre-trained and assembled into a set, and a tiny transfer run over the frozen set."""
import json
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from conftest import REPO
from imitation.envs import tasks
from imitation.learning import held_choice
from imitation.learning import primitive_set as psets
from imitation.learning.checkpoints import prefixed, read_checkpoint
from imitation.learning.config import PPOConfig, load_preset
from imitation.learning.hierarchical import pooled_norm, primitive_clips, pretrain_hierarchical
from imitation.learning.normalizers import RunningNorm
from imitation.learning.policies import HOLD_STEPS, build
from imitation.learning.ppo import run_ppo
from imitation.learning.transfer import evaluate_gating, load_gating, train_transfer

FIXTURES = REPO / "data_fixtures" / "humanoid"
TINY = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "epochs": 2, "checkpoint_every": 64}


def roll(policy, steps, n, done_at=(), seed=0):
    """Samples of ``steps`` steps of ``n`` rows drawn from the policy on fresh random states each
    step (so the gating's preference changes every step), the memory carried as the loop does;
    ``done_at``: (step, row) pairs whose episode ends at that step."""
    gen = torch.Generator().manual_seed(seed)
    memory, samples = policy.initial_memory(n), []
    for t in range(steps):
        with torch.no_grad():
            sample = policy(torch.randn(n, 6, generator=gen) * 3, torch.randn(n, 4, generator=gen) * 3,
                            None, memory).sample(gen)
        samples.append(sample)
        done = torch.zeros(n, dtype=torch.bool)
        for step, row in done_at:
            done[row] |= step == t
        memory = policy.next_memory(memory, sample, done)
    return torch.stack(samples)   # (T, n, A + 2)


def test_the_gating_holds_its_choice_for_the_cycle():
    torch.manual_seed(0)
    policy = build("hierarchical", 6, 4, 3, k=5, hold=4)
    samples = roll(policy, 14, 64, done_at=[(5, 0)])
    choice, decided = samples[..., -2], samples[..., -1]
    expected = torch.zeros(14, 64)
    expected[[0, 4, 8, 12]] = 1.0
    expected[:, 0] = 0.0
    expected[[0, 4, 6, 10], 0] = 1.0   # row 0's episode ends at step 5: a new choice at step 6
    assert torch.equal(decided, expected)
    kept = decided[1:] == 0
    assert torch.equal(choice[1:][kept], choice[:-1][kept])   # no change between decisions
    assert (choice[1:][~kept] != choice[:-1][~kept]).any()    # the gating does choose anew
    assert HOLD_STEPS == 30 and build("hierarchical", 6, 4, 3).hold == 30


def test_log_prob_is_the_choice_where_made_plus_the_primitives_gaussian():
    torch.manual_seed(1)
    policy = build("hierarchical", 6, 4, 3, k=4, hold=3, std=0.3)
    s, g = torch.randn(8, 6), torch.randn(8, 4)
    memory = torch.tensor([[-1.0, 0.0]] * 2 + [[2.0, 1.0]] * 3 + [[1.0, 3.0]] * 3)   # none, held, due
    dist = policy(s, g, None, memory)
    sample = dist.sample(torch.Generator().manual_seed(0))
    action, choice, decided = sample[:, :3], sample[:, 3].long(), sample[:, 4]
    assert decided.tolist() == [1, 1, 0, 0, 0, 1, 1, 1] and (choice[2:5] == 2).all()
    with torch.no_grad():
        means = policy.primitives(s)[torch.arange(8), choice]
        gauss = torch.distributions.Normal(means, 0.3).log_prob(action).sum(-1)
        gate = torch.log_softmax(policy.gate_net(torch.cat([s, g], -1)), -1)[torch.arange(8), choice]
        torch.testing.assert_close(dist.log_prob(sample), gauss + decided * gate)
    # The deterministic action: the most probable primitive where a choice is due, its mean.
    mode = dist.mode()
    assert torch.equal(mode[5:, 3].long(), gate.new_tensor(0).long() + dist.log_weights[5:].argmax(-1))
    assert torch.equal(mode[2:5, 3], torch.full((3,), 2.0))


def test_presets_are_table_8():
    for character in ("biped", "humanoid"):
        pre, transfer = load_preset(f"hierarchical_{character}"), load_preset(f"hierarchical_transfer_{character}")
        for cfg in (pre, transfer):
            assert cfg.policy == "hierarchical" and cfg.policy_options == {"k": 7, "hold": 30}
            assert (cfg.batch_size, cfg.minibatch, cfg.optimizer, cfg.momentum, cfg.value_lr, cfg.clip, cfg.lam) == (
                4096, 256, "sgd", 0.9, 1e-2, 0.02, 0.95)
        assert transfer.policy_lr == 1e-3 and (pre.gamma, transfer.gamma) == (0.95, 0.99)


def test_the_ppo_loop_holds_the_choice_and_counts_environment_steps(tmp_path):
    """Through run_ppo on the heading task: each environment's choice changes only where one is
    made, which is every ``hold`` steps or after an episode ended; samples count env steps."""
    env = tasks.make("heading", "humanoid", 4, 0)
    torch.manual_seed(0)
    policy = build("hierarchical", env.state_size, env.goal_size, env.action_size, k=3, hold=5)
    seen = []
    step = policy.next_memory

    def record(memory, sample, done):
        seen.append((memory.clone(), sample.clone(), torch.as_tensor(done).clone()))
        return step(memory, sample, done)

    policy.next_memory = record
    cfg = PPOConfig(policy="hierarchical", policy_options={"k": 3, "hold": 5}, num_envs=4, steps_per_env=16,
                    minibatch=32, budget=128, seed=0)
    run = run_ppo(env, policy, cfg, tmp_path, state_norm=RunningNorm(env.state_size), goal_norm=RunningNorm(
        env.goal_size), meta={"character": "humanoid", "task": "heading"}, progress=False)
    assert run["samples"] == 128 and len(seen) == 32   # 2 iterations x 16 steps x 4 envs: environment steps
    decided = torch.stack([sample[:, -1] for _, sample, _ in seen])
    assert [r["choices"] for r in run["rows"]] == [int(decided[:16].sum()), int(decided[16:].sum())]   # policy steps
    assert 0 < run["rows"][0]["choices"] < 64
    for memory, sample, done in seen:
        held, age, choice, decided = memory[:, 0], memory[:, 1], sample[:, -2], sample[:, -1]
        due = (held < 0) | (age >= 5)
        assert torch.equal(decided.bool(), due)
        assert torch.equal(choice[~due], held[~due])
    saved = read_checkpoint(tmp_path / "checkpoint.safetensors")[0]["memory"]
    assert torch.equal(saved, step(*seen[-1]))   # the memory goes into the checkpoint


@pytest.fixture(scope="module")
def hierarchical_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("hierarchical")
    config = PPOConfig(policy="hierarchical", policy_options={"k": 7, "hold": 30}, num_envs=4, steps_per_env=16,
                       minibatch=32, budget=64, seed=1)
    clips = primitive_clips(sorted(FIXTURES.glob("*.json")), ["walk", "turn_left_slow.json", "turn_right_fast"])
    result = pretrain_hierarchical("humanoid", clips, config, out, progress=False)
    return out, clips, result


def test_pretraining_trains_one_primitive_per_clip_list_and_assembles_the_set(hierarchical_set):
    out, clips, result = hierarchical_set
    assert [r["clips"] for r in result["primitives"]] == [[str(c[0])] for c in clips]
    assert result["samples"] == 3 * 64   # environment steps, every primitive's
    manifest = psets.read_manifest(out / "primitives")
    assert manifest["policy"] == "hierarchical" and manifest["k"] == 3 and manifest["samples"] == 192
    assert [c["file"] for c in manifest["clips"]] == [str(c[0]) for c in clips]
    set_tensors, _ = psets.load_primitives(out / "primitives")
    set_norm = RunningNorm.from_tensors(set_tensors, "state_norm.")
    policy, _, _ = psets.composed_policy(out / "primitives", 8)
    raw = torch.from_numpy(tasks.make("imitation", "humanoid", 6, 0, clips=[c[0] for c in clips]).reset(seed=0)[0])
    for i in range(3):   # primitive i of the set acts on raw states as its own run's network did
        one, one_norm, one_manifest = psets.composed_policy(out / f"primitive_{i}" / "primitives", 8)
        assert one_manifest["k"] == 1 and one_manifest["clips"][0]["file"] == str(clips[i][0])
        with torch.no_grad():
            torch.testing.assert_close(policy.primitives(set_norm(raw))[:, i], one.primitives(one_norm(raw))[:, 0],
                                       atol=2e-5, rtol=1e-4)
    # The set's normaliser pools every primitive's samples.
    norms = [prefixed(psets.load_primitives(out / f"primitive_{i}" / "primitives")[0], "state_norm.") for i in range(3)]
    mean, var, count = pooled_norm(norms)
    assert count == sum(n["count"] for n in norms)
    torch.testing.assert_close(set_norm.mean, mean) and torch.testing.assert_close(set_norm.var, var)
    # Resumed: the finished primitives are kept, not trained again.
    again = pretrain_hierarchical("humanoid", clips, PPOConfig(policy="hierarchical", policy_options={"k": 7},
                                  num_envs=4, steps_per_env=16, minibatch=32, budget=64, seed=1), out, resume=True,
                                  progress=False)
    assert again["samples"] == 192
    assert load_file(str(out / "primitives" / "primitives.safetensors")).keys() == set_tensors.keys()


def test_primitive_clips_names_an_unknown_clip():
    with pytest.raises(ValueError, match=r"primitive 1: clip 'nope'"):
        primitive_clips(sorted(FIXTURES.glob("*.json")), ["walk", "nope"])
    assert len(primitive_clips(sorted(FIXTURES.glob("*.json")), None)) == 5   # one primitive per clip


def test_transfer_trains_the_gating_over_bit_identical_primitives(hierarchical_set, tmp_path):
    out, _, _ = hierarchical_set
    result = train_transfer("heading", out / "primitives", tmp_path, budget=128, seed=3, overrides=TINY)
    assert result["samples"] == 128 and math.isfinite(result["reward"])
    before = load_file(str(out / "primitives" / "primitives.safetensors"))
    after = prefixed(read_checkpoint(tmp_path / "checkpoint.safetensors")[0], "policy.")
    names = [n for n in before if n.startswith("primitive_")]
    assert len(names) == 8 and all(torch.equal(before[n], after[n]) for n in names)
    env = tasks.make("heading", "humanoid", 2, 0)
    torch.manual_seed(3)
    fresh, _, _ = psets.composed_policy(out / "primitives", env.goal_size)
    assert any(not torch.equal(v, after[n]) for n, v in fresh.state_dict().items() if n.startswith("gate_"))
    # The artifact: a deterministic actor that holds its choice (memory advanced by after_step).
    act, manifest = load_gating(tmp_path / "gating")
    assert manifest["policy"] == "hierarchical" and manifest["k"] == 3
    assert callable(act.after_step)
    state, goal = env.reset(seed=5)
    actions = act(state, goal)
    assert actions.shape == (2, env.action_size) and np.isfinite(actions).all()
    report = evaluate_gating(tmp_path / "gating", episodes=2, num_envs=2)
    assert 0.0 <= report["mean_reward_per_step"] <= 1.0
    json.dumps(report)


def test_primo_transfer_and_compare_take_a_hierarchical_set(hierarchical_set, capsys, tmp_path):
    """The CLI end to end over the set's pretrain run folder: a one-row grid (heading, one seed),
    Table 2's hierarchical column with the paper's figure beside ours."""
    from primo import cli
    out, _, _ = hierarchical_set
    tiny = [x for k, v in TINY.items() if k != "checkpoint_every" for x in ("--override", f"{k}={v}")]
    capsys.readouterr()
    code = cli.main([str(a) for a in ["compare", "--tasks", "heading", "--sets", out, "--seeds", "0", "--budget", "64",
                                      "--out", tmp_path / "cmp", "--no-progress", *tiny, "--episodes", "2",
                                      "--eval-envs", "2"]])
    assert code == 0, capsys.readouterr().err
    rows = (tmp_path / "cmp" / "table2.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].split(",")[:2] + rows[1].split(",")[3:5] == ["heading", "humanoid", "hierarchical", "3"]
    table = (tmp_path / "cmp" / "table2.md").read_text()
    assert "0.681 ± 0.006" in table   # the paper's hierarchical heading (humanoid)


def test_primo_transfer_model_names_the_sets_model(hierarchical_set, capsys, tmp_path):
    from primo import cli
    out, _, _ = hierarchical_set
    tiny = [x for k, v in TINY.items() if k != "checkpoint_every" for x in ("--override", f"{k}={v}")]
    args = ["transfer", "--task", "heading", "--from", out, "--budget", "64", "--out", tmp_path / "run", "--no-progress",
            "--episodes", "1", "--eval-envs", "1", *tiny]
    capsys.readouterr()
    assert cli.main([str(a) for a in args + ["--model", "mcp"]]) == 1
    err = capsys.readouterr().err
    assert "--model mcp: the set" in err and "is of model hierarchical" in err
    assert cli.main([str(a) for a in args + ["--model", "hierarchical"]]) == 0
    assert "hierarchical set" in capsys.readouterr().out


def test_the_service_takes_hierarchical_and_option_critic_sets(hierarchical_set, tmp_path):
    import warnings

    from service_helpers import set_archive

    from service.app import create_app
    from service.config import Settings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # starlette's note on httpx versions
        from fastapi.testclient import TestClient
    out, _, _ = hierarchical_set
    torch.manual_seed(0)
    option_critic = build("option_critic", 196, 392, 28, k=8)   # a set of the humanoid's sizes, untrained
    psets.export_primitives(option_critic, None, {"character": "humanoid", "task": "imitation",
                            "policy": "option_critic", "policy_options": {"k": 8, "termination_cost": 0.01},
                            "state_size": 196, "goal_size": 392, "action_size": 28, "clips": [], "budget": 0},
                            tmp_path / "oc")
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0))) as client:
        for folder, model, k in ((out / "primitives", "hierarchical", 3), (tmp_path / "oc", "option_critic", 8)):
            r = client.post("/v1/primitive-sets", content=set_archive(folder), headers={"Content-Type": "application/gzip"})
            assert r.status_code == 201, r.text
            shown = client.get(f"/v1/primitive-sets/{r.json()['id']}").json()
            assert (shown["model"], shown["k"]) == (model, k)
            r = client.post("/v1/jobs", json={"task": "heading", "primitive_set": shown["id"], "budget": 1000,
                                              "mode": "gating", "overrides": {"num_envs": 8}})
            assert r.status_code == 201, r.text


def test_a_stopped_and_resumed_transfer_equals_a_straight_one(hierarchical_set, tmp_path):
    """The held choices are in the checkpoint: a run stopped at an iteration boundary (mid-cycle)
    and resumed ends bit-identical to one that was not."""
    out, _, _ = hierarchical_set
    straight = train_transfer("heading", out / "primitives", tmp_path / "straight", budget=128, seed=5, overrides=TINY)
    half = train_transfer("heading", out / "primitives", tmp_path / "halves", budget=128, seed=5, overrides=TINY,
                          on_iteration=lambda row: row["samples"] >= 64)
    assert half["stopped"] and half["samples"] == 64 and straight["samples"] == 128
    train_transfer("heading", out / "primitives", tmp_path / "halves", budget=128, seed=5, overrides=TINY, resume=True)
    a = load_file(str(tmp_path / "straight" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "halves" / "checkpoint.safetensors"))
    assert "memory" in a and a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []



def test_the_deterministic_actor_holds_its_choice_and_starts_anew(hierarchical_set):
    from imitation.learning.evaluate import deterministic_actor
    out, _, _ = hierarchical_set
    policy, state_norm, _ = psets.composed_policy(out / "primitives", 8)
    policy.hold = 3
    seen, step = [], policy.next_memory
    policy.next_memory = lambda memory, sample, done: seen.append(sample.clone()) or step(memory, sample, done)
    act = deterministic_actor(policy, state_norm, RunningNorm(8))
    rng = np.random.default_rng(0)
    for t in range(8):
        if t == 5:
            act.reset()   # as evaluate does after resetting the env
        act(rng.normal(size=(16, 196)) * 3, rng.normal(size=(16, 8)) * 3)
        act.after_step(np.zeros(16, dtype=bool))
    decided = torch.stack([x[:, -1] for x in seen])
    choice = torch.stack([x[:, -2] for x in seen])
    assert decided.all(dim=1).tolist() == [True, False, False, True, False, True, False, False]
    assert not decided[[1, 2, 4, 6, 7]].any()
    assert torch.equal(choice[1], choice[0]) and torch.equal(choice[2], choice[0]) and torch.equal(choice[4], choice[3])


def test_primo_eval_plays_one_primitive_and_says_how_for_the_set(hierarchical_set, capsys):
    from primo import cli
    out, clips, _ = hierarchical_set
    capsys.readouterr()
    assert cli.main(["eval", "--primitives", str(out / "primitives"), "--clips", str(clips[0][0])]) == 1
    assert "evaluate one with `primo eval --run RUN/primitive_I" in capsys.readouterr().err
    assert cli.main(["eval", "--run", str(out / "primitive_0"), "--clips", str(clips[0][0]), "--episodes", "2",
                     "--num-envs", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert 0.0 <= report["policy"]["mean_reward_per_step"] <= 1.0 and report["policy"]["episodes"] >= 2
