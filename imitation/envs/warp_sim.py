"""The MuJoCo Warp physics backend (``backend="warp"``): N simulations of one character as the
worlds of one ``mujoco_warp`` model, on ``device="cpu"`` or ``"cuda"``; it implements
``physics.PhysicsBackend`` with the native backend's semantics (``sim.Simulation``).

The same compiled ``MjModel`` (``physics.compile_character``) is put on the device. A control
step is MuJoCo's split step, as the native batch runs it: ``step2`` (actuation, constraint solve,
integration) then ``step1`` (kinematics, collisions, position and velocity sensors at the new
state), ``substeps`` times; on CUDA those launches are one captured graph. So after every call
the derived fields (xpos, cvel, subtree_com, sensordata, geom poses) are current at the new
state, and ``cfrc_ext`` is the last substep's, exactly as on the native backend.

The seam stays numpy, float64: every field a caller reads or writes is a host array (N, ...)
in the native backend's shapes, copied from the device after each call and, for the fields a
caller may write (state, controls, mocap poses, active equalities, per-world ``eq_data``),
back to it before the next one. MuJoCo Warp computes in float32, which is where the two
backends' trajectories part (``tests/test_warp_backend.py`` states by how much).

With ``use_device_arrays()`` (the env logic in torch on the device: every task's) the seam is
torch instead: ``live``, ``writable`` (a scene's mocap poses, ``eq_active``, the per-world
``eq_data``), ``step``, ``set_state`` and ``forward`` read and write zero-copy torch views of
MuJoCo Warp's own arrays (``wp.to_torch``), with no host copy per call (only whether any world
failed, a flag, comes to the host each step); the host arrays are brought up to date for
snapshots. On CUDA, torch's default stream and Warp's (blocking) stream
are ordered, so what torch writes into a view is what the next launch reads.

Failures: MuJoCo Warp neither raises nor resets a simulation that blows up; a world whose state
is no longer finite or beyond MuJoCo's 1e10 bound, or whose contacts or constraints overflowed
the buffers (sized here per world, ``nconmax``/``njmax``), is reported failed with its message
(the caller resets it), never stepped on silently.

Kernels compile on first use per model and are cached by Warp on disk (``~/.cache/warp``, or
``WARP_CACHE_PATH``); a cached model loads in seconds.
"""
from __future__ import annotations

import os
from typing import Callable

import numpy as np

from .physics import BatchPhysics, StepErrors, compile_character

#: Fields a caller may write, pushed to the device before each call (the rest are outputs).
INPUTS = ("qpos", "qvel", "ctrl", "qacc_warmstart", "time", "mocap_pos", "mocap_quat", "eq_active",
          "qfrc_applied", "xfrc_applied")
#: Fields the device-array mode reads and writes as torch views from the start (others, such as
#: ``cfrc_ext`` or a scene's ``mocap_pos``, become views when first asked for).
VIEWS = ("qpos", "qvel", "ctrl", "xpos", "xquat", "cvel", "subtree_com", "sensordata", "time", "qacc_warmstart",
         "geom_xpos", "geom_xmat")
#: MuJoCo's bound on state values (mjMAXVAL): beyond it the native backend resets a simulation.
MAX_VALUE = 1e10
#: Contacts and constraint rows allocated per world: a humanoid lying flat has about 30 contacts.
NCONMAX = 96
NJMAX = 512


def _warp():
    """warp and mujoco_warp, imported on first use (an optional dependency: ``pip install
    -e .[warp]``), with Warp's start-up banner off."""
    try:
        import warp
        # no start-up banner, no line per kernel module loaded (before mujoco_warp's import, which
        # initialises Warp); warnings and errors still print
        warp.config.quiet = True
        warp.config.log_level = max(warp.config.log_level, warp.LOG_WARNING)
        if os.environ.get("WARP_CACHE_PATH"):
            warp.config.kernel_cache_dir = os.environ["WARP_CACHE_PATH"]
        import mujoco_warp
    except ImportError as e:
        raise ImportError("backend='warp' needs MuJoCo Warp: pip install -e '.[warp]' "
                          f"(with -c requirements.lock) ({e})") from e
    warp.init()
    return warp, mujoco_warp


