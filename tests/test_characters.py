"""The humanoid and biped against the paper's Table 3 and DeepMimic's humanoid description."""
import json

import mujoco
import numpy as np
import pytest

from conftest import REPO, SHARED, needs_shared
from motion import characters

TABLE3 = {  # bodies, mass kg, standing height m, nv, actuators, state features
    "humanoid": (15, 45.0, 1.62, 34, 28, 196),
    "biped": (8, 42.0, 1.34, 23, 17, 105),
}
CHARACTER = SHARED / "characters" / "deepmimic_humanoid3d.txt"
DEEPMIMIC_KP = {"chest": 1000, "neck": 100, "hip": 500, "knee": 500, "ankle": 400, "shoulder": 400, "elbow": 300}


@pytest.mark.parametrize("name", TABLE3)
def test_table3(name):
    c = characters.load(name)
    bodies, mass, height, nv, nu, state = TABLE3[name]
    assert c.num_bodies == bodies
    assert c.total_mass == pytest.approx(mass, abs=1e-9)
    assert c.standing_height() == pytest.approx(height, abs=0.01)
    assert c.model.nv == nv and c.model.nu == nu == c.action_size
    assert c.state_size == state == 1 + 13 * bodies


@pytest.mark.parametrize("name", TABLE3)
def test_every_hinge_has_one_position_actuator(name):
    m = characters.load(name).model
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert sorted(m.actuator_trnid[:, 0]) == hinges
    np.testing.assert_array_equal(m.actuator_ctrlrange, m.jnt_range[m.actuator_trnid[:, 0]])
    c = characters.load(name)
    assert np.all(c.kp > 0) and np.allclose(c.kd, c.kp / 10)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_humanoid_gains_are_deepmimics():
    c = characters.load("humanoid")
    for a in range(c.model.nu):
        joint = c.model.joint(c.model.actuator_trnid[a, 0]).name
        part = next(k for k in DEEPMIMIC_KP if k in joint)
        assert c.kp[a] == DEEPMIMIC_KP[part], joint


@needs_shared(CHARACTER)
def test_humanoid_matches_deepmimic_description():
    doc = json.loads(CHARACTER.read_text())
    c = characters.load("humanoid")
    m = c.model
    to_z_up = lambda v: np.array([v[0], -v[2], v[1]])  # noqa: E731
    for joint, body in zip(doc["Skeleton"]["Joints"], doc["BodyDefs"]):
        b = c.body_id(joint["Name"])
        if joint["Parent"] >= 0:
            np.testing.assert_allclose(m.body_pos[b], to_z_up([joint["AttachX"], joint["AttachY"], joint["AttachZ"]]))
            assert m.body(int(m.body_parentid[b])).name == doc["Skeleton"]["Joints"][joint["Parent"]]["Name"]
        assert m.body_mass[b] == pytest.approx(body["Mass"])
        kind = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
                "box": mujoco.mjtGeom.mjGEOM_BOX}[body["Shape"]]
        assert m.geom_type[m.body_geomadr[b]] == kind
        torque = joint.get("TorqueLim", 0)
        for a in range(m.nu):
            if m.jnt_bodyid[m.actuator_trnid[a, 0]] == b:
                np.testing.assert_allclose(m.actuator_forcerange[a], [-torque, torque])
    # Knees and elbows are hard-limited as in DeepMimic; spherical ranges bound the PD targets.
    limited = {m.joint(j).name for j in range(m.njnt) if m.jnt_limited[j]}
    assert limited == {"right_knee", "left_knee", "right_elbow", "left_elbow"}


def test_biped_is_built_from_the_humanoid():
    assert not (REPO / "motion" / "characters" / "biped.xml").exists()
    h, b = characters.load("humanoid"), characters.load("biped")
    assert set(b.body_names) <= set(h.body_names)
    assert set(h.body_names) - set(b.body_names) == {"neck", "right_shoulder", "right_elbow", "right_wrist",
                                                     "left_shoulder", "left_elbow", "left_wrist"}
    for name in b.body_names:
        np.testing.assert_array_equal(b.model.body_pos[b.body_id(name)], h.model.body_pos[h.body_id(name)])
    assert b.layout.joint_names == ("root", "chest", "right_hip", "right_knee", "right_ankle", "left_hip",
                                    "left_knee", "left_ankle")


def test_unknown_character():
    with pytest.raises(ValueError, match="unknown character"):
        characters.load("dragon")


@pytest.mark.parametrize("name", TABLE3)
def test_rest_pose_stands_on_the_floor(name):
    c = characters.load(name)
    d = mujoco.MjData(c.model)
    mujoco.mj_kinematics(c.model, d)
    lo, _ = characters.geom_z_extent(c.model, d)
    assert lo.min() == pytest.approx(0.0, abs=1e-6)
