"""The seam between the batch envs and the physics: N simulations of one character (and a task's
scene), stepped one control step a call, behind ``PhysicsBackend``.

A backend is chosen by name and device: ``backend="native"`` (the default: ``sim.Simulation``
on ``mujoco.batch.Batch``, ``device="cpu"`` only) or ``backend="warp"`` (``warp_sim.WarpSimulation``
on MuJoCo Warp, ``device="cpu"`` or ``"cuda"``). Adding one is one module whose class implements
``PhysicsBackend`` plus one line in ``BACKENDS``; the task envs reach the physics only through
this interface. Entries are "module:Class" strings, so naming the backends imports no physics.
What every backend shares is here too: the character compiled with its ground sensors
(``compile_character``) and what follows from the live arrays (``BatchPhysics``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .arrays import copy
from .tasks import load

#: name -> "module:Class" of a class implementing ``PhysicsBackend``.
BACKENDS: dict[str, str] = {
    "native": "imitation.envs.sim:Simulation",
    "warp": "imitation.envs.warp_sim:WarpSimulation",
}
#: The devices a backend may run on.
DEVICES = ("cpu", "cuda")
#: The floor geom every character's model has; the ground sensors look for contacts with it.
FLOOR = "floor"


@dataclass
class StepErrors:
    """Simulations that failed during a call: ids (k,), and each one's message."""

    ids: np.ndarray
    messages: list[str]

    @classmethod
    def none(cls) -> "StepErrors":
        return cls(np.zeros(0, dtype=np.int64), [])


