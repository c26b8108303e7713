"""The T-Rex (MCP paper, Table 3) and the Ant (Gym Ant-v3 morphology) characters."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from motion import characters
from motion.characters import geom_z_extent
from motion.characters import trex as trex_module


@pytest.fixture(scope="module")
def trex():
    return characters.load("trex")


@pytest.fixture(scope="module")
def ant():
    return characters.load("ant")


def hinge_joints(model):
    return [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def check_one_position_actuator_per_hinge(model):
    hinges = hinge_joints(model)
    assert model.nu == len(hinges)
    assert np.all(model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    targets = list(model.actuator_trnid[:, 0])
    assert sorted(targets) == sorted(hinges), "every hinge exactly one actuator, nothing else"
    for a, j in enumerate(targets):
        name = model.joint(j).name
        np.testing.assert_array_equal(model.actuator_ctrlrange[a], model.jnt_range[j], err_msg=name)
        assert model.actuator_ctrllimited[a], name
        kp = model.actuator_gainprm[a, 0]
        kv = -model.actuator_biasprm[a, 2]
        assert kp > 0 and model.actuator_biasprm[a, 1] == -kp, f"{name}: not a position actuator"
        assert kv == pytest.approx(kp / 10), f"{name}: kv should be kp / 10"
        lo, hi = model.actuator_forcerange[a]
        assert model.actuator_forcelimited[a] and lo == -hi and hi > 0, name


def ground_contacts(model, data):
    """Names of the bodies touching the floor."""
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    out = set()
    for k in range(data.ncon):
        g1, g2 = data.contact[k].geom1, data.contact[k].geom2
        if floor in (g1, g2):
            out.add(model.body(model.geom_bodyid[g2 if g1 == floor else g1]).name)
    return out


def lowest_point(model, qpos=None):
    data = mujoco.MjData(model)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    lo, _ = geom_z_extent(model, data)
    return float(lo.min())


# --- T-Rex -----------------------------------------------------------------------------------

def test_trex_matches_table3(trex):
    m = trex.model
    assert trex.num_bodies == m.nbody - 1 == 20
    assert trex.total_mass == pytest.approx(54.5, abs=1e-6)
    assert trex.standing_height() == pytest.approx(1.66, abs=0.015)
    assert m.nv == 55 and m.nq == 56
    assert m.nu == 49
    assert trex.state_size == 261
    assert trex.action_size == 49


def test_trex_actuators(trex):
    check_one_position_actuator_per_hinge(trex.model)


def test_trex_hard_limits_only_on_revolute_joints(trex):
    """As on the humanoid: knees and ankles are hard-limited, spherical ranges bound only targets."""
    m = trex.model
    limited = {m.joint(j).name for j in hinge_joints(m) if m.jnt_limited[j]}
    revolute = {name for name, kind in zip(trex.layout.joint_names, trex.layout.kinds) if kind == "revolute"}
    assert limited == revolute == {"right_shin", "left_shin", "right_metatarsus", "left_metatarsus"}


def test_trex_layout_binds_to_model(trex):
    m, lay = trex.model, trex.layout
    assert lay is trex_module.LAYOUT and lay.name == "trex" and lay.up == "y"
    assert lay.joint_names == trex.body_names  # one keyframe joint per body, in body order
    assert lay.kinds[0] == "root" and m.body("root").jntnum == 1
    assert m.jnt_type[m.body("root").jntadr] == mujoco.mjtJoint.mjJNT_FREE and m.joint(0).name == "root"
    assert set(trex.hinges) == set(lay.joint_names)
    assert sum(len(h) for h in trex.hinges.values()) == 49
    assert lay.frame_size == 1 + 7 + 4 * lay.kinds.count("spherical") + lay.kinds.count("revolute")
    expected_axes = {"_y": (0, -1, 0), "_x": (1, 0, 0), "_z": (0, 0, 1)}
    for j, (name, parent, kind, offset) in enumerate(zip(lay.joint_names, lay.parents, lay.kinds, lay.offsets)):
        b = m.body(name).id
        assert parent == m.body_parentid[b] - 1, name  # layout index = body id - 1
        if kind == "root":
            continue
        x, y, z = m.body_pos[b]
        np.testing.assert_allclose(offset, (x, z, -y), atol=1e-12, err_msg=name)
        np.testing.assert_array_equal(m.body_quat[b], (1, 0, 0, 0), err_msg=f"{name}: body frames are unrotated")
        hs = trex.hinges[name]
        if kind == "spherical":
            assert [h.name for h in hs] == [name + "_y", name + "_x", name + "_z"]
            for h in hs:
                np.testing.assert_array_equal(h.axis, expected_axes[h.name[-2:]], err_msg=h.name)
        elif kind == "revolute":
            assert [h.name for h in hs] == [name]
            np.testing.assert_array_equal(hs[0].axis, (0, -1, 0), err_msg=name)
        else:
            assert hs == ()
    lay.skeleton()  # a valid skeleton: parents precede children


def test_trex_names(trex):
    for name in trex.end_effectors + trex.feet:
        trex.body_id(name)
    assert set(trex.feet) <= set(trex.end_effectors)


def test_trex_rest_pose_stands_on_floor(trex):
    m = trex.model
    assert lowest_point(m) == pytest.approx(0.0, abs=1e-3)
    np.testing.assert_array_equal(m.qpos0[7:], 0.0)
    hinges = hinge_joints(m)
    assert np.all(m.jnt_range[hinges, 0] < 0) and np.all(m.jnt_range[hinges, 1] > 0), "rest angle 0 inside every range"
    # Only the feet are at the floor at rest.
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    lo, _ = geom_z_extent(m, data)
    low_bodies = {m.body(m.geom_bodyid[g]).name for g in np.flatnonzero(lo < 0.02)}
    assert low_bodies == set(trex.feet)


def _mirror(name):
    if name.startswith("right_"):
        return "left_" + name[6:]
    if name.startswith("left_"):
        return "right_" + name[5:]
    return name


def test_trex_left_right_symmetric(trex):
    m = trex.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    flip = np.array([1.0, -1.0, 1.0])
    for b in range(1, m.nbody):
        name = m.body(b).name
        o = m.body(_mirror(name)).id
        np.testing.assert_allclose(m.body_pos[o], m.body_pos[b] * flip, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(data.xpos[o], data.xpos[b] * flip, atol=1e-12, err_msg=name)
        assert m.body_mass[o] == pytest.approx(m.body_mass[b]), name
        assert m.body_parentid[o] == m.body(_mirror(m.body(m.body_parentid[b]).name)).id, name
        g, go = m.body_geomadr[b], m.body_geomadr[o]
        np.testing.assert_allclose(m.geom_size[go], m.geom_size[g], err_msg=name)
        np.testing.assert_allclose(data.geom_xpos[go], data.geom_xpos[g] * flip, atol=1e-12, err_msg=name)
        if name == _mirror(name):
            assert m.body_pos[b][1] == 0.0, f"{name} is on the midline"
    # Mirroring y turns rotations about y into themselves and about x, z into their opposites.
    for j in hinge_joints(m):
        name = m.joint(j).name
        o = m.joint(_mirror(name)).id
        r = m.jnt_range[j]
        expected = r if name.endswith("_y") or m.jnt_axis[j][1] != 0 else -r[::-1]
        np.testing.assert_allclose(m.jnt_range[o], expected, err_msg=name)
    assert data.subtree_com[1][1] == pytest.approx(0.0, abs=1e-12)
    # Actuators of mirrored joints have the same gains and limits.
    by_joint = {m.joint(m.actuator_trnid[a, 0]).name: a for a in range(m.nu)}
    for name, a in by_joint.items():
        o = by_joint[_mirror(name)]
        assert m.actuator_gainprm[o, 0] == m.actuator_gainprm[a, 0], name
        np.testing.assert_array_equal(m.actuator_forcerange[o], m.actuator_forcerange[a], err_msg=name)


def test_trex_mass_distribution_plausible(trex):
    m = trex.model
    mass = {m.body(b).name: m.body_mass[b] for b in range(1, m.nbody)}
    heavy = min(mass["root"], mass["torso"], mass["right_thigh"])
    assert all(v < heavy for k, v in mass.items() if k not in ("root", "torso", "right_thigh", "left_thigh"))
    tail = [mass[f"tail{i}"] for i in range(1, 6)]
    assert tail == sorted(tail, reverse=True)
    assert mass["right_arm"] < mass["head"]


def test_trex_stands_with_zero_targets(trex):
    """Dropped from the rest pose with every PD target at 0, it does not explode, and stands."""
    m = trex.model
    data = mujoco.MjData(m)
    rest_height = data.qpos[2]
    for _ in range(int(round(1.5 / m.opt.timestep))):
        mujoco.mj_step(m, data)
        assert data.qpos[2] > 0.3
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert data.qpos[2] == pytest.approx(rest_height, abs=0.02)
    assert data.xmat[m.body("root").id][8] > 0.98  # the pelvis is still upright
    assert ground_contacts(m, data) == set(trex.feet)


# --- Ant -------------------------------------------------------------------------------------

def test_ant_sizes(ant):
    m = ant.model
    assert m.nv == 14 and m.nq == 15 and m.nu == 8
    assert ant.num_bodies == 9 and ant.state_size == 1 + 13 * 9
    assert ant.total_mass == pytest.approx(0.91, abs=0.01)  # Gym's density (5) and sizes
    assert ant.layout is None and ant.hinges == {}
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.joint(0).name == "root"
    assert m.body(m.jnt_bodyid[0]).name == "torso"
    assert ant.feet == ant.end_effectors
    assert {m.body(ant.body_id(f)).name for f in ant.feet} == {n for n in ant.body_names if n.endswith("_lower")}


def test_ant_actuators(ant):
    m = ant.model
    check_one_position_actuator_per_hinge(m)
    np.testing.assert_allclose(ant.kp, 50.0)
    np.testing.assert_allclose(ant.kd, 5.0)
    deg = np.deg2rad
    for j in hinge_joints(m):
        name, r = m.joint(j).name, m.jnt_range[j]
        if name.endswith("_hip"):
            np.testing.assert_array_equal(m.jnt_axis[j], (0, 0, 1))
            np.testing.assert_allclose(r, deg([-30, 30]), atol=1e-6)
        else:
            np.testing.assert_allclose(np.abs(r), deg([30, 70]) if r[0] > 0 else deg([70, 30]), atol=1e-6)
            # The ankle axis is horizontal and across the leg, and its range bends the leg down.
            b = m.jnt_bodyid[j]
            leg = np.array([*m.body_pos[b][:2], 0.0])
            axis = m.jnt_axis[j]
            assert axis[2] == 0 and abs(axis @ leg) < 1e-12
            down = np.cross(axis, leg)[2] * np.sign(r[0])
            assert down < 0, f"{name}: its range should bend the leg downward"


def test_ant_legs_are_quarter_turns(ant):
    m = ant.model
    rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # +90 deg about z
    names = [n for n in ant.body_names if n.endswith("_upper")]
    pos = {n: m.body(n).pos for n in names}
    for n in names:
        assert any(np.allclose(rot @ pos[n], pos[o]) for o in names if o != n), n
        lower = n.replace("_upper", "_lower")
        np.testing.assert_allclose(m.body(lower).pos, pos[n])


def test_ant_stand_key_touches_floor(ant):
    m = ant.model
    key = m.key("stand")
    assert lowest_point(m, key.qpos) == pytest.approx(0.0, abs=1e-3)
    # The stand key's ankles are where a zero control puts their targets.
    ctrl0 = np.clip(0.0, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
    qadr = m.jnt_qposadr[m.actuator_trnid[:, 0]]
    np.testing.assert_allclose(key.qpos[qadr], ctrl0, atol=1e-6)


@pytest.mark.parametrize("start", ["stand", "qpos0"])
def test_ant_zero_control_does_not_fall(ant, start):
    m = ant.model
    data = mujoco.MjData(m)
    if start == "stand":
        mujoco.mj_resetDataKeyframe(m, data, m.key("stand").id)
    lowest = np.inf
    for _ in range(int(round(2.0 / m.opt.timestep))):
        mujoco.mj_step(m, data)
        lowest = min(lowest, data.qpos[2])
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert lowest > 0.2
    assert data.xmat[m.body("torso").id][8] > 0.99
    assert ground_contacts(m, data) == set(ant.feet)
    assert np.abs(data.qvel).max() < 1e-2  # at rest


def test_trex_keyframes_round_trip(trex, tmp_path):
    """qpos -> keyframe clip -> keyframe file -> qpos is exact, and the clip's FK is MuJoCo's."""
    from motion.characters import clip_from_qpos, qpos_from_clip
    from motion.keyframes import load_keyframes, save_keyframes

    m = trex.model
    rng = np.random.default_rng(0)
    F = 5
    qpos = np.tile(m.qpos0, (F, 1))
    qpos[:, :3] += rng.uniform(-0.2, 0.2, (F, 3))
    rot = rng.normal(size=(F, 4))
    qpos[:, 3:7] = rot / np.linalg.norm(rot, axis=1, keepdims=True) * np.sign(rot[:, :1])
    for a in range(m.nu):  # within each range, the middle hinge off gimbal lock
        j = m.actuator_trnid[a, 0]
        lo, hi = np.clip(m.jnt_range[j], -1.2, 1.2)
        qpos[:, m.jnt_qposadr[j]] = rng.uniform(lo, hi, F)
    clip = clip_from_qpos(trex, qpos, fps=30.0)
    data = mujoco.MjData(m)
    for f in range(F):
        data.qpos[:] = qpos[f]
        mujoco.mj_kinematics(m, data)
        np.testing.assert_allclose(clip.global_positions()[f], data.xpos[1:], atol=1e-9)
    path = tmp_path / "trex.txt"
    save_keyframes(clip.to_up("y"), path, trex.layout)
    again = qpos_from_clip(trex, load_keyframes(path, trex.layout))
    np.testing.assert_allclose(again, qpos, atol=1e-8)
