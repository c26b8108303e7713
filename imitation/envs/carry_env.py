"""The carry task (MCP's "Carry"): take a box from a source table to a target table.

Scene (added to the humanoid's spec): a free box (``box_half_size`` 0.15 m, a 0.3 m cube of
``box_mass`` 5 kg) and two tables, mocap bodies placed per simulation through ``mocap_pos``/
``mocap_quat``: a square top (half side ``table_half_size`` 0.2 m, its surface at
``table_height`` 0.95 m, so that a box on it sits at the standing humanoid's chest) on a thin
post the legs fit beside. Tables collide with the character and the box, not with the floor;
nothing of the scene has a ground sensor, so the box on the floor is no fall.

At reset the source table stands at a distance drawn from ``source_distance`` in a uniform
direction from the character (which faces +x at the origin), the target table at a distance
from ``target_distance`` from the source, each turned by a uniform yaw; the box rests on the
source, aligned with it. Both distances are the paper's [0, 10] m. A table drawn inside the
character's footprint (nearer than the reach of its geoms below the table's top,
``TransferEnv.footprint``, plus the top's half diagonal: 0.58 m for the humanoid and the
biped) is moved out to its edge: drawn inside, the physics would fling the character
away. Tables may overlap each other (they do not collide); a target drawn at the source holds
the box from the start (it is placed).

Carrying is a virtual joint: a weld equality (``CARRY_WELD``) between the holding body
(``holder``, the torso, "chest") and the box, off in the model. When the holder touches the box
(comes within ``touch_distance``, 2 cm, of it: a distance sensor, read at each control step) and
the box is not on the target table, the weld is set to hold the box where
it is relative to the holder (each simulation's own ``eq_data``, through ``Batch.expand``) and
switched on (``eq_active``); when the box is on the target table (its centre above the top,
within the top's square, its lowest point at most ``place_tolerance`` above the surface) it is
switched off and the box drops onto the table. All of it is the simulations' state: it
snapshots and restores with them.

The task's logic (tables, weld, touch, goal, reward) is written against ``arrays``' namespace
(``torch_logic``): on the warp backend it runs in torch on the physics' device, the tables'
poses, ``eq_active`` and the per-world ``eq_data`` written into MuJoCo Warp's own arrays
(``writable``); the tables are drawn on the host (the native backend's draws), and the ids of
the boxes picked up come to the host on the steps that pick some up.

Observations: ``state`` as on the imitation task and ``goal`` (N, 27) in the character's heading
frame (positions relative to the root's horizontal position, heights above the ground, yaw
removed; quaternions (w, x, y, z), w >= 0): x_tar (3), q_tar (4), x_src (3), q_src (4) (where
the box's centre sits on the target and source tables, and their rotations), x_b (3), q_b (4),
v_b (3) (m/s), w_b (3) (rad/s) the box's position, rotation and velocities. The reward, in [0,
1], is the paper's 0.1 r_cv + 0.2 r_cp + 0.3 r_bv + 0.4 r_bp (section D, ``delivery_terms``:
r_cv = exp(-1.5 min(0, u_b . v_com - 1)^2), r_cp = exp(-0.25 ||x_com - x_b||^2), r_bv = exp(-1
min(0, u_tar . v_b - 1)^2), r_bp = exp(-0.5 ||x_b - x_tar||^2); horizontal, as the paper says,
but for r_bp, which is 3D: the target is the box's place on the table top, and a box held over
the table is not on it), with info also holding ``held`` (N,), 1 while the weld holds the box.

Characters: the humanoid carries with its torso ("chest", the paper's example link); the biped
has no arms, and its chest (the humanoid's, carrying the arms' and head's mass) is the only
body at the box's height, so it carries with the same link and the same touch rule: the box
comes to the chest, and the biped must bump it with its torso. Start states, termination (falls) and resets are
``TransferEnv``'s; the time limit is 30 s, to walk up to 10 m to the box and 10 m on with it.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from motion import quaternion as quat

from .arrays import constant, copy, float64, namespace
from .delivery_env import DeliveryConfig, DeliveryEnv
from .features import heading, heading_frame, yaw_quat, yaw_rotate

BOX = "carry_box"
TABLES = ("carry_source", "carry_target")
CARRY_WELD = "carry_weld"
TOUCH = "carry_touch"
TABLE_THICKNESS = 0.05  # m, the top slab
POST_HALF_SIZE = 0.05  # m


@dataclass(frozen=True)
class CarryConfig(DeliveryConfig):
    """``DeliveryConfig``'s fields (episode_seconds 30 s), and: box_half_size (m), box_mass
    (kg); table_height (m, the top's surface), table_half_size (m, half the top's side);
    source_distance, target_distance: ranges (m) of the character-to-source and
    source-to-target distances; holder: the body that picks the box up, when it comes within
    touch_distance (m) of the box (surface to surface); place_tolerance (m):
    how far above the target's surface the box's lowest point may be and count as placed;
    weights of (r_cv, r_cp, r_bv, r_bp) 0.1, 0.2, 0.3, 0.4."""

    box_half_size: float = 0.15
    box_mass: float = 5.0  # section D: 5 kg
    table_height: float = 0.95
    table_half_size: float = 0.2
    source_distance: tuple[float, float] = (0.0, 10.0)  # section D: [0 m, 10 m] from the character
    target_distance: tuple[float, float] = (0.0, 10.0)  # section D: [0 m, 10 m] from the source
    holder: str = "chest"
    touch_distance: float = 0.02
    place_tolerance: float = 0.15
    weights: tuple[float, float, float, float] = (0.1, 0.2, 0.3, 0.4)  # section D: (w_cv, w_cp, w_bv, w_bp)
    scales: tuple[float, float, float, float] = (1.5, 0.25, 1.0, 0.5)  # section D: r_cv, r_cp, r_bv, r_bp exponents


class CarryEnv(DeliveryEnv):
    """``DeliveryEnv`` with a box to carry between two tables (humanoid, biped)."""

    Config = CarryConfig
    torch_logic = True
    goal_size = 27
    diagnostics = DeliveryEnv.diagnostics + ("held",)  # held: 1 while the weld holds the box
    _snapshot_fields = DeliveryEnv._snapshot_fields + ("_weld",)

    def __init__(self, character: str = "humanoid", num_envs: int = 16, seed: int | None = None,
                 config: CarryConfig | None = None, *, backend: str = "native", device: str = "cpu"):
        super().__init__(character, num_envs, seed, config, backend=backend, device=device)
        model = self.model
        self._box = self._object = self.character.body_id(BOX)
        self._box_geom = int(model.body_geomadr[self._box])
        self._holder = self.character.body_id(self.config.holder)
        self._box_qpos = int(model.jnt_qposadr[model.body_jntadr[self._box]])
        self._source, self._target = (int(model.body_mocapid[self.character.body_id(t)]) for t in TABLES)
        self._touch = int(model.sensor_adr[model.sensor(TOUCH).id])
        self._weld_id = int(model.equality(CARRY_WELD).id)
        # what the task writes: host arrays, or (torch_arrays) the device's own
        self._mocap_pos, self._mocap_quat = self.sim.writable("mocap_pos"), self.sim.writable("mocap_quat")
        self._active = self.sim.writable("eq_active")
        self._weld = self.sim.writable("eq_data")
        self.clearance = self.footprint(self.config.table_height) + self.config.table_half_size * np.sqrt(2)  # m

    def _scene(self, spec: mujoco.MjSpec) -> None:
        cfg = self.config
        if spec.body(cfg.holder) is None:
            raise ValueError(f"the character has no body {cfg.holder!r} to carry with")
        G = mujoco.mjtGeom
        box = spec.worldbody.add_body(name=BOX)
        box.add_freejoint(name=BOX)
        # contype/conaffinity 3: the box meets the floor, the tables and the character (whose
        # geoms, 2/1, meet only what has bit 1 in conaffinity or bit 2 in contype).
        box.add_geom(name=BOX, type=G.mjGEOM_BOX, size=[cfg.box_half_size] * 3, mass=cfg.box_mass,
                     contype=3, conaffinity=3, rgba=[0.8, 0.6, 0.3, 1.0])
        top, post = cfg.table_half_size, POST_HALF_SIZE
        for name in TABLES:
            table = spec.worldbody.add_body(name=name, mocap=True)
            # contype 1 / conaffinity 2, as the floor: they meet the character and the box, not the floor.
            table.add_geom(name=f"{name}_top", type=G.mjGEOM_BOX, size=[top, top, TABLE_THICKNESS / 2],
                           pos=[0, 0, cfg.table_height - TABLE_THICKNESS / 2], contype=1, conaffinity=2)
            height = cfg.table_height - TABLE_THICKNESS
            table.add_geom(name=f"{name}_post", type=G.mjGEOM_BOX, size=[post, post, height / 2],
                           pos=[0, 0, height / 2], contype=1, conaffinity=2)
        spec.add_equality(name=CARRY_WELD, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                          name1=cfg.holder, name2=BOX, active=False)
        # A distance, not a contact: the holder is seen touching the box only at control steps,
        # 1/30 s apart, and a box it bumps may have bounced off by then.
        spec.add_sensor(name=TOUCH, type=mujoco.mjtSensor.mjSENS_GEOMDIST, objtype=mujoco.mjtObj.mjOBJ_BODY,
                        objname=cfg.holder, reftype=mujoco.mjtObj.mjOBJ_BODY, refname=BOX,
                        cutoff=2 * cfg.touch_distance)

    # --- the scene --------------------------------------------------------------------------

    def _reset_task(self, ids, qpos, qvel) -> None:
        cfg, n = self.config, len(ids)
        source = self._clear_of_character(self._around(np.zeros((n, 2)), cfg.source_distance), self.clearance)
        target = self._clear_of_character(self._around(source, cfg.target_distance), self.clearance)
        yaw = self.rng.uniform(0.0, 2.0 * np.pi, size=(n, 2))
        pos, rot = self._mocap_pos, self._mocap_quat
        pos[ids, self._source, :2], pos[ids, self._source, 2] = constant(source, like=pos), 0.0
        pos[ids, self._target, :2], pos[ids, self._target, 2] = constant(target, like=pos), 0.0
        rot[ids, self._source] = constant(yaw_quat(yaw[:, 0]), like=rot)
        rot[ids, self._target] = constant(yaw_quat(yaw[:, 1]), like=rot)
        b = self._box_qpos
        qpos[:, b:b + 2] = source
        qpos[:, b + 2] = cfg.table_height + cfg.box_half_size
        qpos[:, b + 3:b + 7] = yaw_quat(yaw[:, 0])
        self._active[ids, self._weld_id] = 0.0

    def table_points(self, table: int, ids=slice(None)) -> np.ndarray:
        """(k, 3) where the box's centre sits on ``table`` (0 source, 1 target), world frame."""
        point = copy(self.sim.live("mocap_pos")[ids, (self._source, self._target)[table]])
        point[:, 2] += self.config.table_height + self.config.box_half_size
        return point

    def held(self) -> np.ndarray:
        """(N,) whether the weld holds each simulation's box."""
        return self._active[:, self._weld_id] > 0.5

    def on_target(self) -> np.ndarray:
        """(N,) whether each box lies on its target table: its centre above the surface and
        within the top's square, its lowest point at most ``place_tolerance`` above it."""
        cfg, sim = self.config, self.sim
        box = sim.live("xpos")[:, self._box]
        xp = namespace(box)
        table = sim.live("mocap_pos")[:, self._target]
        local = yaw_rotate(-heading(sim.live("mocap_quat")[:, self._target]), box - table)
        surface = table[:, 2] + cfg.table_height
        up = sim.live("geom_xmat")[:, self._box_geom].reshape(-1, 3, 3)[:, 2, :]  # world z of the box's axes
        lowest = box[:, 2] - (xp.abs(up) * cfg.box_half_size).sum(axis=1)
        return ((xp.abs(local[:, :2]) <= cfg.table_half_size).all(axis=1) & (box[:, 2] >= surface)
                & (lowest <= surface + cfg.place_tolerance))

    # --- the step ---------------------------------------------------------------------------

    def _goal(self, ids, lin, ang) -> np.ndarray:
        root, yaw = self.root_frame(ids)
        b, sim, xp = self._box, self.sim, namespace(root)
        positions = xp.stack([self.table_points(1, ids), self.table_points(0, ids), sim.live("xpos")[ids, b]], axis=1)
        tables = sim.live("mocap_quat")[ids]
        rotations = xp.stack([tables[:, self._target], tables[:, self._source], sim.live("xquat")[ids, b]], axis=1)
        p, v, q = heading_frame(root, yaw, positions, xp.stack([lin[:, b], ang[:, b]], axis=1), rotations)
        return xp.concatenate([p[:, 0], q[:, 0], p[:, 1], q[:, 1], p[:, 2], q[:, 2], v[:, 0], v[:, 1]], axis=1)

    def _delivery_target(self) -> np.ndarray:
        return self.table_points(1)

    def _reward_terms(self, com_velocity: np.ndarray) -> dict[str, np.ndarray]:
        terms = super()._reward_terms(com_velocity)
        terms["held"] = float64(self.held())
        return terms

    def _after_step(self) -> None:
        """Pick up a touched box, put down a box on the target, for the next step."""
        held, placed = self.held(), self.on_target()
        touching = self.sim.live("sensordata")[:, self._touch] <= self.config.touch_distance
        take = self._nonzero(touching & ~held & ~placed)
        if len(take):
            xpos, xquat = self.sim.live("xpos")[take], self.sim.live("xquat")[take]
            holder_pos, holder_quat = xpos[:, self._holder], xquat[:, self._holder]
            inverse = quat.conjugate(holder_quat)
            weld = self._weld[take, self._weld_id]
            # The box held where it is: its pose in the holder's frame, anchored at its centre.
            weld[:, 0:3] = 0.0
            weld[:, 3:6] = quat.rotate(inverse, xpos[:, self._box] - holder_pos)
            weld[:, 6:10] = quat.multiply(inverse, xquat[:, self._box])
            self._weld[take, self._weld_id] = weld
            self._active[take, self._weld_id] = 1.0
        self._active[held & placed, self._weld_id] = 0.0