class PhysicsBackend(Protocol):
    """``num_envs`` simulations of ``character`` at ``physics_hz``, controlled at ``control_hz``
    (``substeps`` physics steps per control step, ``dt`` s per control step).

    Live arrays (N, ...) of the simulations' state, current after each call: ``qpos``, ``qvel``,
    ``ctrl`` (writable), ``xpos``, ``xquat`` (N, nbody, ...), ``cvel``, ``subtree_com``,
    ``sensordata``. ``data(name)``: any other per-simulation field of ``mjData`` by name (e.g.
    ``cfrc_ext``, ``mocap_pos``, ``eq_active``, ``geom_xpos``), live and writable where MuJoCo
    lets one write it; ``model_field(name)``: a per-simulation copy of a field of ``mjModel``
    (e.g. ``eq_data``), writable, (N, ...); ``writable(name)``: either, as the env logic writes
    it (host arrays, or the device's own where the logic runs there). Built with ``device``
    ("cpu", "cuda"): a backend refuses, with a ValueError, a device it cannot run on.
    """

    character: object  # motion.characters.Character of the compiled model (with the task's scene)
    model: object  # mujoco.MjModel
    num_envs: int
    substeps: int
    physics_hz: float
    control_hz: float
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    cvel: np.ndarray
    subtree_com: np.ndarray
    sensordata: np.ndarray

    @property
    def dt(self) -> float: ...

    def step(self, ctrl: np.ndarray) -> StepErrors:
        """Apply PD targets ``ctrl`` (N, nu) rad and advance one control step; simulations that
        failed (an error, or a blow-up the engine reset) are returned for the caller to reset."""

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, forward: bool = True) -> StepErrors:
        """Put simulations ``ids`` (k,) in state (qpos (k, nq), qvel (k, nv)); with ``forward``
        compute their kinematics (without, they stay stale until the next ``step``)."""

    def snapshot(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as named arrays."""

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Return to a ``snapshot``: the next step continues exactly as it would have."""

    def body_velocities(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """World linear velocity at each body's origin and angular velocity, (k, nbody, 3) each."""

    def ground_contact(self) -> np.ndarray:
        """(N,) whether any body of the character that is not a foot touches the ground."""

    def data(self, name: str) -> np.ndarray: ...

    def model_field(self, name: str) -> np.ndarray: ...

    def writable(self, name: str): ...


def backend_names() -> list[str]:
    return sorted(BACKENDS)


def make_physics(backend: str, character: str, num_envs: int, physics_hz: float, control_hz: float,
                 nthread: int = 0, edit: Callable | None = None, device: str = "cpu") -> PhysicsBackend:
    """``num_envs`` simulations of ``character`` on the backend called ``backend``, on ``device``;
    ``edit`` (an MjSpec edit) adds a task's scene. An unknown backend or device is a ValueError
    naming the known ones."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown physics backend {backend!r}; known: {', '.join(backend_names())}")
    if device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; known: {', '.join(DEVICES)}")
    return load(BACKENDS[backend])(character, num_envs, physics_hz, control_hz, nthread=nthread, edit=edit,
                                   device=device)


def compile_character(character: str, num_envs: int, physics_hz: float, control_hz: float,
                      edit: Callable | None = None):
    """The character of every backend: ``motion.characters.load(character)`` at ``physics_hz``,
    with a contact sensor (``found``) between each body with geoms but the feet and the floor
    (``ground_<body>``), then the task's ``edit``. Returns (Character, substeps per control step);
    rates that are not a whole multiple, or no simulations, are ValueErrors."""
    import mujoco

    from motion import characters

    if num_envs < 1:
        raise ValueError(f"num_envs must be at least 1, got {num_envs}")
    substeps = physics_hz / control_hz
    if abs(substeps - round(substeps)) > 1e-9 or round(substeps) < 1:
        raise ValueError(f"physics_hz ({physics_hz:g}) must be a whole multiple of control_hz ({control_hz:g})")
    feet: tuple[str, ...] = characters.load(character).feet

    def prepare(spec: mujoco.MjSpec) -> None:
        spec.option.timestep = 1.0 / physics_hz
        for body in spec.bodies:
            if body.name and body.name != spec.worldbody.name and body.name not in feet and body.geoms:
                spec.add_sensor(name=f"ground_{body.name}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body.name,
                                reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=FLOOR, intprm=[1, 0, 1])
        if edit is not None:  # the caller's own additions (sensors, sites), after these
            edit(spec)

    return characters.load(character, edit=prepare), int(round(substeps))


class BatchPhysics:
    """What follows from a backend's live arrays, the same on every backend: ``dt``, body
    velocities, ground contact, snapshots. A backend sets ``model``, ``num_envs``, ``control_hz``
    and the live arrays (``data(name)`` among them), then calls ``_init_derived``; it keeps its
    own clock (``_clock_now``, ``_set_clock``) where it has one beyond ``time``."""

    model: object
    num_envs: int
    control_hz: float
    xpos: np.ndarray
    cvel: np.ndarray
    subtree_com: np.ndarray
    sensordata: np.ndarray

    def _init_derived(self) -> None:
        model = self.model
        self._root_of_body = model.body_rootid.copy()
        ground = [i for i in range(model.nsensor) if model.sensor(i).name.startswith("ground_")]
        self._ground_adr = model.sensor_adr[np.array(ground, dtype=np.int64)]
        # State beyond qpos and qvel that a task's scene may hold (tables, attachments): only where
        # the model has it, so that a character alone snapshots as before.
        self._scene_state = ((("mocap_pos", "mocap_quat") if model.nmocap else ())
                             + (("eq_active",) if model.neq else ()))

    def _clock_now(self) -> np.ndarray:
        """(N,) the backend's clock, s: MuJoCo's ``time`` unless the backend keeps its own."""
        return np.array(self.time)

    def _set_clock(self, clock: np.ndarray) -> None:
        """Restore the backend's own clock (none here)."""

    def snapshot(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on (qpos, qvel, the solver's warm start, clocks, and
        where the model has them the mocap bodies' poses and which equalities are active; a task
        that sets ``eq_data`` snapshots its ``model_field`` itself). The same arrays on every
        backend, so a snapshot of one restores on another."""
        out = {"qpos": np.array(self.qpos), "qvel": np.array(self.qvel), "qacc_warmstart": np.array(self.qacc_warmstart),
               "time": np.array(self.time), "clock": self._clock_now()}
        out.update({k: np.array(self.data(k)) for k in self._scene_state})
        return out

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Return to a ``snapshot``: the next step continues exactly as it would have."""
        if arrays["qpos"].shape != self.qpos.shape:
            raise ValueError(f"the snapshot holds {arrays['qpos'].shape[0]} simulations of nq "
                             f"{arrays['qpos'].shape[1]}, this batch {self.num_envs} of nq {self.model.nq}")
        for k in self._scene_state:  # before set_state: its kinematics depend on them
            self.data(k)[:] = arrays[k]
        self.set_state(np.arange(self.num_envs), arrays["qpos"], arrays["qvel"])
        self.qacc_warmstart[:] = arrays["qacc_warmstart"]
        self.time[:] = arrays["time"]
        self._set_clock(arrays["clock"])

    @property
    def dt(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_hz

    def live(self, name: str):
        """A live field (qpos, qvel, xpos, xquat, cvel, subtree_com, sensordata, ...) as the env
        logic reads it: the host array, or where a backend keeps the env logic on its device
        (``WarpSimulation.use_device_arrays``) a float64 torch tensor there."""
        value = getattr(self, name, None)
        return self.data(name) if value is None else value

    def writable(self, name: str):
        """A per-simulation field the env logic writes as well as reads (a scene's ``mocap_pos``,
        ``mocap_quat``, ``eq_active``; ``eq_data``, the model's per-simulation copy): the host
        array (``data(name)``, ``model_field("eq_data")``), or where a backend keeps the env
        logic on its device the device's own array (``WarpSimulation.writable``)."""
        return self.model_field(name) if name == "eq_data" else self.data(name)

    def body_velocities(self, ids: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """World linear velocity at each body's origin and angular velocity, (n, nbody, 3) each,
        of simulations ``ids`` (all by default), from MuJoCo's com-based ``cvel`` (rotation
        first, at the tree's subtree centre of mass); arrays as ``live`` gives them."""
        return spatial_to_body_velocity(self.live("cvel")[ids], self.live("xpos")[ids],
                                        self.live("subtree_com")[ids], self._root_of_body)

    def ground_contact(self) -> np.ndarray:
        """(N,) whether any body that is not a foot touches the ground (as ``live`` gives arrays)."""
        if len(self._ground_adr) == 0:
            return np.zeros(self.num_envs, dtype=bool)
        return (self.live("sensordata")[:, self._ground_adr] > 0).any(axis=1)


def spatial_to_body_velocity(cvel: np.ndarray, xpos: np.ndarray, subtree_com: np.ndarray,
                             root_of_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., nbody, 3) linear velocity at each body origin and angular velocity, world frame,
    from ``cvel`` (..., nbody, 6) taken at ``subtree_com`` of each body's tree root. numpy
    arrays or torch tensors (``arrays``)."""
    ang = copy(cvel[..., :3])  # a copy: bound batch fields are read-only views
    r = xpos - subtree_com[..., root_of_body, :]
    lin = copy(cvel[..., 3:])
    # lin + ang x r, written out (np.cross costs more than the arithmetic on small arrays)
    wx, wy, wz = ang[..., 0], ang[..., 1], ang[..., 2]
    lin[..., 0] += wy * r[..., 2] - wz * r[..., 1]
    lin[..., 1] += wz * r[..., 0] - wx * r[..., 2]
    lin[..., 2] += wx * r[..., 1] - wy * r[..., 0]
    return lin, ang
