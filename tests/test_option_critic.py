"""The option-critic (the supplement's E.5, Table 9): an option acts until its termination fires,
the termination cost enters the termination gradient (and only it), its presets, and a tiny
pre-training and transfer run (a new Q_Omega over options that stay bit-identical)."""
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from conftest import REPO
from imitation.envs import tasks
from imitation.learning import primitive_set as psets
from imitation.learning.checkpoints import prefixed, read_checkpoint
from imitation.learning.config import PPOConfig, load_preset
from imitation.learning.option_critic import option_critic_losses
from imitation.learning.policies import build
from imitation.learning.pretrain import pretrain
from imitation.learning.transfer import evaluate_gating, load_gating, train_transfer

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json"]
TINY = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "checkpoint_every": 64}


def test_an_option_acts_until_its_termination_fires():
    torch.manual_seed(0)
    policy = build("option_critic", 6, 4, 3, k=4)
    gen = torch.Generator().manual_seed(1)
    memory, decided_at, betas = policy.initial_memory(256), [], []
    for t in range(40):
        s, g = torch.randn(256, 6, generator=gen), torch.randn(256, 4, generator=gen)
        with torch.no_grad():
            dist = policy(s, g, None, memory)
            sample = dist.sample(gen)
        held, choice, decided = memory[:, 0], sample[:, -2], sample[:, -1].bool()
        if t == 0:
            assert decided.all()   # an episode's start: nothing held
        else:
            assert torch.equal(choice[~decided], held[~decided])   # kept until it terminates
            betas.append(policy.options(s)[2].gather(1, held.long().unsqueeze(-1))[:, 0])
            decided_at.append(decided)
        memory = policy.next_memory(memory, sample, torch.zeros(256, dtype=torch.bool))
    # Terminations fire with probability beta_w(s) of the held option (here about 0.5 at init).
    fired, beta = torch.stack(decided_at).float().mean(), torch.stack(betas).mean()
    assert abs(fired - beta) < 0.02 and 0.2 < beta < 0.8
    # beta near 0: the first option acts throughout; near 1: a choice every step.
    for bias, always in ((-30.0, False), (30.0, True)):
        policy.primitive_term_bias.data.fill_(bias)
        memory = torch.tensor([[2.0, 5.0]]).repeat(64, 1)
        with torch.no_grad():
            sample = policy(torch.randn(64, 6), torch.randn(64, 4), None, memory).sample(gen)
        assert bool(sample[:, -1].bool().all()) == always and (always or bool((sample[:, -2] == 2).all()))


def batch(policy, n=32, seed=0):
    gen = torch.Generator().manual_seed(seed)
    sample = torch.cat([torch.randn(n, 3, generator=gen), torch.randint(0, policy.k, (n, 1), generator=gen).float(),
                        torch.ones(n, 1)], -1)
    return {"state": torch.randn(n, 6, generator=gen), "goal": torch.randn(n, 4, generator=gen), "sample": sample,
            "reward": torch.rand(n, generator=gen), "terminated": torch.rand(n, generator=gen) < 0.2,
            "next_state": torch.randn(n, 6, generator=gen), "next_goal": torch.randn(n, 4, generator=gen)}


def grads(policy, b, cost):
    policy.termination_cost = cost
    policy.zero_grad()
    pg, critic, _ = option_critic_losses(policy, b, 0.95)
    (pg + critic).backward()
    return pg.detach(), {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}


def test_the_termination_cost_changes_the_termination_gradient_only():
    torch.manual_seed(2)
    policy = build("option_critic", 6, 4, 3, k=4, termination_cost=0.01)
    b = batch(policy)
    pg0, g0 = grads(policy, b, 0.0)
    pg1, g1 = grads(policy, b, 0.01)
    option = b["sample"][:, -2].long()
    with torch.no_grad():
        beta = policy.options(b["next_state"])[2][torch.arange(32), option]
    alive = (~b["terminated"]).float()
    # The cost adds xi * beta_w(s') to the termination loss where no fall ended the episode.
    torch.testing.assert_close(pg1 - pg0, 0.01 * (beta * alive).mean())
    assert not torch.equal(g1["primitive_term"], g0["primitive_term"])
    assert not torch.equal(g1["primitive_term_bias"], g0["primitive_term_bias"])
    for name in ("primitive_heads", "primitive_heads_bias", "gate_q.1.weight"):   # pi_w and Q_Omega: untouched
        assert torch.equal(g1[name], g0[name]), name
    # A larger cost makes ending an option costlier: the termination bias' gradient grows by xi * beta'(.).
    torch.testing.assert_close(g1["primitive_term_bias"] - g0["primitive_term_bias"],
                               0.01 * torch.stack([((option == w) * alive * beta * (1 - beta)).sum() / 32
                                                   for w in range(4)]))


