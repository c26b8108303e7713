"""The imitation task: replay rewards, goal features, termination, RSI, seeds, bad input."""
import glob

import gymnasium
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import imitation
import imitation.envs.base
import motion
from conftest import REPO
from imitation import ImitationConfig, ImitationEnv
from motion.characters import CharacterMotion

CORPUS = sorted(glob.glob(str(REPO / "data_fixtures" / "humanoid" / "*.json")))


@pytest.fixture(scope="module")
def env():
    return ImitationEnv("humanoid", CORPUS, num_envs=6, seed=0)


@pytest.mark.parametrize("switch_prob", [0.0, 0.3])
def test_kinematic_replay_scores_every_term_near_one(switch_prob):
    e = ImitationEnv("humanoid", CORPUS, num_envs=6, seed=1, config=ImitationConfig(switch_prob=switch_prob))
    e.reset()
    lowest = {k: 1.0 for k in ("pose", "vel", "end", "com")}
    rewards = []
    for _ in range(150):  # > one 4 s clip: episodes end, reset and (with switching) change clips
        _, _, r, terminated, _, info = e.step_kinematic()
        assert not terminated.any()
        rewards.append(r)
        for k in lowest:
            lowest[k] = min(lowest[k], float(info[k].min()))
    assert min(lowest.values()) >= 0.99 and np.min(rewards) >= 0.99


def test_sizes_match_the_character(env):
    state, goal = env.reset(seed=3)
    assert state.shape == (6, 196) and goal.shape == (6, 392) and env.action_size == 28
    np.testing.assert_allclose(state[:, 0], env.sim.qpos[:, 2])  # root height first


def expected_features(ref_xpos, ref_xquat, ref_lin, ref_ang, root_pos, root_quat):
    """The feature layout computed here with scipy: bodies relative to a root, heading frame."""
    yaw = Rotation.from_quat(root_quat, scalar_first=True).as_euler("ZYX")[0]
    inv = Rotation.from_euler("z", -yaw)
    pos = inv.apply(ref_xpos - np.array([root_pos[0], root_pos[1], 0.0]))
    pos[:, 2] = ref_xpos[:, 2] - ref_xpos[0, 2]
    rot = (inv * Rotation.from_quat(ref_xquat, scalar_first=True)).as_quat(scalar_first=True)
    rot = np.where(rot[:, :1] < 0, -rot, rot)
    body = np.concatenate([pos, rot, inv.apply(ref_lin), inv.apply(ref_ang)], axis=1)
    return np.concatenate([[ref_xpos[0, 2]], body.ravel()])


def test_goal_is_the_next_two_reference_states_in_the_characters_frame():
    e = ImitationEnv("humanoid", CORPUS, num_envs=3, seed=2, config=ImitationConfig(switch_prob=0.5))
    e.reset()
    for _ in range(5):
        state, goal, *_ = e.step(np.random.default_rng(0).uniform(-0.2, 0.2, (3, e.action_size)))
    ref = e.ref
    root_pos, root_quat = np.array(e.sim.xpos[:, 1]), np.array(e.sim.xquat[:, 1])
    for i in range(3):
        for k, ahead in enumerate((1, 2)):
            row = ref.start[e.clip[i]] + e.frame[i] + ahead
            q = Rotation.from_euler("z", e.yaw[i])
            xpos = q.apply(ref.xpos[row]) + np.array([*e.offset[i], 0.0])
            xquat = (q * Rotation.from_quat(ref.xquat[row], scalar_first=True)).as_quat(scalar_first=True)
            want = expected_features(xpos, xquat, q.apply(ref.linvel[row]), q.apply(ref.angvel[row]),
                                     root_pos[i], root_quat[i])
            np.testing.assert_allclose(goal[i, k * 196:(k + 1) * 196], want, atol=1e-9)
        own = expected_features(np.array(e.sim.xpos[i, 1:]), np.array(e.sim.xquat[i, 1:]),
                                *[v[i, 1:] for v in e.sim.body_velocities()],
                                root_pos[i], root_quat[i])
        np.testing.assert_allclose(state[i], own, atol=1e-9)


