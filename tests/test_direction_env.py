"""primo/Direction-v0: the Ant runs in a direction theta (imitation/direction_env.py)."""
from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest

import imitation  # noqa: F401  (registers the environments)
import imitation.envs.base
from imitation import DirectionConfig, DirectionEnv, TaskVecEnv
from imitation.envs.features import yaw_quat

QUIET = DirectionConfig(reset_noise=0.0)


def zeros(env: DirectionEnv) -> np.ndarray:
    return np.zeros((env.num_envs, env.action_size))


def put(env: DirectionEnv, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
    qvel = np.zeros((env.num_envs, env.model.nv)) if qvel is None else qvel
    errors = env.sim.set_state(np.arange(env.num_envs), qpos, qvel)
    assert len(errors.ids) == 0, errors.messages


def test_spaces_and_shapes():
    env = DirectionEnv(num_envs=3, seed=0)
    assert (env.state_size, env.goal_size, env.action_size) == (118, 2, 8)
    state, goal = env.reset()
    assert state.shape == (3, 118) and goal.shape == (3, 2)
    np.testing.assert_allclose(np.linalg.norm(goal, axis=1), 1.0)
    state, goal, reward, terminated, truncated, info = env.step(zeros(env))
    assert state.shape == (3, 118) and goal.shape == (3, 2)
    for a in (reward, terminated, truncated):
        assert a.shape == (3,)
    for k in ("forward", "healthy", "ctrl_cost", "contact_cost"):
        assert info[k].shape == (3,) and np.isfinite(info[k]).all()
    assert info["errors"] == {}
    cfg = env.config
    assert cfg.control_hz == imitation.envs.base.DEFAULT_CONTROL_HZ
    assert cfg.physics_hz == imitation.envs.base.DEFAULT_PHYSICS_HZ
    assert cfg.theta_range == (0.0, 1.5 * math.pi)


def test_reward_is_the_weighted_sum_of_its_terms():
    env = DirectionEnv(num_envs=4, seed=1)
    env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 8))
    _, _, reward, _, _, info = env.step(actions)
    np.testing.assert_allclose(info["ctrl_cost"], (actions ** 2).sum(axis=1))
    expected = info["forward"] + info["healthy"] - 0.5 * info["ctrl_cost"] - 0.0005 * info["contact_cost"]
    np.testing.assert_allclose(reward, expected)
    # Standing on its feet the ant is pushed by the ground: cfrc_ext is computed (the accelerometer).
    for _ in range(10):
        _, _, _, _, _, info = env.step(np.zeros((4, 8)))
    assert (info["contact_cost"] > 1.0).all()


def test_theta_is_drawn_over_the_range():
    env = DirectionEnv(num_envs=2000, seed=3)
    env.reset()
    lo, hi = 0.0, 1.5 * math.pi
    assert env.theta.min() >= lo and env.theta.max() <= hi
    assert env.theta.min() < lo + 0.02 and env.theta.max() > hi - 0.02
    assert abs(env.theta.mean() - 0.75 * math.pi) < 0.1
    transfer = DirectionEnv(num_envs=200, seed=3, config=DirectionConfig(theta_range=(1.5 * math.pi, 2 * math.pi)))
    transfer.reset()
    assert (transfer.theta >= 1.5 * math.pi).all() and (transfer.theta <= 2 * math.pi).all()


def rollout(seed: int, steps: int = 10) -> np.ndarray:
    env = DirectionEnv(num_envs=4, seed=seed)
    states = [np.concatenate(env.reset(), axis=1)]
    actions = np.random.default_rng(42).uniform(-1, 1, (steps, 4, 8))
    for a in actions:
        state, goal, reward, *_ = env.step(a)
        states.append(np.concatenate([state, goal, reward[:, None]], axis=1))
    return np.concatenate(states, axis=1)


def test_seeding():
    np.testing.assert_array_equal(rollout(7), rollout(7))
    assert not np.allclose(rollout(7), rollout(8))
    env = DirectionEnv(num_envs=4, seed=0)
    first = env.reset(seed=5)
    again = env.reset(seed=5)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])


def test_goal_is_the_direction_in_the_heading_frame():
    env = DirectionEnv(num_envs=5, seed=0, config=QUIET)
    env.reset()
    yaw = np.array([0.0, 0.5, -1.0, 2.0, 3.0])
    qpos = env.sim.qpos.copy()
    qpos[:, 3:7] = yaw_quat(yaw)
    put(env, qpos)
    _, goal = env.observe()
    relative = env.theta - yaw
    np.testing.assert_allclose(goal, np.stack([np.cos(relative), np.sin(relative)], axis=1), atol=1e-9)


