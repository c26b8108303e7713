"""The paper's other models (supplement, section E): each one's defining property, its presets
against the supplement's tables, and a tiny pre-training and transfer run of each through the
PPO loop, saved and loaded as safetensors + manifest."""
import json
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from conftest import REPO
from imitation.envs import tasks
from imitation.learning import primitive_set as psets
from imitation.learning.checkpoints import prefixed, read_checkpoint
from imitation.learning.config import PPOConfig, load_preset, preset_names
from imitation.learning.policies import MixtureDistribution, build, gaussian_kl_to_standard
from imitation.learning.pretrain import pretrain
from imitation.learning.transfer import FieldError, load_gating, train_transfer, validate_request

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json"]
TINY = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "epochs": 2, "checkpoint_every": 64}

# The supplement's Tables 5, 6, 7, 10 and 11 as printed (policy step size per character: pre-training,
# transfer), transcribed by hand from ../shared/paper/mcp_supplementary.md.
TABLES = {
    "mcp": {"biped": (2e-5, 5e-5), "humanoid": (1e-5, 5e-5), "trex": (1e-5, 5e-5)},
    "finetune": {"biped": (2.5e-6, 2.5e-6), "humanoid": (2.5e-6, 2.5e-6), "trex": (1e-6, 1e-6)},
    "moe": {"biped": (1e-5, 1e-5), "humanoid": (5e-6, 5e-6), "trex": (2e-6, 2e-6)},
    "latent": {"biped": (5e-6, 5e-5), "humanoid": (2.5e-6, 5e-5), "trex": (1e-6, 5e-5)},
}
SCRATCH = {"biped": 2.5e-6, "humanoid": 2.5e-6, "trex": 1e-6}   # Table 6: trained on the transfer task


def shared_settings(cfg: PPOConfig) -> tuple:
    return cfg.batch_size, cfg.minibatch, cfg.optimizer, cfg.momentum, cfg.value_lr, cfg.clip, cfg.lam


@pytest.mark.parametrize("model", sorted(TABLES))
@pytest.mark.parametrize("character", ["biped", "humanoid", "trex"])
def test_presets_are_the_supplements_tables(model, character):
    pre, transfer = load_preset(f"{model}_{character}"), load_preset(f"{model}_transfer_{character}")
    for cfg in (pre, transfer):
        assert cfg.policy == model
        assert shared_settings(cfg) == (4096, 256, "sgd", 0.9, 1e-2, 0.02, 0.95)
    assert (pre.policy_lr, transfer.policy_lr) == TABLES[model][character]
    assert (pre.gamma, transfer.gamma) == (0.95, 0.99)   # section E: 0.95 pre-training, 0.99 transfer
    if model in ("mcp", "moe"):
        assert pre.policy_options["k"] == 8
    if model == "latent":
        assert pre.policy_options == {"latent_size": 8, "beta": 1e-4}
    build(model, 5, 3, 2, **pre.policy_options)   # the options are the model's


@pytest.mark.parametrize("character", ["biped", "humanoid", "trex"])
def test_scratch_presets(character):
    cfg = load_preset(f"scratch_{character}")
    assert cfg.policy == "scratch" and cfg.policy_lr == SCRATCH[character] and cfg.gamma == 0.99
    assert shared_settings(cfg) == (4096, 256, "sgd", 0.9, 1e-2, 0.02, 0.95)


def test_every_paper_preset_names_its_table():
    for name in preset_names():
        if name.startswith("fast"):
            continue
        header = (REPO / "imitation" / "presets" / f"{name}.toml").read_text().splitlines()[0]
        assert "Table" in header, name


def test_unknown_policy_option_is_an_error_naming_it():
    with pytest.raises(ValueError, match="no option 'k'"):
        build("latent", 5, 3, 2, k=8)


# --- Finetune: input injection ------------------------------------------------------------------

def test_input_injection_leaves_the_initial_actions_bit_identical():
    torch.manual_seed(0)
    S, G_pre, G_new, A = 12, 9, 5, 4
    pretrained = build("finetune", S, G_pre, A)
    with torch.no_grad():   # a pre-trained network is not at its initialisation
        for p in pretrained.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    injected = build("finetune", S, G_new, A, pretrain_goal_size=G_pre)
    injected.load_state_dict({k: v for k, v in pretrained.state_dict().items() if k.startswith("primitive_")},
                             strict=False)
    s, g = torch.randn(64, S), torch.randn(64, G_new) * 10
    before = pretrained(s, torch.zeros(64, G_pre)).mean
    assert torch.equal(injected(s, g).mean, before)           # bit-identical, whatever the new goal
    assert not torch.equal(pretrained(s, torch.randn(64, G_pre)).mean, before)   # the pre-training goal mattered
    # The injected weights learn: they get a gradient, and once moved the new goal acts.
    injected(s, g).log_prob(torch.randn(64, A)).sum().backward()
    assert injected.gate_inject.weight.grad.abs().sum() > 0
    with torch.no_grad():
        injected.gate_inject.weight.add_(0.01)
    assert not torch.equal(injected(s, g).mean, before)


