"""Character: a compiled MuJoCo model plus what primo needs to know about it."""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..keyframes import KeyframeLayout


@dataclass(frozen=True)
class Hinge:
    """One hinge of a keyframe joint: its qpos and dof address and unit axis (3,), in the
    joint's body frame (z-up, x forward)."""

    name: str
    qpos: int
    dof: int
    axis: np.ndarray


@dataclass(eq=False)
class Character:
    """A simulated character, z-up, metres, x forward.

    model: the compiled ``mujoco.MjModel`` (timestep and integrator included).
    body_names: (B,) the bodies whose features make the state (every body but the world).
    end_effectors: bodies whose positions the imitation reward tracks (feet, hands, head).
    feet: bodies allowed to touch the ground (any other contact ends an episode).
    layout: the character's keyframe format (DeepMimic-style, y-up), or None.
    hinges: per keyframe joint, its hinges in the order MuJoCo composes them (intrinsic).
    Properties read off the model: ``kp``, ``kd`` (nu,) PD gains of the position actuators
    (N m / rad, N m s / rad), ``state_size``, ``action_size``, ``total_mass``.
    """

    name: str
    model: mujoco.MjModel
    end_effectors: tuple[str, ...]
    feet: tuple[str, ...]
    layout: KeyframeLayout | None = None
    hinges: dict[str, tuple[Hinge, ...]] = field(default_factory=dict)

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(self.model.body(i).name for i in range(1, self.model.nbody))

    @property
    def num_bodies(self) -> int:
        return self.model.nbody - 1

    @property
    def state_size(self) -> int:
        """Root height, then per body position (3), rotation (4), linear and angular velocity (3, 3)."""
        return 1 + 13 * self.num_bodies

    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def kp(self) -> np.ndarray:
        return self.model.actuator_gainprm[:, 0].copy()

    @property
    def kd(self) -> np.ndarray:
        return -self.model.actuator_biasprm[:, 2].copy()

    @property
    def total_mass(self) -> float:
        return float(self.model.body_mass[1:].sum())

    def standing_height(self, qpos: np.ndarray | None = None) -> float:
        """Top of the highest geom minus bottom of the lowest (metres), at ``qpos`` (default
        the model's rest pose)."""
        data = mujoco.MjData(self.model)
        if qpos is not None:
            data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, data)
        lo, hi = geom_z_extent(self.model, data)
        return float(hi.max() - lo.min())

    def forward_kinematics(self, qpos: np.ndarray) -> dict[str, np.ndarray]:
        """MuJoCo's kinematics of every frame of ``qpos`` (F, nq) at once, on a
        ``mujoco.batch.Batch`` of F simulations. Returns world ``xpos`` (F, nbody, 3),
        ``xquat`` (F, nbody, 4), ``geom_xpos`` (F, ngeom, 3), ``geom_xmat`` (F, ngeom, 9)."""
        from mujoco import batch

        qpos = np.asarray(qpos, dtype=np.float64).reshape(-1, self.model.nq)
        if len(qpos) == 0:
            m = self.model
            return {"xpos": np.zeros((0, m.nbody, 3)), "xquat": np.zeros((0, m.nbody, 4)),
                    "geom_xpos": np.zeros((0, m.ngeom, 3)), "geom_xmat": np.zeros((0, m.ngeom, 9))}
        sims = batch.Batch(self.model, nsim=len(qpos), nthread=0)
        fields = {k: sims.bind(k) for k in ("xpos", "xquat", "geom_xpos", "geom_xmat")}
        sims.bind("qpos")[:] = qpos
        sims.forward(stage=mujoco.mjtStage.mjSTAGE_POS)
        return {k: np.array(v) for k, v in fields.items()}

    def body_id(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if i < 0:
            raise KeyError(f"character {self.name!r} has no body {name!r}")
        return i


def geom_z_extent(model: mujoco.MjModel, data: mujoco.MjData | None = None, *,
                  geom_xpos: np.ndarray | None = None, geom_xmat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest world z (..., ngeom) of each geom, exact for spheres, capsules,
    boxes, cylinders and ellipsoids; planes are left out (+inf, -inf). From ``data`` or from
    ``geom_xpos`` (..., ngeom, 3) and ``geom_xmat`` (..., ngeom, 9) of many frames."""
    if data is not None:
        geom_xpos, geom_xmat = data.geom_xpos, data.geom_xmat
    rz = geom_xmat.reshape(geom_xmat.shape[:-1] + (3, 3))[..., 2, :]  # world z of each geom axis
    size = np.broadcast_to(model.geom_size, rz.shape)
    t = model.geom_type
    G = mujoco.mjtGeom
    r, half = size[..., 0], size[..., 1]
    reach = np.select(
        [t == int(G.mjGEOM_SPHERE), t == int(G.mjGEOM_CAPSULE), t == int(G.mjGEOM_BOX),
         t == int(G.mjGEOM_CYLINDER), t == int(G.mjGEOM_ELLIPSOID)],
        [r, np.abs(rz[..., 2]) * half + r, (np.abs(rz) * size).sum(axis=-1),
         np.abs(rz[..., 2]) * half + r * np.sqrt(np.clip(1 - rz[..., 2] ** 2, 0, 1)),
         np.sqrt(((rz * size) ** 2).sum(axis=-1))], default=0.0)
    z = geom_xpos[..., 2]
    plane = t == int(G.mjGEOM_PLANE)
    return np.where(plane, np.inf, z - reach), np.where(plane, -np.inf, z + reach)


SPHERICAL_AXES = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))  # J_y, J_x, J_z
REVOLUTE_AXIS = (0.0, -1.0, 0.0)  # DeepMimic's revolute joints turn about their z: MuJoCo's -y


def hinges_for_layout(model: mujoco.MjModel, layout: KeyframeLayout) -> dict[str, tuple[Hinge, ...]]:
    """Each layout joint's hinges, checking the model against the layout: a body named after
    each joint, parented as the layout says, at the layout's offset (turned from y-up to z-up);
    spherical joints hold three hinges about -y, x, z in that order, revolute ones one hinge
    about -y, fixed ones none; the root holds a free joint. Raises ValueError on a mismatch."""
    out: dict[str, tuple[Hinge, ...]] = {}
    expected = {"root": None, "spherical": 3, "revolute": 1, "fixed": 0}
    for i, (name, kind) in enumerate(zip(layout.joint_names, layout.kinds)):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if b >= 0 and layout.parents[i] >= 0:
            parent = model.body(int(model.body_parentid[b])).name
            if parent != layout.joint_names[layout.parents[i]]:
                raise ValueError(f"keyframe joint {name!r}: its body's parent is {parent!r}, the layout says "
                                 f"{layout.joint_names[layout.parents[i]]!r}")
            x, y, z = layout.offsets[i]
            if not np.allclose(model.body_pos[b], (x, -z, y), atol=1e-9):
                raise ValueError(f"keyframe joint {name!r}: body at {model.body_pos[b]} but the layout's offset "
                                 f"{layout.offsets[i]} (y-up) is {(x, -z, y)} z-up")
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if b < 0:
            raise ValueError(f"keyframe joint {name!r} has no body of that name in the model")
        first, count = model.body_jntadr[b], model.body_jntnum[b]
        joints = list(range(first, first + count)) if count > 0 else []
        if kind == "root":
            if len(joints) != 1 or model.jnt_type[joints[0]] != mujoco.mjtJoint.mjJNT_FREE:
                raise ValueError(f"keyframe root {name!r} must hold one free joint")
            out[name] = ()
            continue
        if len(joints) != expected[kind] or any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
            raise ValueError(f"keyframe joint {name!r} is {kind} but its body has {len(joints)} joints "
                             f"(expected {expected[kind]} hinges)")
        axes = SPHERICAL_AXES if kind == "spherical" else (REVOLUTE_AXIS,) if kind == "revolute" else ()
        got = np.array([model.jnt_axis[j] for j in joints]).reshape(len(joints), 3)
        if not np.allclose(got, np.array(axes).reshape(len(joints), 3)):
            raise ValueError(f"keyframe joint {name!r}: hinge axes {[tuple(model.jnt_axis[j]) for j in joints]} "
                             f"are not the {kind} convention {axes}")
        out[name] = tuple(Hinge(model.joint(j).name, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]),
                                model.jnt_axis[j].copy()) for j in joints)
    return out
