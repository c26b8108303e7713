"""The env math written once against the array namespace (``imitation.envs.arrays``): the
features and the imitation reward give on torch tensors (float64, CPU) what they give on numpy
arrays, from a real rollout's bodies and reference; a torch input gives torch outputs."""
import numpy as np
import pytest
import torch

from conftest import REPO
from imitation.envs import features, physics, reward
from imitation.envs.arrays import namespace
from imitation.envs.imitation_env import ImitationEnv
from imitation.envs.reference import aligned

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json", REPO / "data_fixtures" / "humanoid" / "turn_left_fast.json"]


@pytest.fixture(scope="module")
def stepped():
    """A humanoid imitation env after 12 random steps (some reset): its bodies, rows, placement."""
    env = ImitationEnv("humanoid", CLIPS, num_envs=6, seed=0)
    env.reset()
    rng = np.random.default_rng(2)
    for _ in range(12):
        env.step(rng.uniform(-0.1, 0.1, (6, env.action_size)))
    env.yaw[:] = rng.uniform(-3, 3, 6)  # placements other than the identity
    env.offset[:] = rng.uniform(-2, 2, (6, 2))
    return env, env._bodies(), env._rows()


def torch_of(d: dict) -> dict:
    return {k: torch.from_numpy(np.array(v)) for k, v in d.items()}


def close(t: torch.Tensor, a: np.ndarray) -> bool:
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float64
    return np.allclose(t.numpy(), a, rtol=0.0, atol=1e-12)


def test_namespace_is_numpy_or_torch():
    assert namespace(np.zeros(2)) is np and namespace(torch.zeros(2)) is torch


def test_state_and_goal_features_agree(stepped):
    env, bodies, rows = stepped
    b = {k: np.array(v) for k, v in bodies.items()}
    t = torch_of(b)
    state = features.state_features(b["xpos"], b["xquat"], b["linvel"], b["angvel"])
    assert close(features.state_features(t["xpos"], t["xquat"], t["linvel"], t["angvel"]), state)
    B = env.ref.num_bodies
    frame_pos, frame_yaw = b["xpos"][:, 0], features.heading(b["xquat"][:, 0])
    ahead = np.stack([rows + 1, rows + 2])
    goal = features.placed_features(frame_pos, frame_yaw, env.ref.vectors[ahead, :3 * B], env.ref.xquat[ahead],
                                    env.yaw, env.offset)
    goal_t = features.placed_features(torch.from_numpy(frame_pos), torch.from_numpy(frame_yaw),
                                      torch.from_numpy(env.ref.vectors[ahead, :3 * B]),
                                      torch.from_numpy(env.ref.xquat[ahead]), torch.from_numpy(env.yaw),
                                      torch.from_numpy(env.offset))
    assert close(goal_t, goal) and np.abs(goal).max() > 0.1
    placed = aligned(env.ref, rows, env.yaw, env.offset)
    p, v, q = features.heading_frame(frame_pos, frame_yaw, placed["xpos"], placed["linvel"], placed["xquat"])
    pt, vt, qt = features.heading_frame(torch.from_numpy(frame_pos), torch.from_numpy(frame_yaw),
                                        torch.from_numpy(placed["xpos"]), torch.from_numpy(placed["linvel"]),
                                        torch.from_numpy(placed["xquat"]))
    assert close(pt, p) and close(vt, v) and close(qt, q)


def test_imitation_reward_agrees(stepped):
    env, bodies, rows = stepped
    b = {k: np.array(v) for k, v in bodies.items()}
    ref = env._reference_now(rows)
    args = (env._parents, env._end_effectors, env._vel_dofs)
    terms = reward.imitation_reward(env.config.reward, b, ref, *args)
    terms_t = reward.imitation_reward(env.config.reward, torch_of(b), torch_of(ref), *args)
    assert set(terms_t) == set(terms) == {"reward", "pose", "vel", "end", "com"}
    for k in terms:
        assert close(terms_t[k], terms[k]), k
    assert all(np.ptp(terms[k]) > 1e-6 for k in terms)  # terms that differ between environments


def test_body_velocities_agree(stepped):
    env = stepped[0]
    sim = env.sim
    args = (np.array(sim.cvel), np.array(sim.xpos), np.array(sim.subtree_com))
    lin, ang = physics.spatial_to_body_velocity(*args, sim._root_of_body)
    lin_t, ang_t = physics.spatial_to_body_velocity(*(torch.from_numpy(a) for a in args), sim._root_of_body)
    assert close(lin_t, lin) and close(ang_t, ang) and np.abs(lin).max() > 0.01


def test_quaternion_helpers_agree():
    """motion.quaternion's multiply, conjugate, rotate and canonical (carry's weld, the features)
    on tensors: torch outputs of the input's dtype, numpy's values."""
    from motion import quaternion as quat

    rng = np.random.default_rng(4)
    a, b = quat.normalize(rng.standard_normal((5, 3, 4))), quat.normalize(rng.standard_normal((5, 3, 4)))
    v = rng.standard_normal((5, 3, 3))
    ta, tb, tv = torch.from_numpy(a), torch.from_numpy(b), torch.from_numpy(v)
    assert close(quat.multiply(ta, tb), quat.multiply(a, b))
    assert close(quat.conjugate(ta), quat.conjugate(a))
    assert close(quat.rotate(ta, tv), quat.rotate(a, v))
    assert close(quat.canonical(ta), quat.canonical(a))
    assert close(quat.multiply(ta[:, :1], tb), quat.multiply(a[:, :1], b))  # broadcasting
    np.testing.assert_array_equal(quat.conjugate(a), a * np.array([1.0, -1.0, -1.0, -1.0]))
    assert quat.rotate(ta.float(), tv.float()).dtype == torch.float32
    np.testing.assert_allclose(quat.rotate(quat.conjugate(a), quat.rotate(a, v)), v, atol=1e-12)