# --- Mixture of experts: the mixture's density ----------------------------------------------------

def test_moe_log_prob_is_the_gaussian_mixtures():
    torch.manual_seed(1)
    policy = build("moe", 10, 6, 3, k=8).double()
    with torch.no_grad():
        policy.primitive_heads.mul_(50)   # primitives apart from one another
    s, g = torch.randn(5, 10, dtype=torch.float64), torch.randn(5, 6, dtype=torch.float64)
    d = policy(s, g)
    a = torch.randn(5, 3, dtype=torch.float64)
    w = d.log_weights.exp()
    assert torch.allclose(w.sum(-1), torch.ones(5, dtype=torch.float64))   # a softmax gating
    mu, sigma = policy.primitives(s)
    for b in range(5):   # sum_i w_i prod_a N(a; mu_ia, sigma_ia), written out
        density = sum(w[b, i].item() * math.prod(
            math.exp(-0.5 * ((a[b, j] - mu[b, i, j]).item() / sigma[b, i, j].item()) ** 2)
            / (sigma[b, i, j].item() * math.sqrt(2 * math.pi)) for j in range(3)) for i in range(8))
        assert d.log_prob(a)[b].item() == pytest.approx(math.log(density), rel=1e-9)
    ref = torch.distributions.MixtureSameFamily(torch.distributions.Categorical(probs=w),
                                                torch.distributions.Independent(torch.distributions.Normal(mu, sigma), 1))
    torch.testing.assert_close(d.log_prob(a), ref.log_prob(a))
    assert (d.entropy() >= -ref.log_prob(ref.sample((4000,))).mean(0) - 0.1).all()   # an upper bound
    # The goal acts through the gating alone.
    assert torch.equal(policy.primitives(s)[0], mu)
    assert not torch.allclose(policy(s, torch.randn(5, 6, dtype=torch.float64)).log_weights, d.log_weights)


def test_mixture_samples_pick_primitives_by_their_weights():
    weights = torch.tensor([[0.7, 0.2, 0.1]]).expand(20000, 3)
    means = torch.tensor([[[-10.0], [0.0], [10.0]]]).expand(20000, 3, 1)
    d = MixtureDistribution(weights.log(), means, torch.full((20000, 3, 1), 0.1))
    x = d.sample(torch.Generator().manual_seed(0))[:, 0]
    shares = [(x < -5).float().mean(), ((x > -5) & (x < 5)).float().mean(), (x > 5).float().mean()]
    assert [round(v.item(), 2) for v in shares] == pytest.approx([0.7, 0.2, 0.1], abs=0.015)
    assert torch.equal(d.mean, torch.full((20000, 1), -10.0))   # the most probable primitive's mean


# --- Latent space: KL, reparameterisation ---------------------------------------------------------

def test_latent_kl_term_and_reparameterisation():
    torch.manual_seed(2)
    policy = build("latent", 10, 6, 3, latent_size=8, beta=1e-4)
    s, g, noise = torch.randn(7, 10), torch.randn(7, 6), torch.randn(7, 8)
    mean, log_std = policy.latent(s, g)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mean, log_std.exp()),
                                            torch.distributions.Normal(0.0, 1.0)).sum(-1)
    torch.testing.assert_close(gaussian_kl_to_standard(mean, log_std), ref)
    d = policy(s, g, noise)
    torch.testing.assert_close(d.penalty, 1e-4 * ref.mean())
    # q(w | g) sees only the goal; w = mu + sigma * noise reaches pi; no noise is the mean latent.
    assert torch.equal(policy.latent(torch.randn(7, 10), g)[0], mean)
    w = mean + log_std.exp() * noise
    torch.testing.assert_close(d.mean, policy.primitive_policy(torch.cat([s, w], -1)))
    torch.testing.assert_close(policy(s, g).mean, policy.primitive_policy(torch.cat([s, mean], -1)))
    # The encoder learns through the sampled latent (reparameterised), and from the KL term.
    (d.log_prob(torch.randn(7, 3)).sum() + d.penalty).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.gate_encoder.parameters())
    transfer = build("latent", 10, 6, 3, encoder="state_goal")
    assert transfer.gate_encoder[0][0].in_features == 16 and transfer.gate_encoder[0][0].out_features == 1024
    assert not torch.equal(transfer.latent(torch.randn(7, 10), g)[0], transfer.latent(s, g)[0])   # q'(w | s, g)


# --- Each model through pre-training and transfer -------------------------------------------------

@pytest.fixture(scope="module", params=["finetune", "moe", "latent"])
def pretrained(request, tmp_path_factory):
    model = request.param
    options = {"finetune": {}, "moe": {"k": 4}, "latent": {"latent_size": 8, "beta": 1e-4}}[model]
    out = tmp_path_factory.mktemp(model)
    config = PPOConfig(policy=model, policy_options=options, num_envs=4, steps_per_env=16, minibatch=32,
                       budget=64, seed=1)
    result = pretrain("humanoid", CLIPS, config, out, progress=False)
    return model, out, result


def test_pretraining_exports_the_models_primitive_set(pretrained):
    model, out, result = pretrained
    manifest = json.loads((out / "primitives" / "manifest.json").read_text())
    assert manifest["policy"] == model and result["samples"] == 64
    assert manifest["k"] == (4 if model == "moe" else None)
    tensors = load_file(str(out / "primitives" / "primitives.safetensors"))
    saved = prefixed(read_checkpoint(out / "checkpoint.safetensors")[0], "policy.")
    names = [n for n in tensors if not n.startswith("state_norm.")]
    assert names and all(n.startswith("primitive_") for n in names)
    assert all(torch.equal(tensors[n], saved[n]) for n in names)
    gating = load_file(str(out / "primitives" / "pretrain_gating.safetensors"))
    assert all(n.startswith(("gate_", "goal_norm.")) for n in gating)
    assert any(n.startswith("gate_") for n in gating) == (model != "finetune")   # finetune: one network
    psets.check_primitives(out / "primitives", character="humanoid")


def test_transfer_trains_the_new_part_and_leaves_the_rest(pretrained, tmp_path):
    model, out, _ = pretrained
    mode = "gating+primitives" if model == "finetune" else "gating"
    result = train_transfer("heading", out / "primitives", tmp_path, mode=mode, budget=128, seed=3, overrides=TINY)
    assert result["samples"] == 128 and math.isfinite(result["reward"])
    before = load_file(str(out / "primitives" / "primitives.safetensors"))
    after = prefixed(read_checkpoint(tmp_path / "checkpoint.safetensors")[0], "policy.")
    primitives = [n for n in before if n.startswith("primitive_")]
    if mode == "gating":   # MOE's primitives, the latent model's pi: frozen, bit-identical
        assert all(torch.equal(before[n], after[n]) for n in primitives)
    else:                  # finetune trains the pre-trained network whole
        assert not all(torch.equal(before[n], after[n]) for n in primitives)
    # The fresh part: the transfer goal's input, moved by training from its initialisation.
    env = tasks.make("heading", "humanoid", 2, 0)
    torch.manual_seed(3)
    fresh, _, _ = psets.composed_policy(out / "primitives", env.goal_size)
    gate = {n: v for n, v in fresh.state_dict().items() if n.startswith("gate_")}
    assert gate and any(not torch.equal(v, after[n]) for n, v in gate.items())
    if model == "latent":   # q'(w | s, g) with (1024, 512)
        assert after["gate_encoder.0.0.weight"].shape == (1024, env.state_size + env.goal_size)
    # The artifact loads back into the same actions the run's final policy takes.
    act, manifest = load_gating(tmp_path / "gating")
    assert manifest["policy"] == model
    state, goal = env.reset(seed=5)
    actions = act(state, goal)
    assert actions.shape == (2, env.action_size) and np.isfinite(actions).all()
    assert np.array_equal(act(state, goal), actions)


@pytest.mark.parametrize("pretrained", ["finetune"], indirect=True)
def test_finetune_transfer_starts_as_the_pretrained_network(pretrained):
    _, out, _ = pretrained
    env = tasks.make("heading", "humanoid", 3, 0)
    state, goal = env.reset(seed=2)
    pre, pre_norm, manifest = psets.composed_policy(out / "primitives", manifest_goal := json.loads(
        (out / "primitives" / "manifest.json").read_text())["goal_size"], pretraining=True)
    torch.manual_seed(0)
    new, state_norm, _ = psets.composed_policy(out / "primitives", env.goal_size)
    s = state_norm(torch.from_numpy(state))
    with torch.no_grad():
        assert torch.equal(new(s, torch.from_numpy(goal).float()).mean, pre(s, torch.zeros(3, manifest_goal)).mean)
    with pytest.raises(FieldError) as e:
        validate_request("heading", out / "primitives", "gating", 100)
    assert e.value.field == "mode"


