"""The transfer tasks' batch envs: heading, holdout (and the direction task's checkpoints), the
task registry and their Gymnasium registrations."""
from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import imitation  # noqa: F401  (registers the environments)
from conftest import REPO
from imitation.envs import physics, tasks
from imitation.envs.carry_env import CarryConfig, CarryEnv
from imitation.envs.delivery_env import delivery_terms
from imitation.envs.direction_env import HOLDOUT, DirectionConfig, DirectionEnv
from imitation.envs.dribble_env import DribbleConfig, DribbleEnv
from imitation.envs.features import heading, yaw_quat
from imitation.envs.heading_env import HeadingConfig, HeadingEnv, heading_reward
from imitation.envs.imitation_env import ImitationEnv
from imitation.envs.sim import Simulation
from imitation.envs.transfer_env import TransferEnv
from motion import quaternion as quat


def zeros(env) -> np.ndarray:
    return np.zeros((env.num_envs, env.action_size))


def put(env, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
    qvel = np.zeros((env.num_envs, env.model.nv)) if qvel is None else qvel
    errors = env.sim.set_state(np.arange(env.num_envs), qpos, qvel)
    assert len(errors.ids) == 0, errors.messages


def run(env, actions: np.ndarray) -> np.ndarray:
    """Every step's state, goal, reward and flags side by side, (T, N, S + G + 3)."""
    out = []
    for a in actions:
        state, goal, reward, terminated, truncated, _ = env.step(a)
        out.append(np.concatenate([state, goal, reward[:, None], terminated[:, None], truncated[:, None]], axis=1))
    return np.stack(out)


class CountingSimulation(Simulation):
    """The native physics under another backend name, counting its control steps: a second
    backend is one class and one line of ``physics.BACKENDS``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = 0

    def step(self, ctrl):
        self.calls += 1
        return super().step(ctrl)


@pytest.mark.parametrize("task", ["imitation", "direction", "heading", "holdout", "carry", "dribble"])
def test_every_task_reaches_its_physics_through_the_backend_seam(task, monkeypatch):
    monkeypatch.setitem(physics.BACKENDS, "counting", "test_transfer_tasks:CountingSimulation")
    entry = tasks.get(task)
    clips = [REPO / "data_fixtures" / "humanoid" / "turn_left_slow.json"] if entry.clips else None
    make = lambda backend: tasks.make(task, entry.characters[0], 3, seed=4, clips=clips, backend=backend)  # noqa: E731
    native, counting = make("native"), make("counting")
    assert isinstance(counting.sim, CountingSimulation) and type(native.sim) is Simulation
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 3, native.action_size))
    assert np.array_equal(run(native, actions), run(counting, actions)) and counting.sim.calls == 8


# --- the registry ------------------------------------------------------------------------------

def test_registry_names_makes_and_refuses():
    assert tasks.names() == ["carry", "direction", "dribble", "heading", "holdout", "imitation"]
    assert tasks.names(transfer=False) == ["direction", "imitation"]
    assert [tasks.pretraining_task(c) for c in ("humanoid", "biped", "trex", "ant")] == ["imitation"] * 3 + ["direction"]
    assert tasks.names(transfer=True) == ["carry", "dribble", "heading", "holdout"]
    assert tasks.get("heading").characters == ("humanoid", "biped", "trex")
    env = tasks.make("heading", "humanoid", 2, seed=0)
    assert isinstance(env, HeadingEnv) and env.num_envs == 2 and env.state_size == 196
    assert isinstance(tasks.make("heading", "biped", 2, seed=0), HeadingEnv)
    holdout = tasks.make("holdout", "ant", 3, seed=0)
    assert isinstance(holdout, DirectionEnv) and holdout.config.theta_range == (1.5 * math.pi, 2 * math.pi)
    assert tasks.make("direction", "ant", 3, seed=0).config.theta_range == (0.0, 1.5 * math.pi)
    with pytest.raises(ValueError, match="unknown task 'juggle'.*heading"):
        tasks.make("juggle", "humanoid", 2)
    with pytest.raises(ValueError, match="'holdout' is defined for ant, not the humanoid"):
        tasks.make("holdout", "humanoid", 2)
    with pytest.raises(ValueError, match="'carry' is defined for humanoid, biped, not the trex"):
        tasks.make("carry", "trex", 2)
    with pytest.raises(ValueError, match="'dribble' is defined for humanoid, biped, trex, not the ant"):
        tasks.make("dribble", "ant", 2)
    # Imitation is a task like the others: it needs clips, the others take none.
    clip = REPO / "data_fixtures" / "humanoid" / "turn_left_slow.json"
    imitation = tasks.make("imitation", "humanoid", 2, seed=0, clips=[clip])
    assert isinstance(imitation, ImitationEnv) and imitation.ref.num_clips == 1
    with pytest.raises(ValueError, match="'imitation' .*needs reference clips"):
        tasks.make("imitation", "humanoid", 2)
    with pytest.raises(ValueError, match="'heading' takes no clips"):
        tasks.make("heading", "humanoid", 2, clips=[clip])
    with pytest.raises(ValueError, match="unknown physics backend 'mjx'; known: native, warp"):
        tasks.make("heading", "humanoid", 2, backend="mjx")


#: The paper's Table 2: its eight rows, (task, character).
TABLE_2 = [("heading", "biped"), ("heading", "humanoid"), ("heading", "trex"), ("carry", "biped"),
           ("dribble", "biped"), ("dribble", "humanoid"), ("dribble", "trex"), ("holdout", "ant")]
CLASSES = {"heading": HeadingEnv, "carry": CarryEnv, "dribble": DribbleEnv, "holdout": DirectionEnv}


@pytest.mark.parametrize("task,character", TABLE_2)
def test_every_row_of_table_2_makes_and_steps(task, character):
    """Each row's env: the character's own state, the task's goal, its action size; 1 s of zero
    actions (PD targets at the default pose) without a MuJoCo failure, with every reward in
    [0, 1] (but the Ant's) and the character still standing (zero targets hold it up for 1 s)."""
    env = tasks.make(task, character, 4, seed=0)
    assert isinstance(env, CLASSES[task])
    state, goal = env.reset(seed=0)
    ch = env.character
    assert state.shape == (4, {"humanoid": 196, "biped": 105, "trex": 261, "ant": env.state_size}[character])
    assert goal.shape == (4, {"heading": 2, "carry": 27, "dribble": 16, "holdout": 2}[task])
    assert env.action_size == {"humanoid": 28, "biped": 17, "trex": 49, "ant": 8}[character] == ch.model.nu
    falls = 0
    for _ in range(30):
        state, goal, reward, terminated, truncated, info = env.step(np.zeros((4, env.action_size)))
        assert not info["errors"] and np.isfinite(state).all() and np.isfinite(goal).all()
        assert task == "holdout" or ((reward >= 0) & (reward <= 1)).all()  # the Ant's is Ant-v3's
        falls += int(terminated.sum())
    assert falls == 0


def test_the_state_is_the_imitation_tasks():
    """The frozen primitives read the imitation task's state and act through its PD targets."""
    from conftest import REPO
    imit = ImitationEnv("humanoid", [REPO / "data_fixtures" / "humanoid" / "turn_left_slow.json"], num_envs=2, seed=0)
    head = HeadingEnv("humanoid", num_envs=2, seed=0)
    assert head.state_size == imit.state_size and head.action_size == imit.action_size
    a = np.random.default_rng(0).uniform(-1, 1, (2, head.action_size))
    np.testing.assert_array_equal(head.targets(a), imit.targets(a))
    imit.reset()
    head.reset()
    state, *_ = imit.step_kinematic()  # the features of the simulations put in a reference state
    put(head, np.array(imit.sim.qpos), np.array(imit.sim.qvel))
    np.testing.assert_allclose(head.observe()[0], state, atol=1e-12)
    # With a scene too: its joints come after the character's, its bodies stay out of the state.
    for env in (CarryEnv(num_envs=2, seed=0), DribbleEnv(num_envs=2, seed=0)):
        env.reset()
        qpos, qvel = np.array(env.sim.qpos), np.array(env.sim.qvel)
        qpos[:, :imit.sim.model.nq], qvel[:, :imit.sim.model.nv] = imit.sim.qpos, imit.sim.qvel
        put(env, qpos, qvel)
        np.testing.assert_allclose(env.observe()[0], state, atol=1e-12)


# --- heading -----------------------------------------------------------------------------------

def test_heading_goal_is_the_target_in_the_heading_frame():
    env = HeadingEnv("humanoid", num_envs=5, seed=0)
    env.reset()
    yaw = np.array([0.0, 0.5, -1.0, 2.0, 3.0])
    qpos = np.array(env.sim.qpos)
    qpos[:, 3:7] = yaw_quat(yaw)
    put(env, qpos)
    _, goal = env.observe()
    relative = env.theta - yaw
    np.testing.assert_allclose(goal, np.stack([np.cos(relative), -np.sin(relative)], axis=1), atol=1e-9)
    # Turning the character by d turns the goal the other way by d, in the goal's (cos, -sin) sense.
    qpos[:, 3:7] = yaw_quat(yaw + 0.3)
    put(env, qpos)
    _, turned = env.observe()
    angle = lambda g: np.arctan2(-g[:, 1], g[:, 0])  # noqa: E731
    np.testing.assert_allclose(np.angle(np.exp(1j * (angle(turned) - angle(goal)))), -0.3, atol=1e-9)


def test_heading_reward_is_one_at_the_target_velocity():
    np.testing.assert_array_equal(heading_reward(np.array([1.0]), 1.0, 4.0), [1.0])
    np.testing.assert_allclose(heading_reward(np.array([0.0, 2.0, -1.0]), 1.0, 4.0), np.exp([-4.0, -4.0, -16.0]))
    env = HeadingEnv("humanoid", num_envs=4, seed=1)
    env.reset()
    # In the air nothing pushes the character sideways: its centre of mass keeps 1 m/s along theta
    # (or against it) through the whole control step, up to the integrator's error (~1e-6 m/s).
    qpos = np.array(env.sim.qpos)
    qpos[:, 2] += 1.0
    qvel = np.zeros((4, env.model.nv))
    sign = np.array([1.0, 1.0, -1.0, 0.0])
    qvel[:, 0], qvel[:, 1] = sign * np.cos(env.theta), sign * np.sin(env.theta)
    put(env, qpos, qvel)
    before = np.array(env.com())
    theta = env.theta.copy()
    _, _, reward, terminated, _, info = env.step(zeros(env))
    assert not terminated.any()
    velocity = (np.array(env.com()) - before)[:, :2] / env.sim.dt
    np.testing.assert_allclose(info["speed_along"], velocity[:, 0] * np.cos(theta) + velocity[:, 1] * np.sin(theta))
    np.testing.assert_allclose(info["speed_along"], sign, atol=1e-4)
    np.testing.assert_allclose(reward, np.exp(-4.0 * (sign - 1.0) ** 2), atol=1e-6)
    assert reward[0] > 1 - 1e-9


def test_heading_turns_by_at_most_max_turn_a_step():
    env = HeadingEnv("humanoid", num_envs=50, seed=2)
    env.reset()
    assert (env.theta >= 0).all() and (env.theta < 2 * math.pi).all() and np.ptp(env.theta) > 4.0
    changes = []
    for _ in range(20):
        before = env.theta.copy()
        _, _, reward, terminated, truncated, info = env.step(zeros(env))
        going = ~(terminated | truncated)
        changes.append((env.theta - before)[going])
        np.testing.assert_allclose(reward, np.exp(-4.0 * (info["speed_along"] - 1.0) ** 2))  # the paper's heading reward
    changes = np.concatenate(changes)
    assert np.abs(changes).max() <= 0.15 and np.abs(changes).max() > 0.14
    assert abs(changes.mean()) < 0.01 and np.std(changes) > 0.08  # U(-0.15, 0.15): std 0.087


def test_a_fallen_character_terminates_and_resets():
    env = HeadingEnv("humanoid", num_envs=3, seed=4)
    env.reset()
    qpos = np.array(env.sim.qpos)
    qpos[0, 7:] = 0.0
    qpos[0, :3] = [0, 0, 0.09]  # the pelvis sphere (radius 0.09) on the ground
    qpos[0, 3:7] = Rotation.from_euler("y", -90, degrees=True).as_quat(scalar_first=True)  # on its back
    put(env, qpos)
    _, _, _, terminated, truncated, info = env.step(zeros(env))
    np.testing.assert_array_equal(terminated, [True, False, False])
    assert not truncated.any() and list(info["done"]) == [0]
    assert info["final_state"][0, 0] < 0.2  # its last state: the root on the ground
    assert env.steps[0] == 0 and env.sim.qpos[0, 2] > 0.8  # reset, standing


def test_time_limit_truncates():
    env = HeadingEnv("humanoid", num_envs=2, seed=0, config=HeadingConfig(episode_seconds=0.2))
    env.reset()
    for i in range(6):
        _, _, _, terminated, truncated, info = env.step(zeros(env))
        assert not terminated.any() and truncated.all() == (i == 5)
    assert list(info["done"]) == [0, 1] and (env.steps == 0).all()


def test_heading_same_seed_same_trajectory():
    actions = np.random.default_rng(5).uniform(-0.3, 0.3, (15, 3, 28))

    def trajectory(seed):
        env = HeadingEnv("humanoid", num_envs=3, seed=seed)
        env.reset()
        return run(env, actions)

    np.testing.assert_array_equal(trajectory(7), trajectory(7))
    assert not np.allclose(trajectory(7), trajectory(8))


def check_snapshot_resumes_exactly(make, actions: np.ndarray, before: int) -> None:
    """Step ``before`` steps, snapshot, step on; a fresh env restored from the snapshot (another
    seed) steps on bit-identically, resets (drawn from the restored RNG) included."""
    env = make(0)
    env.reset()
    run(env, actions[:before])
    arrays, meta = env.snapshot()
    arrays = {k: v.copy() for k, v in arrays.items()}
    expected = run(env, actions[before:])
    other = make(99)
    other.reset()
    other.restore(arrays, meta)
    np.testing.assert_array_equal(run(other, actions[before:]), expected)


def test_heading_snapshot_restore_continues_exactly():
    # A short time limit, so that episodes end and restart after the snapshot too.
    make = lambda seed: HeadingEnv("humanoid", 3, seed, HeadingConfig(episode_seconds=0.3))  # noqa: E731
    check_snapshot_resumes_exactly(make, np.random.default_rng(1).uniform(-1, 1, (20, 3, 28)), 5)


def test_nan_action_fails_only_its_env():
    env = HeadingEnv("humanoid", num_envs=3, seed=0)
    env.reset()
    env.step(zeros(env))
    actions = zeros(env)
    actions[1, 4] = np.nan
    state, goal, reward, terminated, _, info = env.step(actions)
    assert info["errors"] == {1: "non-finite action"}
    np.testing.assert_array_equal(terminated, [False, True, False])
    assert reward[1] == 0.0 and np.isfinite(reward).all() and np.isfinite(state).all() and np.isfinite(goal).all()
    assert list(info["done"]) == [1] and env.steps[1] == 0 and env.steps[0] == 2
    env.sim.qvel[2, 3] = 1e15  # MuJoCo resets an unstable simulation itself: it is reported
    _, _, reward, terminated, _, info = env.step(zeros(env))
    assert terminated[2] and "unstable" in info["errors"][2] and len(info["errors"]) == 1 and reward[2] == 0


def test_biped_heading():
    env = HeadingEnv("biped", num_envs=2, seed=0)
    state, goal = env.reset()
    assert state.shape == (2, 105) and goal.shape == (2, 2) and env.action_size == 17
    _, _, reward, terminated, _, info = env.step(zeros(env))
    assert not terminated.any()
    np.testing.assert_allclose(reward, np.exp(-4.0 * (info["speed_along"] - 1.0) ** 2))


# --- carry -------------------------------------------------------------------------------------

def assert_turned(before: np.ndarray, after: np.ndarray, angle: float) -> None:
    """Horizontal vectors (n, 2) ``after`` are ``before`` turned by ``angle`` rad."""
    np.testing.assert_allclose(np.linalg.norm(after, axis=1), np.linalg.norm(before, axis=1), atol=1e-9)
    turn = np.arctan2(after[:, 1], after[:, 0]) - np.arctan2(before[:, 1], before[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * turn)), angle, atol=1e-6)


def test_delivery_terms_on_arrays():
    com = np.zeros((4, 3))
    obj = np.array([[2.0, 0, 0.5], [2.0, 0, 0.5], [0.3, 0, 0.5], [2.0, 0, 0.5]])
    com_velocity = np.array([[1.0, 0], [0.0, 0], [0.0, 0], [-1.0, 0]])
    target = obj + [[0, 3.0, 0.0], [0, 0.2, 0.0], [0, 1.0, 0.0], [0, 1.0, 1.0]]
    obj_velocity = np.array([[0, 2.0], [0, 0.0], [0, 0.5], [0, -1.0]])
    t = delivery_terms(com, com_velocity, obj, obj_velocity, target, 1.0, 0.5, (1.5, 0.5, 1.0, 0.5))
    # Moving at or beyond 1 m/s towards the object/target, or within 0.5 m of it, earns 1.
    np.testing.assert_allclose(t["r_cv"], [1.0, np.exp(-1.5), 1.0, np.exp(-1.5 * 4)])
    np.testing.assert_allclose(t["r_cp"], np.exp(-0.5 * np.array([4.0, 4.0, 0.09, 4.0])))
    np.testing.assert_allclose(t["r_bv"], [1.0, 1.0, np.exp(-0.25), np.exp(-4.0)])
    np.testing.assert_allclose(t["r_bp"], np.exp(-0.5 * np.array([9.0, 0.04, 1.0, 2.0])))  # 3D here
    flat = delivery_terms(com, com_velocity, obj, obj_velocity, target[:, :2], 1.0, 0.5, (1.5, 0.5, 1.0, 0.5))
    np.testing.assert_allclose(flat["r_bp"][3], np.exp(-0.5))  # horizontal only
    # near = 0, the paper's form (the configs' default): standing still 0.3 m from the object
    # earns exp(-1.5 (0 - 1)^2) for r_cv, as far away does.
    paper = delivery_terms(com, np.zeros((4, 2)), obj, obj_velocity, target, 1.0, 0.0, (1.5, 0.5, 1.0, 0.5))
    np.testing.assert_allclose(paper["r_cv"], np.exp(-1.5))
    assert CarryConfig().near == DribbleConfig().near == 0.0
    assert CarryConfig().scales == (1.5, 0.25, 1.0, 0.5) and DribbleConfig().scales == (1.5, 0.5, 1.0, 0.5)


def test_scene_bodies_have_no_ground_sensor():
    for env in (CarryEnv(num_envs=1, seed=0), DribbleEnv(num_envs=1, seed=0)):
        names = [env.model.sensor(i).name for i in range(env.model.nsensor)]
        grounded = {n[len("ground_"):] for n in names if n.startswith("ground_")}
        assert grounded == {"root", "chest", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
                            "left_elbow", "left_wrist", "right_hip", "right_knee", "left_hip", "left_knee"}
        assert env.state_size == 196 and env.model.nbody > 16

def box_against_the_chest(env: CarryEnv, gap: np.ndarray) -> None:
    """Each box ``gap`` (N,) m in front of its character's chest (negative: pressed into it),
    off every table (moved far away); at rest."""
    env._mocap_pos[:, :, :2] = 50.0
    qpos = np.array(env.sim.qpos)
    chest = env.sim.xpos[:, env._holder] + [0.0, 0.0, 0.12]  # the chest sphere's centre, radius 0.11
    b = env._box_qpos
    qpos[:, b:b + 3] = chest
    qpos[:, b] += 0.11 + env.config.box_half_size + gap
    qpos[:, b + 3:b + 7] = quat.IDENTITY
    put(env, qpos)


def box_in_holder_frame(env: CarryEnv) -> np.ndarray:
    holder_quat = env.sim.xquat[:, env._holder]
    return quat.rotate(quat.conjugate(holder_quat), env.sim.xpos[:, env._box] - env.sim.xpos[:, env._holder])


def test_carry_scene_goal_and_rewards():
    env = CarryEnv(num_envs=6, seed=0)
    state, goal = env.reset()
    assert state.shape == (6, 196) and goal.shape == (6, 27) and env.goal_size == 27
    cfg = env.config
    source, target = env.table_points(0), env.table_points(1)
    character = np.linalg.norm(env.sim.xpos[:, 1, :2], axis=1)
    from_character = np.linalg.norm(source[:, :2] - env.sim.xpos[:, 1, :2], axis=1)
    assert (from_character >= env.clearance - 0.05).all() and (from_character <= 10.05).all() and character.max() < 0.05
    apart = np.linalg.norm(target[:, :2] - source[:, :2], axis=1)
    assert (apart <= 10.0).all()
    assert (np.linalg.norm(target[:, :2], axis=1) >= env.clearance - 1e-9).all()
    np.testing.assert_allclose(env.sim.xpos[:, env._box], source, atol=1e-9)  # the box on the source table
    assert (source[:, 2] == cfg.table_height + cfg.box_half_size).all()
    # The goal in the heading frame: turn the character and its target turns the other way.
    root, yaw = env.root_frame()
    c, s = np.cos(yaw), np.sin(yaw)
    for k, point in ((0, target), (7, source), (14, env.sim.xpos[:, env._box])):
        offset = point[:, :2] - root[:, :2]
        np.testing.assert_allclose(goal[:, k], c * offset[:, 0] + s * offset[:, 1], atol=1e-9)
        np.testing.assert_allclose(goal[:, k + 1], -s * offset[:, 0] + c * offset[:, 1], atol=1e-9)
        np.testing.assert_allclose(goal[:, k + 2], point[:, 2])  # heights above the ground
    table_yaw = heading(env._mocap_quat[:, env._target])
    np.testing.assert_allclose(np.abs(goal[:, 3:7]), np.abs(yaw_quat(table_yaw - yaw)), atol=1e-9)
    qpos = np.array(env.sim.qpos)
    qpos[:, 3:7] = quat.multiply(yaw_quat(np.full(6, 0.7)), qpos[:, 3:7])
    put(env, qpos)
    _, turned = env.observe()
    for k in (0, 7, 14):  # x_tar, x_src, x_b: the same distance, 0.7 rad further clockwise
        assert_turned(goal[:, k:k + 2], turned[:, k:k + 2], -0.7)
    for _ in range(10):
        _, goal, reward, terminated, truncated, info = env.step(np.random.default_rng(1).uniform(-0.3, 0.3, (6, 28)))
        # r_cp = exp(-0.25 d^2) of the horizontal distance from the centre of mass to the box,
        # r_bp = exp(-0.5 d^2) of the box's distance to the target table's top, from the state.
        going = ~(terminated | truncated)
        box, com = env.sim.xpos[:, env._box], np.asarray(env.com())
        np.testing.assert_allclose(info["r_cp"][going], np.exp(-0.25 * np.square(box[:, :2] - com[:, :2]).sum(1))[going])
        np.testing.assert_allclose(info["r_bp"][going], np.exp(-0.5 * np.square(env.table_points(1) - box).sum(1))[going])
        np.testing.assert_allclose(reward, 0.1 * info["r_cv"] + 0.2 * info["r_cp"] + 0.3 * info["r_bv"]
                                   + 0.4 * info["r_bp"])
        assert np.isfinite(goal).all()


def test_the_weld_holds_a_touched_box_and_lets_go_on_the_target_table():
    env = CarryEnv(num_envs=2, seed=0)
    env.reset()
    box_against_the_chest(env, np.array([-0.003, 0.05]))  # the first touches, the second does not
    assert env.sim.sensordata[0, env._touch] < 0 and env.sim.sensordata[1, env._touch] > 0.02
    _, _, _, terminated, _, info = env.step(zeros(env))
    np.testing.assert_array_equal(env.held(), [True, False])
    assert not terminated.any() and info["held"].tolist() == [0.0, 0.0]  # the weld acts from the next step
    held_at = box_in_holder_frame(env)[0]
    for _ in range(12):  # 0.4 s: the loose box falls 0.8 m, the held one stays with the chest
        _, _, _, terminated, _, info = env.step(zeros(env))
        assert not terminated.any() and info["held"].tolist() == [1.0, 0.0]
    np.testing.assert_allclose(box_in_holder_frame(env)[0], held_at, atol=5e-3)
    assert env.sim.xpos[0, env._box, 2] > 1.0 and env.sim.xpos[1, env._box, 2] < 0.5
    # Bring the target table under the held box, its surface 5 cm below the box: placed, let go.
    box = np.array(env.sim.xpos[0, env._box])
    env._mocap_pos[0, env._target] = [box[0], box[1], box[2] - env.config.box_half_size - 0.05
                                      - env.config.table_height]
    env._mocap_quat[0, env._target] = quat.IDENTITY
    put(env, np.array(env.sim.qpos), np.array(env.sim.qvel))
    assert env.on_target()[0]
    _, _, _, _, _, info = env.step(zeros(env))
    assert not env.held()[0]
    for _ in range(10):  # the box lands on the table and stays, though the chest touches it at first
        _, _, _, _, _, info = env.step(zeros(env))
        assert not env.held()[0]
    assert env.on_target()[0] and info["r_bp"][0] > 0.99


def test_carry_snapshot_restore_continues_exactly_with_a_held_box():
    def make(seed):
        return CarryEnv("humanoid", 2, seed, CarryConfig(episode_seconds=0.5))

    actions = np.random.default_rng(3).uniform(-0.2, 0.2, (25, 2, 28))
    actions[:2] = 0.0  # standing still while the box is taken
    env = make(0)
    env.reset()
    box_against_the_chest(env, np.array([-0.003, -0.003]))
    run(env, actions[:2])
    assert env.held().all()
    arrays, meta = env.snapshot()
    arrays = {k: v.copy() for k, v in arrays.items()}
    expected = run(env, actions[2:])
    other = make(99)
    other.reset()
    other.restore(arrays, meta)
    np.testing.assert_array_equal(run(other, actions[2:]), expected)


# --- dribble -----------------------------------------------------------------------------------

def test_dribble_scene_goal_and_rewards():
    env = DribbleEnv(num_envs=6, seed=0)
    state, goal = env.reset()
    assert state.shape == (6, 196) and goal.shape == (6, 16)
    ball = np.array(env.sim.xpos[:, env._ball])
    np.testing.assert_allclose(ball[:, 2], 0.11)
    assert ((np.linalg.norm(ball[:, :2], axis=1) >= env.clearance - 1e-9)
            & (np.linalg.norm(ball[:, :2], axis=1) <= 10.0)).all()
    assert (np.linalg.norm(env.target - ball[:, :2], axis=1) <= 10.0).all()
    np.testing.assert_allclose(env._start_distance, np.linalg.norm(env.target - ball[:, :2], axis=1))
    root, yaw = env.root_frame()
    c, s = np.cos(yaw), np.sin(yaw)
    for k, point in ((0, env.target), (3, ball[:, :2])):
        offset = point - root[:, :2]
        np.testing.assert_allclose(goal[:, k], c * offset[:, 0] + s * offset[:, 1], atol=1e-9)
        np.testing.assert_allclose(goal[:, k + 1], -s * offset[:, 0] + c * offset[:, 1], atol=1e-9)
    np.testing.assert_allclose(goal[:, 2], 0.0)
    np.testing.assert_allclose(goal[:, 5], 0.11)
    qpos = np.array(env.sim.qpos)
    qpos[:, 3:7] = quat.multiply(yaw_quat(np.full(6, -1.2)), qpos[:, 3:7])
    put(env, qpos)
    _, turned = env.observe()
    for k in (0, 3):
        assert_turned(goal[:, k:k + 2], turned[:, k:k + 2], 1.2)
    for _ in range(10):
        _, goal, reward, terminated, _, info = env.step(np.random.default_rng(2).uniform(-0.3, 0.3, (6, 28)))
        assert not terminated.any()
        # r_cp, r_bp = exp(-0.5 d^2): centre of mass to ball, ball to target, horizontally.
        ball, com = env.sim.xpos[:, env._ball], np.asarray(env.com())
        np.testing.assert_allclose(info["r_cp"], np.exp(-0.5 * np.square(ball[:, :2] - com[:, :2]).sum(1)))
        np.testing.assert_allclose(info["r_bp"], np.exp(-0.5 * np.square(env.target - ball[:, :2]).sum(1)))
        np.testing.assert_allclose(reward, 0.1 * info["r_cv"] + 0.1 * info["r_cp"] + 0.3 * info["r_bv"]
                                   + 0.5 * info["r_bp"])
        # progress: how much nearer the ball is to the target than at the start (m).
        np.testing.assert_allclose(info["progress"], env._start_distance - np.linalg.norm(env.target - ball[:, :2], axis=1))
        assert np.isfinite(goal).all()


def _scene_touches_character(env) -> np.ndarray:
    """(N,) whether a geom of the scene (the bodies after the character's) is in contact with a
    character geom, by MuJoCo's collision detection on each simulation's state."""
    import mujoco

    model = env.model
    character = set(env._character_geoms.tolist())
    scene = set(np.flatnonzero(model.geom_bodyid >= env._bodies.stop).tolist())
    data = mujoco.MjData(model)
    touching = np.zeros(env.num_envs, dtype=bool)
    for i in range(env.num_envs):
        data.qpos[:] = env.sim.qpos[i]
        data.mocap_pos[:], data.mocap_quat[:] = env.sim.data("mocap_pos")[i], env.sim.data("mocap_quat")[i]
        mujoco.mj_forward(model, data)
        touching[i] = any((int(c.geom1) in character and int(c.geom2) in scene)
                          or (int(c.geom2) in character and int(c.geom1) in scene) for c in data.contact[:data.ncon])
    return touching


@pytest.mark.parametrize("task,character", [("dribble", "humanoid"), ("dribble", "trex"), ("carry", "biped")])
def test_objects_drawn_from_zero_metres_start_clear_of_the_character(task, character):
    """The paper's [0, 10] m, drawn here from [0, 0.6] m so that most draws fall inside the
    character's footprint: each is moved out to ``clearance`` and no object geom touches the
    character at the start (MuJoCo's contacts)."""
    import dataclasses

    spec = tasks.get(task)
    near = {"dribble": {"ball_distance": (0.0, 0.6)}, "carry": {"source_distance": (0.0, 0.6)}}[task]
    env = tasks.make(task, character, 32, seed=3, config=dataclasses.replace(spec.default_config(), **near))
    env.reset(seed=3)
    obj = env.sim.xpos[:, env._object, :2] if task == "dribble" else env.table_points(0)[:, :2]
    distance = np.linalg.norm(obj - env.sim.xpos[:, 1, :2], axis=1)
    assert (distance >= env.clearance - 0.02).all() and (distance < env.clearance + 0.01).sum() >= 16
    assert not _scene_touches_character(env).any()


def test_a_ball_rolling_to_the_target_raises_r_bv():
    env = DribbleEnv(num_envs=3, seed=1, config=DribbleConfig(target_distance=(5.0, 10.0)))
    env.reset()
    ball = np.array(env.sim.xpos[:, env._ball, :2])
    direction = (env.target - ball) / np.linalg.norm(env.target - ball, axis=1, keepdims=True)
    speed = np.array([[1.5], [0.0], [-1.5]])  # towards the target, still, away
    qvel = np.zeros((3, env.model.nv))
    dof = int(env.model.jnt_dofadr[env.model.body_jntadr[env._ball]])
    qvel[:, dof:dof + 2] = speed * direction
    # Rolling, not sliding: the angular velocity is z x v / r (the free joint's is in the ball's frame,
    # which starts aligned with the world's).
    qvel[:, dof + 3], qvel[:, dof + 4] = -qvel[:, dof + 1] / 0.11, qvel[:, dof] / 0.11
    put(env, np.array(env.sim.qpos), qvel)
    _, _, _, _, _, info = env.step(zeros(env))
    assert info["r_bv"][0] > 0.999 and abs(info["r_bv"][1] - np.exp(-1.0)) < 1e-6
    assert info["r_bv"][2] < np.exp(-6.0)
    assert info["r_bp"][0] > info["r_bp"][1] > info["r_bp"][2]
    assert info["progress"][0] > 0.03 and abs(info["progress"][1]) < 1e-3 and info["progress"][2] < -0.03


def test_dribble_snapshot_restore_continues_exactly():
    make = lambda seed: DribbleEnv("humanoid", 3, seed, DribbleConfig(episode_seconds=0.3))  # noqa: E731
    check_snapshot_resumes_exactly(make, np.random.default_rng(4).uniform(-1, 1, (20, 3, 28)), 5)


def test_carry_and_dribble_nan_action_fails_only_its_env():
    for env in (CarryEnv(num_envs=3, seed=0), DribbleEnv(num_envs=3, seed=0)):
        env.reset()
        actions = zeros(env)
        actions[0, 0] = np.inf
        state, goal, reward, terminated, _, info = env.step(actions)
        assert info["errors"] == {0: "non-finite action"} and terminated.tolist() == [True, False, False]
        assert reward[0] == 0 and np.isfinite(state).all() and np.isfinite(goal).all()


# --- holdout and the direction task's checkpoints ---------------------------------------------

def test_holdout_directions_and_normalized_reward():
    env = tasks.make("holdout", "ant", 500, seed=3)
    env.reset()
    assert (env.theta >= 1.5 * math.pi).all() and (env.theta <= 2 * math.pi).all()
    assert env.theta.min() < 1.5 * math.pi + 0.02 and env.theta.max() > 2 * math.pi - 0.02
    _, _, reward, _, _, info = env.step(np.random.default_rng(0).uniform(-1, 1, (500, 8)))
    np.testing.assert_allclose(info["normalized_reward"], np.clip(reward / 2.0, 0.0, 1.0))
    assert info["normalized_reward"].max() < 1   # random actions never earn the best a step can
    # Reset draws stay held out.
    for _ in range(3):
        env.step(np.zeros((500, 8)))
    assert (env.theta >= 1.5 * math.pi).all()


def test_direction_snapshot_restore_continues_exactly():
    make = lambda seed: DirectionEnv(3, seed, DirectionConfig(episode_seconds=0.3))  # noqa: E731
    check_snapshot_resumes_exactly(make, np.random.default_rng(2).uniform(-1, 1, (20, 3, 8)), 5)
    assert HOLDOUT.theta_range == (1.5 * math.pi, 2 * math.pi)


# --- Gymnasium ---------------------------------------------------------------------------------

@pytest.mark.parametrize("env_id, kwargs, state, goal, action", [
    ("primo/Heading-v0", {}, 196, 2, 28),
    ("primo/Heading-v0", {"character": "biped", "max_turn": 0.05}, 105, 2, 17),
    ("primo/Holdout-v0", {}, 118, 2, 8),
    ("primo/Carry-v0", {"box_mass": 3.0}, 196, 27, 28),
    ("primo/Dribble-v0", {"ball_radius": 0.12}, 196, 16, 28),
    ("primo/Heading-v0", {"character": "trex"}, 261, 2, 49),
    ("primo/Carry-v0", {"character": "biped"}, 105, 27, 17),
    ("primo/Dribble-v0", {"character": "biped"}, 105, 16, 17),
    ("primo/Dribble-v0", {"character": "trex", "start": "default"}, 261, 16, 49),
])
def test_gymnasium_make_vec(env_id, kwargs, state, goal, action):
    env = gymnasium.make_vec(env_id, num_envs=2, seed=0, **kwargs)
    try:
        assert env.single_observation_space["state"].shape == (state,)
        assert env.single_observation_space["goal"].shape == (goal,)
        assert env.single_action_space.shape == (action,)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        env.action_space.seed(0)
        for _ in range(5):
            obs, reward, *_ = env.step(env.action_space.sample())
            assert obs["goal"].shape == (2, goal) and np.isfinite(reward).all()
    finally:
        env.close()
    with pytest.raises(TypeError, match=f"unknown option 'gravity' for {env_id}"):
        gymnasium.make_vec(env_id, num_envs=1, gravity=0)


def test_transfer_env_is_abstract():
    with pytest.raises(TypeError):
        TransferEnv("humanoid", 1, 0, HeadingConfig())


# --- start states --------------------------------------------------------------------------------

def test_reference_starts_are_corpus_frames_facing_x_at_the_origin():
    """start="reference": every episode starts in a frame of the corpus (hinge angles and
    velocities exactly a reference row's), turned and moved so that the root faces +x at the
    origin (then lowered onto the ground); the same seed draws the same starts."""
    import dataclasses

    clips = tuple(sorted(str(p) for p in (REPO / "data_fixtures" / "humanoid").glob("*.json")))
    cfg = dataclasses.replace(DribbleConfig(), start="reference", clips=clips)
    env = DribbleEnv("humanoid", 8, seed=5, config=cfg)
    env.reset(seed=5)
    ref = env._reference
    qpos, qvel = np.asarray(env.sim.qpos), np.asarray(env.sim.qvel)
    nq, nv = ref.qpos.shape[1], ref.qvel.shape[1]
    match = np.abs(qpos[:, None, 7:nq] - ref.qpos[None, :, 7:]).max(axis=2)  # (8, R)
    rows = match.argmin(axis=1)
    assert (match.min(axis=1) < 1e-9).all() and len(set(rows.tolist())) > 4
    np.testing.assert_allclose(qvel[:, 6:nv], ref.qvel[rows, 6:], atol=1e-9)
    np.testing.assert_allclose(qpos[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(heading(np.asarray(env.sim.xquat[:, 1])), 0.0, atol=1e-9)
    speed = np.linalg.norm(qvel[:, :2], axis=1)
    np.testing.assert_allclose(speed, np.linalg.norm(ref.qvel[rows, :2], axis=1), atol=1e-9)  # turned, not changed
    again = DribbleEnv("humanoid", 8, seed=5, config=cfg)
    again.reset(seed=5)
    np.testing.assert_array_equal(np.asarray(again.sim.qpos), qpos)
    with pytest.raises(ValueError, match='needs the clips'):
        DribbleEnv("humanoid", 2, config=dataclasses.replace(DribbleConfig(), start="reference"))
    with pytest.raises(ValueError, match='default start takes none'):
        DribbleEnv("humanoid", 2, config=dataclasses.replace(DribbleConfig(), clips=clips))
    with pytest.raises(ValueError, match='start must be "default" or "reference"'):
        DribbleEnv("humanoid", 2, config=dataclasses.replace(DribbleConfig(), start="crouch"))