def test_lying_on_the_back_terminates_and_standing_does_not(env):
    env.reset(seed=4)
    qpos, qvel = env.sim.qpos.copy(), np.zeros_like(env.sim.qvel)
    qpos[:, 7:] = 0.0
    qpos[0, :3] = [0, 0, 0.09]  # the pelvis sphere (radius 0.09) on the ground
    qpos[0, 3:7] = Rotation.from_euler("y", -90, degrees=True).as_quat(scalar_first=True)  # on its back
    qpos[1:, :3] = [0, 0, 0.8814]
    qpos[1:, 3:7] = [1, 0, 0, 0]                                                           # standing
    env.sim.set_state(np.arange(env.num_envs), qpos, qvel)
    _, _, _, terminated, _, _ = env.step(np.zeros((env.num_envs, env.action_size)))
    assert terminated[0] and not terminated[1:].any()


def test_reference_state_initialisation_is_uniform_over_clips_and_phases():
    e = ImitationEnv("humanoid", CORPUS, num_envs=400, seed=5)
    clips, phases = [], []
    for seed in range(5):
        e.reset(seed=seed)
        clips.append(e.clip.copy())
        phases.append(e.frame / (e.ref.length[e.clip] - 3))
    clips, phases = np.concatenate(clips), np.concatenate(phases)
    counts = np.bincount(clips, minlength=len(CORPUS))
    expected = len(clips) / len(CORPUS)
    assert np.all(np.abs(counts - expected) < 4 * np.sqrt(expected))
    hist = np.histogram(phases, bins=10, range=(0, 1))[0]
    assert np.all(np.abs(hist - len(phases) / 10) < 4 * np.sqrt(len(phases) / 10))
    assert phases.min() >= 0 and phases.max() <= 1


def rollout(seed, steps=30):
    e = ImitationEnv("humanoid", CORPUS, num_envs=4, seed=seed, config=ImitationConfig(switch_prob=0.1))
    state, _ = e.reset()
    actions = np.random.default_rng(123).uniform(-1, 1, (steps, 4, e.action_size))
    out = [state]
    for a in actions:
        out.append(e.step(a)[0])
    return np.stack(out)


def test_same_seed_same_trajectory_other_seed_another():
    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_bad_input_is_named():
    trex = str(REPO / "data_fixtures" / "trex" / "walk.json")
    with pytest.raises(ValueError, match="walk"):
        ImitationEnv("humanoid", [trex], num_envs=2)
    with pytest.raises(ValueError, match="empty"):
        ImitationEnv("humanoid", [], num_envs=2)
    m = CharacterMotion.load  # noqa: F841
    import retarget
    short = retarget.retarget(motion.load_keyframes(CORPUS[0]).slice(0, 3), "humanoid")
    with pytest.raises(ValueError, match="3 frames"):
        ImitationEnv("humanoid", [short], num_envs=2)
    at60 = retarget.retarget(motion.load_keyframes(CORPUS[0]), "humanoid", fps=60)
    with pytest.raises(ValueError, match="60 fps"):
        ImitationEnv("humanoid", [at60], num_envs=2)
    with pytest.raises(ValueError, match="whole multiple"):
        ImitationEnv("humanoid", CORPUS, num_envs=2, config=ImitationConfig(physics_hz=500))


def test_nan_action_and_blow_up_stay_in_their_simulation(env):
    env.reset(seed=9)
    a = np.zeros((env.num_envs, env.action_size))
    a[2, 4] = np.nan
    state, goal, reward, terminated, _, info = env.step(a)
    assert terminated[2] and info["errors"] == {2: "non-finite action"} and reward[2] == 0
    assert not terminated[[0, 1, 3, 4, 5]].any()
    assert np.isfinite(state).all() and np.isfinite(goal).all()
    env.sim.qvel[4, 3] = 1e15  # MuJoCo resets an unstable simulation by itself: it is reported
    _, _, _, terminated, _, info = env.step(np.zeros((env.num_envs, env.action_size)))
    assert terminated[4] and "unstable" in info["errors"][4] and len(info["errors"]) == 1