def test_the_critic_learns_the_option_value_upon_arrival():
    torch.manual_seed(3)
    policy = build("option_critic", 6, 4, 3, k=4)
    b = batch(policy, seed=4)
    option, rows = b["sample"][:, -2].long(), torch.arange(32)
    with torch.no_grad():
        _, critic, _ = option_critic_losses(policy, b, 0.9)
        beta = policy.options(b["next_state"])[2][rows, option]
        q_next = policy.q(b["next_state"], b["next_goal"])
        u = (1 - beta) * q_next[rows, option] + beta * q_next.max(-1).values
        target = b["reward"] + 0.9 * (~b["terminated"]).float() * u
        q = policy.q(b["state"], b["goal"])[rows, option]
    torch.testing.assert_close(critic, 0.5 * ((q - target) ** 2).mean())


@pytest.mark.parametrize("character", ["biped", "humanoid", "trex"])
def test_presets_are_table_9(character):
    step = 1e-6 if character == "trex" else 2.5e-6
    for name, gamma in ((f"option_critic_{character}", 0.95), (f"option_critic_transfer_{character}", 0.99)):
        cfg = load_preset(name)
        assert cfg.policy == "option_critic" and cfg.policy_options == {"k": 8, "termination_cost": 0.01}
        assert (cfg.batch_size, cfg.minibatch, cfg.optimizer, cfg.momentum) == (256, 256, "sgd", 0.9)
        assert (cfg.policy_lr, cfg.value_lr, cfg.gamma) == (step, 1e-2, gamma)


@pytest.fixture(scope="module")
def option_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("option_critic")
    config = PPOConfig(policy="option_critic", policy_options={"k": 4, "termination_cost": 0.01}, num_envs=4,
                       steps_per_env=16, minibatch=32, budget=128, seed=1, policy_lr=1e-4)
    result = pretrain("humanoid", CLIPS, config, out, progress=False)
    return out, result


def test_pretraining_trains_options_and_critic_end_to_end(option_set):
    out, result = option_set
    assert result["samples"] == 128 and math.isfinite(result["policy_loss"]) and math.isfinite(result["value_loss"])
    manifest = psets.read_manifest(out / "primitives")
    assert manifest["policy"] == "option_critic" and manifest["k"] == 4
    tensors = load_file(str(out / "primitives" / "primitives.safetensors"))
    assert {"primitive_term", "primitive_heads", "primitive_trunk.0.weight"} <= set(tensors)
    gating = load_file(str(out / "primitives" / "pretrain_gating.safetensors"))
    assert "gate_q.1.weight" in gating   # Q_Omega(s, g, w) of the imitation task
    torch.manual_seed(1)
    fresh = build("option_critic", manifest["state_size"], manifest["goal_size"], manifest["action_size"], k=4)
    trained = prefixed(read_checkpoint(out / "checkpoint.safetensors")[0], "policy.")
    for name in ("primitive_term", "primitive_heads", "gate_q.1.weight"):   # every part learnt
        assert not torch.equal(fresh.state_dict()[name], trained[name]), name


def test_transfer_trains_a_new_q_over_fixed_options(option_set, tmp_path):
    out, _ = option_set
    result = train_transfer("heading", out / "primitives", tmp_path, budget=128, seed=3, overrides=TINY)
    assert result["samples"] == 128 and math.isfinite(result["reward"])
    before = load_file(str(out / "primitives" / "primitives.safetensors"))
    after = prefixed(read_checkpoint(tmp_path / "checkpoint.safetensors")[0], "policy.")
    names = [n for n in before if n.startswith("primitive_")]
    assert "primitive_term" in names and all(torch.equal(before[n], after[n]) for n in names)
    env = tasks.make("heading", "humanoid", 2, 0)
    torch.manual_seed(3)
    fresh, _, _ = psets.composed_policy(out / "primitives", env.goal_size)
    assert fresh.gate_q[0][0].in_features == env.state_size + env.goal_size
    assert not torch.equal(fresh.state_dict()["gate_q.1.weight"], after["gate_q.1.weight"])
    act, manifest = load_gating(tmp_path / "gating")
    assert manifest["policy"] == "option_critic" and callable(act.after_step)
    actions = act(*env.reset(seed=5))
    assert actions.shape == (2, env.action_size) and np.isfinite(actions).all()
    assert 0.0 <= evaluate_gating(tmp_path / "gating", episodes=2, num_envs=2)["mean_reward_per_step"] <= 1.0


def test_option_critic_pretraining_resumes_exactly(tmp_path):
    """Options held across the checkpoint and the option-critic's own update: a run stopped and
    resumed ends bit-identical to one that was not."""
    def config(budget):
        return PPOConfig(policy="option_critic", policy_options={"k": 3}, num_envs=4, steps_per_env=16, minibatch=32,
                         budget=budget, checkpoint_every=64, seed=2, policy_lr=1e-4)
    pretrain("humanoid", CLIPS, config(128), tmp_path / "straight", progress=False)
    pretrain("humanoid", CLIPS, config(64), tmp_path / "halves", progress=False)
    pretrain("humanoid", CLIPS, config(128), tmp_path / "halves", resume=True, progress=False)
    a = load_file(str(tmp_path / "straight" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "halves" / "checkpoint.safetensors"))
    assert "memory" in a and a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []
