"""The MuJoCo Warp backend (``backend="warp"``, ``device="cpu"`` here) against the native one.

MuJoCo Warp computes in float32, MuJoCo in float64. From the same start state one physics step
differs by float32 rounding (~1e-7 m); contacts amplify it: a native run whose start state is
merely rounded to float32 departs from the unrounded one exactly as far as the warp run does
(measured, imitation PD replay, 8 envs: qpos 1.2e-2 after one control step, 5.1e-2 after 1 s,
on both). So the trajectories are compared with tolerances that bound that chaos for each
task, measured over 1 s (30 control steps, 8 envs, max over steps and envs; the tolerances are
about 3 times these): imitation (PD replay of the reference) qpos 5e-2, reward terms 6e-2, mean
|state| 1.5e-2; heading/carry/dribble (small random actions from a standing start) qpos 0.24,
reward terms 0.15, mean |state| 0.08; direction (the Ant) qpos 0.09, reward 0.29, mean |state|
0.06. From float32-representable states, with the character off the ground, the two agree to
float32 precision (asserted below), and started from the same rounded state a native PD replay
stays within 2.2e-6 of the warp one for 1 s.

On warp every task's env logic runs in torch on the physics' device; the same task with its
logic in numpy on warp (its state copied to the host every step) steps the very same float32
physics, so the two agree far closer (measured over 1 s, 4 envs: qpos identical, features and
reward terms within 1e-14; asserted within 1e-9).

Kernels compile once per model and process (about 20-60 s each on a cold cache, on 2 busy
cores; seconds once Warp's cache holds them): the rollouts are cached per task for the module.
"""
from __future__ import annotations

import dataclasses
from functools import lru_cache
from unittest import mock

import numpy as np
import pytest

pytest.importorskip("mujoco_warp")
pytestmark = pytest.mark.warp  # `pytest -m "not warp"` leaves out this file's kernel compiles

from conftest import REPO  # noqa: E402
from imitation.envs import physics, tasks  # noqa: E402

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json", REPO / "data_fixtures" / "humanoid" / "turn_left_fast.json"]
STEPS = 30  # 1 s at 30 Hz
N = 4

#: task -> (character, action noise, tolerances: qpos (m, rad), reward and each term, mean |state|, mean |goal|)
CASES = {
    "imitation": ("humanoid", 0.0, dict(qpos=0.15, terms=0.15, state=0.05, goal=0.02)),
    "heading": ("humanoid", 0.05, dict(qpos=0.6, terms=0.4, state=0.25, goal=0.25)),
    "carry": ("humanoid", 0.05, dict(qpos=0.6, terms=0.4, state=0.25, goal=0.4)),
    "dribble": ("humanoid", 0.05, dict(qpos=0.6, terms=0.4, state=0.25, goal=0.4)),
    "direction": ("ant", 0.3, dict(qpos=0.3, terms=0.8, state=0.2, goal=0.15)),
    "holdout": ("ant", 0.3, dict(qpos=0.3, terms=0.8, state=0.2, goal=0.15)),
}
#: Terms that switch on and off with single contacts at the last substep (the Ant's contact cost,
#: Ant-v3's squared clipped cfrc_ext): compared by their mean over the run.
SWITCHING = {"contact_cost"}


def make(task: str, backend: str, num_envs: int = N, seed: int = 0, config=None):
    """The task's env on ``backend``: "native", "warp" (its logic in torch on the device) or
    "warp-numpy" (warp physics, the logic in numpy on the host as on the native backend)."""
    character = CASES[task][0]
    with mock.patch.object(tasks.get(task).env_class(), "torch_logic", backend != "warp-numpy"):
        env = tasks.make(task, character, num_envs, seed, clips=CLIPS if task == "imitation" else None,
                         config=config, backend=backend.split("-")[0], device="cpu")
    assert env.torch_arrays == (backend == "warp")
    return env


def actions_for(env, task: str, rng: np.random.Generator, noise: float) -> np.ndarray:
    """PD replay of the reference on the imitation task, small random actions on the others."""
    a = noise * rng.standard_normal((env.num_envs, env.action_size))
    if task == "imitation":
        hinges = env.model.jnt_qposadr[env.model.actuator_trnid[:, 0]]
        a += env.actions_for(env.reference_qpos(1)[:, hinges])
    return a


def host(x) -> np.ndarray:
    """A numpy copy of an env's array (the warp imitation env's are torch tensors on its device)."""
    return x.cpu().numpy() if hasattr(x, "cpu") else np.array(x)


@lru_cache(maxsize=None)
def rollout(task: str, backend: str) -> dict[str, np.ndarray]:
    """(T, N, ...) qpos, state, goal, reward, every reward term, terminated, truncated."""
    env = make(task, backend)
    state, goal = env.reset()
    rng = np.random.default_rng(1)
    rows: dict[str, list] = {"qpos": [host(env.sim.live("qpos"))], "state": [host(state)], "goal": [host(goal)]}
    for _ in range(STEPS):
        # the actions from the native run's observations, so that both get the same sequence
        a = actions_for(env, task, rng, CASES[task][1]) if backend == "native" else rollout(task, "native")["actions"][_]
        state, goal, reward, terminated, truncated, info = env.step(a)
        assert not info["errors"], info["errors"]
        step = {"actions": a, "qpos": env.sim.live("qpos"), "state": state, "goal": goal, "reward": reward,
                "terminated": terminated, "truncated": truncated}
        step.update({f"term.{k}": v for k, v in info.items() if tuple(getattr(v, "shape", ())) == (env.num_envs,)
                     and k != "done"})
        for k, v in step.items():
            rows.setdefault(k, []).append(host(v))
    return {k: np.stack(v) for k, v in rows.items()}


@pytest.mark.parametrize("task", ["carry", "direction", "holdout"])
def test_torch_logic_on_warp_equals_numpy_logic(task):
    """1 s of the task on warp with its env logic in torch (on the device) and in numpy (on the
    host), the same actions: the same physics, observations (the Ant's direction goal, carry's
    tables and box), reward terms (carry's ``held``), terminations."""
    torch_run, numpy_run = rollout(task, "warp"), rollout(task, "warp-numpy")
    assert set(torch_run) == set(numpy_run)
    np.testing.assert_array_equal(torch_run["qpos"], numpy_run["qpos"])
    for k in ["state", "goal", "reward"] + [k for k in numpy_run if k.startswith("term.")]:
        np.testing.assert_allclose(torch_run[k], numpy_run[k], rtol=0, atol=1e-9, err_msg=k)
    for k in ("terminated", "truncated"):
        np.testing.assert_array_equal(torch_run[k], numpy_run[k])


@pytest.mark.parametrize("task", sorted(CASES))
def test_both_backends_give_the_same_trajectories_for_one_second(task):
    native, warp = rollout(task, "native"), rollout(task, "warp")
    tol = CASES[task][2]
    # the same reset (start states and goals are drawn on the host, kinematics in float32)
    np.testing.assert_allclose(warp["qpos"][0], native["qpos"][0], atol=1e-5)
    np.testing.assert_allclose(warp["state"][0], native["state"][0], atol=1e-4)
    np.testing.assert_allclose(warp["goal"][0], native["goal"][0], atol=1e-4)
    assert np.abs(warp["qpos"] - native["qpos"]).max() <= tol["qpos"]
    assert np.abs(warp["state"] - native["state"]).mean() <= tol["state"]
    assert np.abs(warp["goal"] - native["goal"]).mean() <= tol["goal"]
    terms = ["reward"] + [k for k in native if k.startswith("term.")]
    assert len(terms) > 1 and set(terms) <= set(warp)
    for k in terms:
        if k[5:] in SWITCHING:
            assert abs(warp[k].mean() - native[k].mean()) <= 0.5 * native[k].mean() + 1e-9, k
        else:
            assert np.abs(warp[k] - native[k]).max() <= tol["terms"], (k, np.abs(warp[k] - native[k]).max())
    np.testing.assert_array_equal(warp["terminated"], native["terminated"])
    np.testing.assert_array_equal(warp["truncated"], native["truncated"])


def test_falls_terminate_on_both_backends_within_a_step():
    """A humanoid driven into the ground by constant actions falls on both backends: the same
    environments terminate, each within one control step of the other backend (float32 moves
    a contact's first substep; measured: 3 of 4 falls on the same step)."""
    first = {}
    for backend in ("native", "warp"):
        env = make("heading", backend, seed=0)
        env.reset()
        push = 0.5 * np.random.default_rng(1).choice([-1.0, 1.0], size=(1, env.action_size))
        ended = np.full(env.num_envs, -1)
        for t in range(30):
            terminated = host(env.step(np.repeat(push, env.num_envs, 0))[3])
            ended[(ended < 0) & terminated] = t
        first[backend] = ended
    assert (first["native"] >= 0).sum() >= 3, first
    np.testing.assert_array_equal(first["warp"] >= 0, first["native"] >= 0)
    assert np.abs(first["warp"] - first["native"]).max() <= 1, first


def test_off_the_ground_one_step_agrees_to_float32():
    """From a float32-representable state in the air, one control step of random PD targets:
    every field the seam offers agrees to float32 precision (the semantics: substeps, PD inside
    the substeps, derived fields at the new state, sensors, body velocities)."""
    sims = [physics.make_physics(b, "humanoid", 3, 240.0, 30.0) for b in ("native", "warp")]
    model = sims[0].model
    rng = np.random.default_rng(0)
    qpos = np.tile(model.qpos0, (3, 1))
    qpos[:, 2] += 1.0
    qvel = 0.1 * rng.standard_normal((3, model.nv))
    lo, hi = model.actuator_ctrlrange.T
    ctrl = rng.uniform(lo, hi, (3, model.nu))
    for sim in sims:
        sim.data("geom_xmat")  # bound before the step: the native batch fills bound fields only
        assert len(sim.set_state(np.arange(3), qpos.astype(np.float32), qvel.astype(np.float32)).ids) == 0
        assert len(sim.step(ctrl).ids) == 0
    native, warp = sims
    for name, atol in (("qpos", 1e-4), ("qvel", 1e-3), ("xpos", 1e-4), ("xquat", 1e-4), ("subtree_com", 1e-4),
                       ("cvel", 1e-3)):
        np.testing.assert_allclose(getattr(warp, name), getattr(native, name), atol=atol, err_msg=name)
    np.testing.assert_allclose(warp.data("geom_xmat"), native.data("geom_xmat"), atol=1e-4)
    for a, b in zip(warp.body_velocities(), native.body_velocities()):
        np.testing.assert_allclose(a, b, atol=1e-3)
    assert not warp.ground_contact().any() and not native.ground_contact().any()
    assert np.abs(native.qpos - qpos).max() > 1e-2  # it moved


def test_warp_snapshot_restore_continues_exactly():
    env = make("carry", "warp", num_envs=2, seed=0)
    env.reset()
    actions = np.random.default_rng(3).uniform(-0.2, 0.2, (6, 2, env.action_size))
    for a in actions[:2]:
        env.step(a)
    arrays, meta = env.snapshot()
    arrays = {k: v.copy() for k, v in arrays.items()}
    expected = [env.step(a)[0] for a in actions[2:]]
    other = make("carry", "warp", num_envs=2, seed=99)
    other.reset()
    other.restore(arrays, meta)
    for a, e in zip(actions[2:], expected):
        np.testing.assert_array_equal(other.step(a)[0], e)


@lru_cache(maxsize=None)
def weld_run(backend: str) -> dict[str, np.ndarray]:
    """Carry with each box set at the chest, within the touch distance in env 0 and beyond it in
    env 1, the tables out of the way; after STEPS_HELD steps env 0's target table is moved under
    its box. (T, 2, ...) qpos, goal, reward, held, the weld's eq_data, on_target; the env at the end."""
    from motion import quaternion as quat
    env = make("carry", backend, num_envs=2, seed=0)
    env.reset()
    env._mocap_pos[:, :, :2] = 50.0  # tables out of the way
    qpos = host(env.sim.live("qpos"))
    chest = host(env.sim.live("xpos"))[:, env._holder] + [0.0, 0.0, 0.12]
    b, cfg = env._box_qpos, env.config
    qpos[:, b:b + 3] = chest
    qpos[:, b] += 0.11 + cfg.box_half_size + np.array([-0.003, 0.05])
    qpos[:, b + 3:b + 7] = quat.IDENTITY
    assert len(env.sim.set_state(np.arange(2), qpos, np.zeros((2, env.model.nv))).ids) == 0
    zeros = np.zeros((2, env.action_size))
    rows: dict[str, list] = {}
    for t in range(STEPS_HELD + 6):
        if t == STEPS_HELD:  # the target table under env 0's box, its top 5 cm below the box
            box = host(env.sim.live("xpos"))[0, env._box]
            for axis, value in enumerate((box[0], box[1], box[2] - cfg.box_half_size - 0.05 - cfg.table_height)):
                env._mocap_pos[0, env._target, axis] = float(value)
        _, goal, reward, terminated, _, info = env.step(zeros)
        assert not terminated.any() and not info["errors"]
        step = {"qpos": env.sim.live("qpos"), "goal": goal, "reward": reward, "held": env.held(),
                "term.held": info["held"], "weld": env._weld[:, env._weld_id], "on_target": env.on_target(),
                "box": env.sim.live("xpos")[:, env._box]}
        for k, v in step.items():
            rows.setdefault(k, []).append(host(v))
    return {k: np.stack(v) for k, v in rows.items()}


STEPS_HELD = 8


def test_carry_weld_holds_the_box_on_warp_and_puts_it_down():
    """Per-world eq_active and eq_data on MuJoCo Warp: the touched box is welded to the chest
    of its own simulation only and stays with it; on the target table it is let go and lies
    there. The env logic in torch on the device and in numpy on the host: the same steps."""
    run, numpy_run = weld_run("warp"), weld_run("warp-numpy")
    held = run["held"]
    assert held[:STEPS_HELD, 0].all() and not held[:, 1].any() and not held[STEPS_HELD:, 0].any()
    np.testing.assert_array_equal(run["term.held"][1:], held[:-1])  # the reward's term: held during the step
    assert (run["box"][:STEPS_HELD, 0, 2] > 1.0).all() and run["box"][-1, 1, 2] < 0.5  # env 1's box fell
    assert run["on_target"][-1, 0] and run["box"][-1, 0, 2] > 1.0  # put down on the table
    for k in ("held", "term.held", "on_target"):
        np.testing.assert_array_equal(run[k], numpy_run[k], err_msg=k)
    np.testing.assert_array_equal(run["qpos"], numpy_run["qpos"])
    np.testing.assert_allclose(run["weld"], numpy_run["weld"], rtol=0, atol=1e-6)  # float32 on the device
    assert np.abs(run["weld"][0, 0, 3:10]).max() > 0.1  # the weld was set
    for k in ("goal", "reward"):
        np.testing.assert_allclose(run[k], numpy_run[k], rtol=0, atol=1e-9, err_msg=k)


def test_devices_and_backends_are_checked():
    with pytest.raises(ValueError, match="unknown device 'tpu'; known: cpu, cuda"):
        physics.make_physics("warp", "humanoid", 1, 240.0, 30.0, device="tpu")
    with pytest.raises(ValueError, match="native physics backend runs on the CPU"):
        physics.make_physics("native", "humanoid", 1, 240.0, 30.0, device="cuda")
    import warp
    if not warp.is_cuda_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            physics.make_physics("warp", "humanoid", 1, 240.0, 30.0, device="cuda")


def test_tiny_pretraining_on_warp_and_exact_resume(tmp_path):
    """2,048 samples of PPO on backend='warp' (device cpu): a 1,024-sample run, and one stopped
    halfway and resumed, which ends with the same checkpoint, bit for bit."""
    import torch
    from safetensors.torch import load_file

    from imitation.learning.config import PPOConfig
    from imitation.learning.pretrain import pretrain

    # 64 worlds a step: on the CPU a warp step costs mostly its kernel launches, whatever the worlds
    tiny = PPOConfig(num_envs=64, steps_per_env=8, minibatch=128, epochs=1, budget=1024, checkpoint_every=512)
    straight = pretrain("humanoid", CLIPS, tiny, tmp_path / "straight", progress=False, backend="warp")
    assert straight["samples"] == 1024 and np.isfinite(straight["reward"]) and straight["reward"] > 0
    pretrain("humanoid", CLIPS, dataclasses.replace(tiny, budget=512), tmp_path / "resumed", progress=False,
             backend="warp")
    pretrain("humanoid", CLIPS, tiny, tmp_path / "resumed", resume=True, progress=False, backend="warp")
    a = load_file(tmp_path / "straight" / "checkpoint.safetensors")
    b = load_file(tmp_path / "resumed" / "checkpoint.safetensors")
    assert a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []


def test_tiny_transfer_on_warp_and_the_gymnasium_env(tmp_path):
    """A 512-sample gating run over the bundled humanoid primitives on backend='warp'; the
    Gymnasium vector env takes backend= and device= too."""
    import gymnasium

    import imitation  # noqa: F401  (registers the Gymnasium ids)
    from imitation.envs.warp_sim import WarpSimulation
    from imitation.learning.transfer import train_transfer

    overrides = {"num_envs": 64, "steps_per_env": 8, "minibatch": 128, "epochs": 1, "checkpoint_every": 512}
    result = train_transfer("heading", "humanoid", tmp_path, budget=512, seed=0, overrides=overrides,
                            backend="warp", device="cpu")
    assert result["samples"] == 512 and result["artifact"] and np.isfinite(result["reward"])
    env = gymnasium.make_vec("primo/Heading-v0", num_envs=2, seed=0, backend="warp", device="cpu")
    obs, _ = env.reset(seed=0)
    assert isinstance(env.unwrapped.env.sim, WarpSimulation)
    obs, reward, terminated, truncated, _ = env.step(np.zeros((2, 28)))
    assert obs["state"].shape == (2, 196) and obs["goal"].shape == (2, 2) and np.isfinite(host(reward)).all()


@pytest.mark.parametrize("task, primitive_set", [("carry", "humanoid"), ("holdout", "ant")])
def test_tiny_transfer_on_warp_resumes_exactly(task, primitive_set, tmp_path):
    """A 128-sample gating run over a bundled set on backend='warp' (device cpu), and one stopped
    after its first iteration and resumed: the same checkpoint, bit for bit."""
    import torch
    from safetensors.torch import load_file

    from imitation.learning.transfer import train_transfer

    overrides = {"num_envs": 16, "steps_per_env": 4, "minibatch": 32, "epochs": 1, "checkpoint_every": 64}
    kwargs = dict(budget=128, seed=0, overrides=overrides, backend="warp", device="cpu")
    straight = train_transfer(task, primitive_set, tmp_path / "straight", **kwargs)
    assert straight["samples"] == 128 and straight["artifact"] and np.isfinite(straight["reward"])
    stopped = train_transfer(task, primitive_set, tmp_path / "resumed", on_iteration=lambda row: True, **kwargs)
    assert stopped["stopped"] and stopped["samples"] == 64
    assert train_transfer(task, primitive_set, tmp_path / "resumed", resume=True, **kwargs)["samples"] == 128
    a = load_file(tmp_path / "straight" / "checkpoint.safetensors")
    b = load_file(tmp_path / "resumed" / "checkpoint.safetensors")
    assert a.keys() == b.keys() and [k for k in a if not torch.equal(a[k], b[k])] == []
    scene = {"carry": ["env._weld", "env.sim.mocap_pos", "env.sim.eq_active"], "holdout": ["env.theta"]}[task]
    assert set(scene) <= set(a)  # the task's state is in the checkpoint (and resumed with it)


def test_a_blow_up_fails_only_its_world_and_resets_it():
    env = make("heading", "warp", num_envs=2, seed=0)
    env.reset()
    qvel = host(env.sim.live("qvel"))
    qvel[1, 6:] = 1e11  # beyond MuJoCo's bound on state values
    env.sim.set_state(np.arange(2), host(env.sim.live("qpos")), qvel, forward=False)
    _, _, reward, terminated, _, info = env.step(np.zeros((2, env.action_size)))
    assert list(info["errors"]) == [1] and "unstable" in info["errors"][1]
    assert terminated.tolist() == [False, True] and reward[1] == 0.0
    qvel = host(env.sim.live("qvel"))
    assert np.isfinite(qvel).all() and np.abs(qvel[1]).max() < 1e3  # reset
    _, _, _, terminated, _, info = env.step(np.zeros((2, env.action_size)))
    assert not info["errors"] and not terminated.any()


def test_snapshots_restore_across_backends():
    """A snapshot of either backend restores on the other (a run trained on one continues on the other, not bit for bit)."""
    native, warp = make("heading", "native", num_envs=2, seed=0), make("heading", "warp", num_envs=2, seed=5)
    native.reset()
    warp.reset()
    arrays, meta = native.snapshot()
    warp.restore(arrays, meta)
    np.testing.assert_allclose(warp.sim.qpos, native.sim.qpos, atol=1e-6)
    arrays, meta = warp.snapshot()
    native.restore(arrays, meta)
    np.testing.assert_allclose(native.observe()[0], host(warp.observe()[0]), atol=1e-4)


def test_a_model_feature_warp_lacks_is_a_value_error_naming_it():
    import mujoco

    def noslip_discrete(spec: mujoco.MjSpec) -> None:  # MuJoCo Warp 4.0.0 has no noslip for this integrator
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
        spec.option.noslip_iterations = 1

    with pytest.raises(ValueError, match="backend 'warp' cannot simulate the humanoid's model .*noslip"):
        physics.make_physics("warp", "humanoid", 1, 240.0, 30.0, edit=noslip_discrete)


@pytest.mark.parametrize("task", sorted(CASES))
def test_every_task_on_warp_runs_in_torch_without_host_copies(task, monkeypatch):
    """backend='warp' runs every task's logic in torch on the physics' device: observations,
    rewards, terms and flags are tensors there, and the physics' arrays (carry's tables, weld
    and touch, the Ant's cfrc_ext among them) are read and written as zero-copy views. Over
    steps that truncate and reset every episode, the physics' state is not copied between host
    and device (``WarpSimulation._pull``/``_push`` are not called; the host arrays stay as they
    were) until a snapshot brings the host arrays up to date. (A reset's start states, drawn on
    the host, go to the device, and the reset worlds' geom poses come back to lower them onto
    the ground: on the steps that reset some.)"""
    import torch

    from imitation.envs.warp_sim import WarpSimulation

    config = dataclasses.replace(tasks.get(task).default_config(), episode_seconds=2 / 30)  # 2 steps
    env = make(task, "warp", num_envs=2, config=config)
    env.reset()
    host_qpos = np.array(env.sim.qpos)
    copies: list[str] = []
    for name in ("_pull", "_push"):
        def counted(self, _method=getattr(WarpSimulation, name), _name=name):
            copies.append(_name)
            return _method(self)
        monkeypatch.setattr(WarpSimulation, name, counted)
    rng = np.random.default_rng(0)
    ended = []
    for _ in range(3):
        a = torch.as_tensor(CASES[task][1] * rng.standard_normal((2, env.action_size)))
        state, goal, reward, terminated, truncated, info = env.step(a)
        ended.append(host(terminated | truncated))
    assert copies == []
    assert np.array(ended).any(axis=1).tolist() == [False, True, False]  # every episode truncated at 2 steps
    terms = [v for k, v in info.items() if k not in ("errors", "done", "final_state", "final_goal")]
    assert terms  # reward terms and diagnostics
    for x in (state, goal, reward, terminated, truncated, *terms):
        assert torch.is_tensor(x) and x.device.type == "cpu"
    assert state.shape == (2, env.state_size) and goal.shape == (2, env.goal_size)
    assert reward.dtype == torch.float64 and terminated.dtype == torch.bool
    if task == "carry":  # written into MuJoCo Warp's own arrays
        assert all(torch.is_tensor(x) for x in (env._mocap_pos, env._mocap_quat, env._active, env._weld))
    live = env.sim.live("qpos").numpy()
    assert np.array_equal(env.sim.qpos, host_qpos) and np.abs(live - host_qpos).max() > 1e-3  # no copy per step
    arrays, _ = env.snapshot()
    assert copies == ["_pull"]
    np.testing.assert_array_equal(arrays["sim.qpos"], live.astype(np.float32).astype(np.float64))


@pytest.mark.parametrize("gym_id, kwargs", [("primo/Imitation-v0", {"clips": CLIPS}), ("primo/Carry-v0", {}),
                                            ("primo/Holdout-v0", {})])
def test_the_gymnasium_vector_envs_on_warp_give_tensors(gym_id, kwargs):
    import gymnasium
    import torch

    import imitation  # noqa: F401  (registers the Gymnasium ids)

    vec = gymnasium.make_vec(gym_id, num_envs=2, seed=0, backend="warp", device="cpu", **kwargs)
    obs, _ = vec.reset(seed=0)
    obs, reward, terminated, truncated, _ = vec.step(torch.zeros(vec.action_space.shape))
    assert obs["state"].dtype == torch.float32 and obs["goal"].dtype == torch.float32
    assert torch.is_tensor(reward) and torch.isfinite(reward).all() and torch.is_tensor(terminated)