class WarpSimulation(BatchPhysics):
    """``num_envs`` simulations of ``character`` at ``physics_hz``, controlled at ``control_hz``,
    as MuJoCo Warp worlds on ``device``. Host arrays (N, ...), float64 where MuJoCo's are:
    ``qpos``, ``qvel``, ``ctrl`` (writable), ``xpos``, ``xquat``, ``cvel``, ``subtree_com``,
    ``sensordata``; ``data(name)``/``model_field(name)`` for other fields. ``nthread`` is
    ignored (Warp schedules its own)."""

    def __init__(self, character: str, num_envs: int, physics_hz: float, control_hz: float, nthread: int = 0,
                 edit: Callable | None = None, device: str = "cpu"):
        wp, mjw = _warp()
        if device == "cuda" and not wp.is_cuda_available():
            raise ValueError("device 'cuda': Warp finds no CUDA device on this machine (use device='cpu')")
        self.device = device
        self._wp, self._mjw = wp, mjw
        self.character, self.substeps = compile_character(character, num_envs, physics_hz, control_hz, edit)
        self.physics_hz, self.control_hz = float(physics_hz), float(control_hz)
        model = self.model = self.character.model
        self.num_envs = N = num_envs
        with wp.ScopedDevice(device):
            # eq_data per world: carry's weld is set where the box is when it is picked up.
            try:
                self._m = mjw.put_model(model, batch_sizes={"eq_data": N} if model.neq else None)
            except NotImplementedError as e:  # a feature of the model MuJoCo Warp lacks
                raise ValueError(f"backend 'warp' cannot simulate the {character}'s model with this task's scene: "
                                 f"MuJoCo Warp {mjw.__version__} does not support {e}") from e
            self._m.opt.warn_overflow = 0  # overflows are reported as failures instead
            self._d = mjw.make_data(model, nworld=N, nconmax=NCONMAX, njmax=NJMAX)
        self._host: dict[str, np.ndarray] = {}
        self._model_host: dict[str, np.ndarray] = {}
        self.qpos, self.qvel, self.ctrl = self.data("qpos"), self.data("qvel"), self.data("ctrl")
        self.xpos, self.xquat, self.cvel = self.data("xpos"), self.data("xquat"), self.data("cvel")
        self.subtree_com, self.sensordata = self.data("subtree_com"), self.data("sensordata")
        self.time, self.qacc_warmstart = self.data("time"), self.data("qacc_warmstart")
        self._overflow = self._d.overflow
        self._init_derived()
        self._graph, self._warm = None, False
        self._stale = True  # step1 (stages at the current state) has not run since the state changed
        self.device_arrays = False
        self._views: dict = {}

    # --- host <-> device ------------------------------------------------------------------------

    def data(self, name: str) -> np.ndarray:
        """The host (N, ...) array of ``mjData`` field ``name`` of every simulation, in the
        native backend's shape (matrices as 9 numbers); current after each call, and for the
        fields a caller may write (``INPUTS``) taken to the device at the next call."""
        if name not in self._host:
            field = getattr(self._d, name, None)
            if field is None or not hasattr(field, "numpy"):
                raise KeyError(f"MuJoCo Warp's Data has no per-world field {name!r}")
            value = field.numpy()
            # float64 as MuJoCo's, flags as uint8 (the native eq_active), matrices flat
            dtype = np.float64 if value.dtype.kind == "f" else np.uint8 if value.dtype == bool else value.dtype
            if value.ndim == 4:
                value = value.reshape(value.shape[0], value.shape[1], 9)
            self._host[name] = value.astype(dtype)
        return self._host[name]

    def model_field(self, name: str) -> np.ndarray:
        """A per-simulation (N, ...) copy of ``mjModel`` field ``name``, writable, taken to the
        device at the next call. Only fields MuJoCo Warp batches per world: ``eq_data``."""
        if name != "eq_data":
            raise KeyError(f"backend 'warp' keeps only eq_data per simulation, not {name!r}")
        if name not in self._model_host:
            value = getattr(self.model, name)
            self._model_host[name] = np.repeat(value[None].astype(np.float64), self.num_envs, axis=0)
        return self._model_host[name]

    def _push(self) -> None:
        wp = self._wp
        for name in INPUTS:
            if name in self._host:
                field, host = getattr(self._d, name), self._host[name]
                field.assign(wp.array(host.astype(bool) if field.dtype == wp.bool else host, dtype=field.dtype,
                                      device="cpu"))
        if "eq_data" in self._model_host:
            field = self._m.eq_data
            host = self._model_host["eq_data"]
            width = field.dtype._length_
            padded = np.zeros(host.shape[:2] + (width,))
            padded[..., :host.shape[2]] = host
            field.assign(wp.array(padded, dtype=field.dtype, device="cpu"))

    def _pull(self) -> None:
        for name, host in self._host.items():
            host[...] = getattr(self._d, name).numpy().reshape(host.shape)

    # --- stepping -----------------------------------------------------------------------------

    def _launch(self, stages_first: bool) -> None:
        """``substeps`` split steps (with ``step1`` first where the stages are stale)."""
        wp, mjw, m, d = self._wp, self._mjw, self._m, self._d
        with wp.ScopedDevice(self.device):
            if stages_first:
                mjw.step1(m, d)
            if self.device != "cuda" or not self._warm:
                # on the CPU every time; on CUDA once eagerly, which loads every kernel module the
                # graph below needs (a module cannot load while a graph is being captured)
                for _ in range(self.substeps):
                    mjw.step2(m, d)
                    mjw.step1(m, d)
                self._warm = True
                return
            if self._graph is None:
                with wp.ScopedCapture() as capture:
                    for _ in range(self.substeps):
                        mjw.step2(m, d)
                        mjw.step1(m, d)
                self._graph = capture.graph
            wp.capture_launch(self._graph)

    def _failed(self, ids: np.ndarray | None = None) -> StepErrors:
        """Simulations (of ``ids``, all by default) whose state blew up or whose buffers overflowed."""
        if self.device_arrays:
            return self._failed_on_device(ids)
        ids = np.arange(self.num_envs) if ids is None else np.asarray(ids)
        state = np.concatenate([self.qpos[ids], self.qvel[ids]], axis=1)
        bad = ~(np.abs(state) <= MAX_VALUE).all(axis=1)  # NaN compares False
        overflow = self._overflow.numpy()[ids] & 0b11111  # NEFC, NJMAX_NNZ, BROADPHASE, NARROWPHASE, CCD
        return self._errors(ids, bad, overflow != 0)

    def _failed_on_device(self, ids=None) -> StepErrors:
        """``_failed`` on the device's views; only a failure's worlds come to the host."""
        import torch
        v = self._views
        ids = torch.arange(self.num_envs, device=v["qpos"].device) if ids is None else self._index(ids)
        bad = ~(torch.cat([v["qpos"][ids], v["qvel"][ids]], 1).abs() <= MAX_VALUE).all(1)
        overflow = (v["overflow"][ids] & 0b11111) != 0
        if not bool((bad | overflow).any()):
            return StepErrors.none()
        return self._errors(ids.cpu().numpy(), bad.cpu().numpy(), overflow.cpu().numpy())

    @staticmethod
    def _errors(ids: np.ndarray, bad: np.ndarray, overflow: np.ndarray) -> StepErrors:
        failed = np.flatnonzero(bad | overflow)
        messages = [f"unstable: NaN, Inf or values beyond {MAX_VALUE:g} (MuJoCo Warp)" if bad[i]
                    else f"contact or constraint buffers overflowed (MuJoCo Warp: nconmax {NCONMAX}, njmax {NJMAX} "
                         "per world)" for i in failed]
        return StepErrors(ids[failed].astype(np.int64), messages)

    # --- the device's own arrays ----------------------------------------------------------------

    def use_device_arrays(self) -> None:
        """Switch the seam to torch on the device (see the module's docstring): from now on
        ``live`` gives float64 tensors there, ``step``/``set_state`` take tensors (or arrays)."""
        if self.device_arrays:
            return
        self._push()  # the state the host arrays hold is the device's from here on
        self._views = {n: self._wp.to_torch(getattr(self._d, n)) for n in VIEWS}
        self._views["overflow"] = self._wp.to_torch(self._overflow)
        self.device_arrays = True

    def _view(self, name: str):
        """The zero-copy torch view of ``mjData`` field ``name`` (or of the per-world
        ``eq_data``, without Warp's padding), made on first use."""
        if name not in self._views:
            if name == "eq_data":
                self._views[name] = self._wp.to_torch(self._m.eq_data)[..., :self.model.eq_data.shape[1]]
            else:
                field = getattr(self._d, name, None)
                if field is None or not hasattr(field, "numpy"):
                    raise KeyError(f"MuJoCo Warp's Data has no per-world field {name!r}")
                self._views[name] = self._wp.to_torch(field)
        return self._views[name]

    def live(self, name: str):
        if self.device_arrays:
            view = self._view(name)
            return (view.reshape(view.shape[:2] + (9,)) if view.ndim == 4 else view).double()  # matrices flat
        return super().live(name)

    def writable(self, name: str):
        """In the device-array mode the device's own array, a zero-copy torch view in Warp's
        dtype (float32, ``eq_active`` bool): what the env logic writes there is what the next
        call reads. Otherwise the host array (``BatchPhysics.writable``)."""
        if self.device_arrays:
            return self._view(name)
        return super().writable(name)

    def _index(self, ids):
        import torch
        return torch.as_tensor(ids, dtype=torch.int64, device=self._views["qpos"].device)

    def _on_device(self, x):
        import torch
        return torch.as_tensor(x, device=self._views["qpos"].device).float()

    def snapshot(self) -> dict[str, np.ndarray]:
        if self.device_arrays:
            self._pull()
        return super().snapshot()

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        if not self.device_arrays:
            return super().restore(arrays)
        self._pull()  # host arrays = the device's, then the host path's restore, then back to the device
        self.device_arrays = False
        try:
            super().restore(arrays)
        finally:
            self.device_arrays = True
        self._push()

    def step(self, ctrl: np.ndarray) -> StepErrors:
        """Apply PD targets ``ctrl`` (N, nu) rad and advance one control step. Simulations that
        failed are returned for the caller to reset (their state is whatever Warp left)."""
        if self.device_arrays:
            self._views["ctrl"].copy_(self._on_device(ctrl))
            self._launch(self._stale)
            self._stale = False
            return self._failed()
        self.ctrl[:] = ctrl
        self._push()
        self._launch(self._stale)
        self._stale = False
        self._pull()
        return self._failed()

    def advance(self, calls: int) -> None:
        """``calls`` control steps of every world at its controls, with the host copies of one
        (at the end) instead of one per call and no failure checks: raw MuJoCo Warp physics, the
        peer that benchmarks measure a task's stepping against. Waits for the device."""
        self._push()
        for _ in range(calls):
            self._launch(self._stale)
            self._stale = False
        self._wp.synchronize_device(self.device)
        self._pull()

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, forward: bool = True) -> StepErrors:
        """Put simulations ``ids`` (k,) in state (qpos (k, nq), qvel (k, nv)) and, with
        ``forward``, compute their kinematics (all worlds' stages at their state: the others'
        are unchanged by it); without, they stay stale until the next ``step``."""
        if len(ids) == 0:
            return StepErrors.none()
        if self.device_arrays:
            v, i = self._views, self._index(ids)
            v["qpos"][i], v["qvel"][i] = self._on_device(qpos), self._on_device(qvel)
            v["qacc_warmstart"][i], v["time"][i], v["overflow"][i] = 0.0, 1.0, 0
            self._stale = True
            return self.forward(ids) if forward else StepErrors.none()
        ids = np.asarray(ids, dtype=np.int64)
        self.qpos[ids] = qpos
        self.qvel[ids] = qvel
        self.qacc_warmstart[ids] = 0.0
        self.time[ids] = 1.0
        overflow = self._overflow.numpy()
        if overflow[ids].any():
            overflow[ids] = 0
            self._overflow.assign(overflow)
        self._stale = True
        if not forward:
            return StepErrors.none()
        return self.forward(ids)

    def forward(self, ids: np.ndarray | None = None) -> StepErrors:
        """Compute the stages (kinematics, collisions, sensors) of every world at its state;
        failures among ``ids`` (all by default) are returned."""
        if not self.device_arrays:
            self._push()
        wp, mjw = self._wp, self._mjw
        with wp.ScopedDevice(self.device):
            mjw.step1(self._m, self._d)
        self._stale = False
        if not self.device_arrays:
            self._pull()
        return self._failed(ids)
