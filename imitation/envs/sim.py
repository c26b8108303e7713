"""The native physics backend (``backend="native"``): N simulations of one character on
``mujoco.batch.Batch``, stepped one control step a call; it implements ``physics.PhysicsBackend``.

PD control runs inside MuJoCo: the characters' position actuators turn targets into torques at
every substep, so a control step is one ``Batch.step(nstep=substeps)`` on the C++ thread pool.
Ground contact of every body but the feet is read from MuJoCo contact sensors (``found``,
``physics.compile_character``), so termination comes from contacts, not heights.
"""
from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np
from mujoco import batch

from .physics import BatchPhysics, StepErrors, compile_character


class Simulation(BatchPhysics):
    """``num_envs`` simulations of ``character`` at ``physics_hz``, controlled at ``control_hz``.

    Bound live arrays, (N, ...): ``qpos``, ``qvel``, ``ctrl`` (state, writable) and ``xpos``,
    ``xquat``, ``cvel``, ``subtree_com``, ``sensordata`` (derived, current after each call at the
    new state). ``body_velocities()`` gives each body's world linear and angular velocity.
    """

    def __init__(self, character: str, num_envs: int, physics_hz: float, control_hz: float, nthread: int = 0,
                 edit: Callable[[mujoco.MjSpec], None] | None = None, device: str = "cpu"):
        if device != "cpu":
            raise ValueError(f"the native physics backend runs on the CPU, not on {device!r}: "
                             "backend='warp' runs on 'cuda'")
        self.character, self.substeps = compile_character(character, num_envs, physics_hz, control_hz, edit)
        self.physics_hz, self.control_hz = float(physics_hz), float(control_hz)
        model = self.character.model
        self.model = model
        self.num_envs = num_envs
        self.batch = batch.Batch(model, nsim=num_envs, nthread=nthread)
        b = self.batch
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.xpos, self.xquat, self.cvel = b.bind("xpos"), b.bind("xquat"), b.bind("cvel")
        self.subtree_com, self.sensordata = b.bind("subtree_com"), b.bind("sensordata")
        # MuJoCo resets a simulation whose state blows up (NaN, Inf, huge values) and goes on: its
        # clock then falls behind the one kept here, which is how such resets are noticed.
        self.time = b.bind("time")
        self.qacc_warmstart = b.bind("qacc_warmstart")
        self._clock = np.array(self.time)
        self._bound: dict[str, np.ndarray] = {}
        self._init_derived()

    def _run(self, call) -> StepErrors:
        try:
            call()
        except batch.SimulationError as e:
            failed = np.asarray(e.ids, dtype=np.int64)
            return StepErrors(failed, [self.batch.error(int(i)) for i in failed])
        return StepErrors.none()

    def step(self, ctrl: np.ndarray) -> StepErrors:
        """Apply PD targets ``ctrl`` (N, nu) rad and advance one control step. Simulations that
        MuJoCo raised in keep their previous state and are returned for the caller to reset."""
        self.ctrl[:] = ctrl
        errors = self._run(lambda: self.batch.step(nstep=self.substeps, stage=mujoco.mjtStage.mjSTAGE_VEL))
        self._clock[np.setdiff1d(np.arange(self.num_envs), errors.ids)] += self.substeps * self.model.opt.timestep
        reset = np.flatnonzero(np.abs(self.time - self._clock) > 0.5 * self.model.opt.timestep)
        reset = np.setdiff1d(reset, errors.ids)
        self._clock[reset] = self.time[reset]
        return StepErrors(np.concatenate([errors.ids, reset]),
                          errors.messages + ["unstable: MuJoCo reset the simulation (NaN, Inf or huge values)"] * len(reset))

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, forward: bool = True) -> StepErrors:
        """Put simulations ``ids`` (k,) in state (qpos (k, nq), qvel (k, nv)) and, with
        ``forward``, compute their kinematics into the bound fields (without, those stay stale
        until the next ``step``, which computes everything from the state: for a caller that
        knows the kinematics already). Their controls are whatever the next ``step`` sets."""
        if len(ids) == 0:
            return StepErrors.none()
        # The state rows are written directly (Batch.reset costs ~0.5 ms a call right after a step):
        # positions, velocities, the solver's warm start; nothing else in them is ever changed.
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.qacc_warmstart[ids] = 0.0
        # Clocks start at 1 s, not 0, so that a blow-up on the very first substep (MuJoCo's reset
        # sets time to 0) is noticed too; nothing in the simulation depends on time.
        self.time[ids] = 1.0
        self._clock[ids] = 1.0
        if not forward:
            return StepErrors.none()
        return self._run(lambda: self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_VEL))

    def _clock_now(self) -> np.ndarray:
        return self._clock.copy()

    def _set_clock(self, clock: np.ndarray) -> None:
        self._clock[:] = clock

    def data(self, name: str) -> np.ndarray:
        """The live (N, ...) array of ``mjData`` field ``name`` of every simulation (bound once:
        a binding costs ~10 us, and the env logic reads some fields several times a step)."""
        if name not in self._bound:
            self._bound[name] = self.batch.bind(name)
        return self._bound[name]

    def model_field(self, name: str) -> np.ndarray:
        """A per-simulation (N, ...) copy of ``mjModel`` field ``name``, written back through
        ``Batch.expand`` (each simulation's own, e.g. a weld's ``eq_data``)."""
        return self.batch.expand(name)