def test_standing_still_is_healthy_and_goes_nowhere():
    env = DirectionEnv(num_envs=3, seed=0, config=QUIET)
    env.reset()
    for _ in range(int(env.config.control_hz)):  # 1 s
        _, _, reward, terminated, truncated, info = env.step(zeros(env))
        assert not terminated.any() and not truncated.any()
        np.testing.assert_array_equal(info["healthy"], 1.0)
        assert np.abs(info["forward"]).max() < 0.05
        assert (reward > 0.9).all()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_moving_along_theta_is_rewarded(sign):
    env = DirectionEnv(num_envs=4, seed=2, config=QUIET)
    env.reset()
    qvel = np.zeros((4, env.model.nv))
    qvel[:, 0], qvel[:, 1] = sign * np.cos(env.theta), sign * np.sin(env.theta)  # 1 m/s along +-theta
    put(env, env.sim.qpos.copy(), qvel)
    _, _, _, terminated, _, info = env.step(zeros(env))
    assert not terminated.any()
    assert (sign * info["forward"] > 0.5).all()


def test_unhealthy_heights_terminate():
    env = DirectionEnv(num_envs=3, seed=0, config=QUIET)
    env.reset()
    qpos = env.sim.qpos.copy()
    qpos[0, 2] = 1.5  # above healthy_z
    qpos[1, 2], qpos[1, 3:7] = 0.15, (0.0, 1.0, 0.0, 0.0)  # upside down, torso below 0.2 m
    put(env, qpos)
    np.testing.assert_array_equal(env.healthy(), [False, False, True])
    _, _, reward, terminated, truncated, info = env.step(zeros(env))
    assert terminated[0] and not terminated[2] and not truncated.any()
    assert info["healthy"][0] == 0.0 and 0 in info["done"]
    assert info["final_state"][list(info["done"]).index(0), 0] > 1.4  # the last state, before the reset
    assert env.steps[0] == 0 and env.sim.qpos[0, 2] < 1.0  # and reset


def test_time_limit_truncates():
    env = DirectionEnv(num_envs=2, seed=0, config=DirectionConfig(reset_noise=0.0, episode_seconds=0.2))
    env.reset()
    for i in range(6):
        _, _, _, terminated, truncated, info = env.step(zeros(env))
        assert not terminated.any()
        assert truncated.all() == (i == 5)
    assert list(info["done"]) == [0, 1] and (env.steps == 0).all()


def test_nan_action_fails_only_its_env():
    env = DirectionEnv(num_envs=3, seed=0)
    env.reset()
    for _ in range(3):
        env.step(zeros(env))
    before = env.sim.qpos.copy()
    actions = zeros(env)
    actions[1, 4] = np.nan
    _, _, reward, terminated, _, info = env.step(actions)
    assert list(info["errors"]) == [1] and "non-finite" in info["errors"][1]
    np.testing.assert_array_equal(terminated, [False, True, False])
    assert reward[1] == 0.0 and np.isfinite(reward).all()
    assert list(info["done"]) == [1] and env.steps[1] == 0 and env.steps[0] == 4
    assert np.isfinite(env.sim.qpos).all()
    assert not np.allclose(env.sim.qpos[1], before[1])


def test_gymnasium_make_vec():
    env = gymnasium.make_vec("primo/Direction-v0", num_envs=3, seed=0)
    try:
        assert env.single_observation_space["state"].shape == (118,)
        assert env.single_observation_space["goal"].shape == (2,)
        assert env.single_action_space.shape == (8,)
        obs, _ = env.reset(seed=0)
        assert obs["state"].shape == (3, 118) and obs["goal"].dtype == np.float32
        env.action_space.seed(0)
        for _ in range(20):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert obs["state"].shape == (3, 118) and reward.shape == (3,)
            assert np.isfinite(reward).all()
            assert "forward" in info
    finally:
        env.close()
    custom = TaskVecEnv("direction", num_envs=2, seed=0, theta_range=(1.5 * math.pi, 2 * math.pi))
    assert custom.env.config.theta_range == (1.5 * math.pi, 2 * math.pi)
    with pytest.raises(TypeError):
        TaskVecEnv("direction", num_envs=2, not_an_option=1)