def test_gymnasium_make_vec():
    env = gymnasium.make_vec("primo/Imitation-v0", num_envs=3, character="humanoid", clips=CORPUS[:2], seed=0)
    assert isinstance(env, imitation.TaskVecEnv) and env.env.__class__ is ImitationEnv and env.num_envs == 3
    assert env.control_hz == 30 and env.physics_hz == imitation.envs.base.DEFAULT_PHYSICS_HZ
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.action_space.seed(0)
    ended = 0
    for _ in range(130):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs["state"].dtype == np.float32 and reward.shape == (3,)
        if (terminated | truncated).any():
            ended += 1
            assert info["_final_obs"].any() and info["final_obs"][np.flatnonzero(info["_final_obs"])[0]] is not None
    assert ended > 0
    with pytest.raises(TypeError, match="unknown option"):
        gymnasium.make_vec("primo/Imitation-v0", num_envs=1, clips=CORPUS[:1], gravity=0)


def test_biped_and_trex_tasks():
    import retarget
    human = [retarget.retarget(motion.load_keyframes(c)) for c in CORPUS[:2]]
    cases = {"biped": ([retarget.drop_joints(m, "biped") for m in human], 105, 17),
             "trex": (sorted(glob.glob(str(REPO / "data_fixtures" / "trex" / "*.json"))), 261, 49)}
    for name, (clips, state_size, action_size) in cases.items():
        e = ImitationEnv(name, clips, num_envs=3, seed=0)
        state, goal = e.reset()
        assert state.shape == (3, state_size) and goal.shape == (3, 2 * state_size) and e.action_size == action_size
        for _ in range(70):
            _, _, r, terminated, _, _ = e.step_kinematic()
            assert r.min() >= 0.99 and not terminated.any(), name


def test_reset_to_starts_each_env_at_its_clip_and_frame():
    clips = sorted(glob.glob(str(REPO / "data_fixtures" / "humanoid" / "*.json")))[:2]
    env = ImitationEnv("humanoid", clips, num_envs=3, seed=0)
    env.reset_to([0, 1, 1], [0, 5, 10])
    assert env.clip.tolist() == [0, 1, 1] and env.frame.tolist() == [0, 5, 10]
    np.testing.assert_allclose(env.sim.qpos[2, 3:], env.reference_qpos()[2, 3:], atol=1e-12)
    with pytest.raises(ValueError, match="clip indices"):
        env.reset_to([0, 2, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="starts must lie in"):
        env.reset_to([0, 0, 0], [0, 0, 10_000])


def test_track_clips_reports_each_clip_from_its_start():
    from imitation.learning.evaluate import random_actor, track_clips
    clips = sorted(glob.glob(str(REPO / "data_fixtures" / "humanoid" / "*.json")))[:2]
    env = ImitationEnv("humanoid", clips, num_envs=2, seed=0)
    report = track_clips(env, random_actor(env.action_size, 0))
    assert [r["clip"] for r in report] == env.ref.names
    for r in report:  # flailing at random falls well before the end of a 4 s clip
        assert r["fell"] and 0 < r["seconds"] < r["clip_seconds"] == pytest.approx(118 / 30)
        assert 0 < r["reward"] < 0.5  # the mean imitation reward per step while it lasted
    with pytest.raises(ValueError, match="one environment per clip"):
        track_clips(ImitationEnv("humanoid", clips, num_envs=3, seed=0), random_actor(28, 0))


def test_a_cyclic_clip_loops_on_where_its_last_cycle_ended():
    import dataclasses
    from motion import characters
    from retarget import motion_from_file
    walk = motion_from_file(REPO / "data_fixtures" / "humanoid" / "walk.json", characters.load("humanoid"))
    L = walk.num_frames
    env = ImitationEnv("humanoid", [dataclasses.replace(walk, loop=True), walk], num_envs=2, seed=0)
    env.reset_to([0, 1], [L - 6, L - 6])
    roots = [np.array(env.sim.qpos[:, :2])]
    ended = []
    for _ in range(8):
        _, _, reward, terminated, truncated, _ = env.step_kinematic()
        roots.append(np.array(env.sim.qpos[:, :2]))
        ended.append(terminated | truncated)
    ended = np.array(ended)
    assert not ended[:, 0].any() and ended[:, 1].any()  # the cyclic copy goes on, the other ends at L - 3
    assert env.clip[0] == 0 and env.frame[0] < 8  # in its next cycle
    steps = np.linalg.norm(np.diff(np.stack(roots)[:, 0], axis=0), axis=-1)
    assert steps.max() < 0.1  # the root walks on (a restart would jump back about 3 m)
    assert np.linalg.norm(roots[-1][0] - roots[0][0]) > 0.15