@pytest.mark.parametrize("pretrained", ["finetune"], indirect=True)
def test_a_grid_trains_a_finetune_set_whole_once_whatever_its_modes(pretrained, tmp_path):
    """Finetune has no frozen part: in a comparison of both modes (Figure 8's) its one run per
    seed trains it whole, as Scratch's does, where a gating run would be refused."""
    from imitation.learning.comparison import grid
    _, out, _ = pretrained
    runs = grid(["heading"], [str(out / "primitives"), "scratch:humanoid"], [0, 1], 128, tmp_path,
                modes=("gating", "gating+primitives"))
    finetune = [(r.mode, path.relative_to(tmp_path).as_posix()) for r, path in runs
                if not r.primitive_set.startswith("scratch:")]
    assert finetune == [("gating+primitives", f"heading_humanoid/{out.name}/seed_0"),   # a run's set: its run's name
                        ("gating+primitives", f"heading_humanoid/{out.name}/seed_1")]
    for request, _ in runs:   # each a request the transfer trainer takes
        if not request.primitive_set.startswith("scratch:"):
            validate_request(request.task, request.primitive_set, request.mode, request.budget)


def test_latent_pretraining_resumes_exactly(tmp_path):
    """The reparameterisation noise comes from the loop's checkpointed generator: a run stopped
    and resumed ends bit-identical to one that was not."""
    def config(budget):
        return PPOConfig(policy="latent", policy_options={"latent_size": 8, "beta": 1e-4}, num_envs=4,
                         steps_per_env=16, minibatch=32, budget=budget, checkpoint_every=64, seed=2)
    pretrain("humanoid", CLIPS, config(128), tmp_path / "straight", progress=False)
    pretrain("humanoid", CLIPS, config(64), tmp_path / "halves", progress=False)
    pretrain("humanoid", CLIPS, config(128), tmp_path / "halves", resume=True, progress=False)
    a = load_file(str(tmp_path / "straight" / "checkpoint.safetensors"))
    b = load_file(str(tmp_path / "halves" / "checkpoint.safetensors"))
    assert a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []


def test_the_service_takes_each_models_set_for_transfer_jobs(pretrained, tmp_path):
    import warnings

    from service_helpers import set_archive

    from service.app import create_app
    from service.config import Settings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # starlette's note on httpx versions
        from fastapi.testclient import TestClient
    model, out, _ = pretrained
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", workers=0))) as client:
        r = client.post("/v1/primitive-sets", content=set_archive(out / "primitives"),
                        headers={"Content-Type": "application/gzip"})
        assert r.status_code == 201, r.text
        shown = client.get(f"/v1/primitive-sets/{r.json()['id']}").json()
        assert shown["model"] == model and shown["k"] == (4 if model == "moe" else None)
        body = {"task": "heading", "primitive_set": shown["id"], "budget": 1000, "overrides": {"num_envs": 8}}
        r = client.post("/v1/jobs", json={**body, "mode": "gating"})
        if model == "finetune":   # trained whole: the mode that freezes its network is refused
            assert r.status_code == 422 and r.json()["error"]["field"] == "mode"
            r = client.post("/v1/jobs", json={**body, "mode": "gating+primitives"})
        assert r.status_code == 201, r.text


def test_scratch_trains_on_a_transfer_task_itself(tmp_path):
    """Scratch (E.2) learns each transfer task from scratch: pretrain(task=...) with no set."""
    from imitation.learning.evaluate import load_run
    config = PPOConfig(policy="scratch", policy_options={"std": 0.2}, num_envs=4, steps_per_env=16, minibatch=32,
                       budget=64, seed=4)
    result = pretrain("humanoid", [], config, tmp_path, progress=False, task="heading")
    assert result["samples"] == 64 and result["primitives"] is None and not (tmp_path / "primitives").exists()
    _, meta = read_checkpoint(tmp_path / "checkpoint.safetensors")
    assert meta["task"] == "heading" and meta["config"]["policy"] == "scratch"
    act, run_meta = load_run(tmp_path)
    env = tasks.make(run_meta["task"], "humanoid", 2, 0)
    assert run_meta["task"] == "heading" and act(*env.reset(seed=1)).shape == (2, env.action_size)
    with pytest.raises(ValueError, match="needs reference clips"):
        pretrain("humanoid", [], config, tmp_path / "again", progress=False)   # imitation without clips
