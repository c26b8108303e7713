"""What every task's batch env shares: ``BatchEnv``.

A batch env steps N simulations of one task at once, numpy arrays of shape (N, ...):
attributes ``num_envs``, ``state_size``, ``goal_size``, ``action_size``, ``sim`` (the physics,
a ``physics.PhysicsBackend``), ``rng`` (everything random comes from it), ``steps`` (N,)
control steps since each environment's reset, ``diagnostics`` (the names of info arrays that
are not reward terms: trainers and evaluations report them apart); ``reset(seed) -> (state
(N, S), goal (N, G))``; ``step(actions (N, A)) -> (state, goal, reward (N,), terminated (N,),
truncated (N,), info)`` with finished environments reset inside the step (their last
observations in ``info["final_state"]``/``info["final_goal"]``, their ids in ``info["done"]``),
each reward term (N,) in ``info`` and ``info["errors"]`` (per simulation messages: MuJoCo
failures, non-finite actions and states); ``snapshot() -> (arrays, json)`` and
``restore(arrays, json)`` for exact resume. An env whose ``torch_arrays`` is True takes and
gives torch tensors on its ``device`` instead of numpy arrays (the PPO loop then keeps them on
the device): every task's env on the warp backend, numpy arrays on the native one.

``BatchEnv`` owns the physics (built by backend name, ``physics.make_physics``), the
snapshots, ``reset``, and the checks of every step: non-finite actions (replaced by zeros),
simulations the physics failed in, non-finite states (each an episode's end, with its message),
and the autoreset. A task writes its resets (``_reset_envs``), observations (``observe``) and
step between them.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .arrays import namespace
from .physics import PhysicsBackend, make_physics

#: The lowest of 240, 480 and 600 Hz at which PD replay of the reference tracks as well as at
#: 600 Hz (bench/physics_rate.py, bundled corpus plus DeepMimic's clips, 128 envs x 30 s each):
#:   Hz   falls/episode  mean r_pose  r_pose over the first 0.5 s  cost
#:   240  0.553          0.484        0.684                         0.58x
#:   480  0.548          0.479        0.686                         0.86x
#:   600  0.554          0.478        0.690                         1.00x
#: (open-loop replay falls for want of balance feedback at every rate alike). Below it, 120 Hz
#: already tracks worse (first-0.5 s r_pose -0.021) and 90 Hz goes unstable. Every task runs at
#: these rates (the transfer tasks must: the primitives were trained at them).
DEFAULT_PHYSICS_HZ = 240.0
DEFAULT_CONTROL_HZ = 30.0

Errors = dict[int, str]


class BatchEnv:
    """The base of every task's batch env (see the module's docstring for the interface).

    A subclass calls ``_init_physics`` first in its constructor, and defines ``_reset_envs(ids)``
    (new episodes for environments ``ids``), ``observe(ids)`` ((state, goal) of simulations
    ``ids``, all by default) and ``step``, built from ``_checked_actions``, ``_step_physics``,
    ``_failures`` and ``_autoreset``. Its whole state is ``sim``, the arrays named in
    ``_snapshot_fields``, what ``_snapshot_extra`` adds, and ``rng``.
    """

    diagnostics: tuple[str, ...] = ()
    #: whether the task's env logic is written for torch too (``arrays``' namespace): on a
    #: backend with device arrays (warp) it then runs there, ``torch_arrays`` True
    torch_logic = False
    torch_arrays = False
    _snapshot_fields: tuple[str, ...] = ("steps",)

    def _init_physics(self, character: str, num_envs: int, seed: int | None, physics_hz: float, control_hz: float,
                      nthread: int, backend: str, edit: Callable | None = None,
                      device: str = "cpu") -> PhysicsBackend:
        self.sim = make_physics(backend, character, num_envs, physics_hz, control_hz, nthread, edit, device)
        self.backend, self.device = backend, device
        if self.torch_logic and hasattr(self.sim, "use_device_arrays"):
            self._use_torch_arrays()
        self.character = self.sim.character
        self.model = self.sim.model
        self.num_envs = num_envs
        self.rng = np.random.default_rng(seed)
        return self.sim

    # --- the env's arrays: numpy, or torch on the device (``torch_arrays``) --------------------

    def _use_torch_arrays(self) -> None:
        """Keep this env's arrays in torch on the physics' device (a backend that offers
        ``use_device_arrays``: the warp one); everything random is still drawn by ``rng``."""
        import torch
        self.sim.use_device_arrays()
        self.torch_arrays = True
        self._torch_device = torch.device(self.device)

    def _array(self, x, dtype=None):
        """``x`` (numpy, a list, or a tensor) as this env's kind of array."""
        if not self.torch_arrays:
            return np.asarray(x, dtype=dtype)
        import torch
        if dtype is not None:
            dtype = {np.float64: torch.float64, np.int64: torch.int64, bool: torch.bool}[dtype]
        return torch.as_tensor(x, dtype=dtype, device=self._torch_device)

    @staticmethod
    def _host(x) -> np.ndarray:
        """``x`` as a numpy array (a tensor copied to the host)."""
        return x.cpu().numpy() if namespace(x) is not np else np.asarray(x)

    @staticmethod
    def _nonzero(mask):
        """Indices (k,) where ``mask`` (N,) holds, in its own kind (a tensor's: a sync)."""
        xp = namespace(mask)
        return np.flatnonzero(mask) if xp is np else xp.nonzero(mask).squeeze(1)

    # --- snapshots and reset ------------------------------------------------------------------

    def snapshot(self) -> tuple[dict[str, np.ndarray], dict]:
        """The environments' full state as arrays (simulations and scenes, task state) and JSON
        (the RNG), so that a restored env steps exactly as this one."""
        arrays = {f"sim.{k}": v for k, v in self.sim.snapshot().items()}
        arrays.update({k: np.array(self._host(getattr(self, k))) for k in self._snapshot_fields})
        arrays.update(self._snapshot_extra())
        return arrays, {"rng": self.rng.bit_generator.state}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """Return to a ``snapshot``."""
        # Task state first: some of it (an attachment's pose) is model data the kinematics use.
        for k in self._snapshot_fields:
            getattr(self, k)[...] = self._array(arrays[k])
        self.sim.restore({k[4:]: v for k, v in arrays.items() if k.startswith("sim.")})
        self._restore_extra(arrays)
        self.rng.bit_generator.state = meta["rng"]

    def _snapshot_extra(self) -> dict[str, np.ndarray]:
        """Arrays of task state beyond ``_snapshot_fields`` (a cache), by snapshot key."""
        return {}

    def _restore_extra(self, arrays: dict[str, np.ndarray]) -> None:
        """Take back what ``_snapshot_extra`` saved."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reset every environment; returns (state (N, S), goal (N, G))."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs))
        return self.observe()

    def _reset_envs(self, ids: np.ndarray) -> None:
        raise NotImplementedError

    def observe(self, ids=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _set_start_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put simulations ``ids`` in a start state, with their kinematics; one the physics
        cannot start from is a RuntimeError naming it."""
        errors = self.sim.set_state(ids, qpos, qvel)
        if len(errors.ids):
            raise RuntimeError(f"simulation {int(errors.ids[0])} cannot start: {errors.messages[0]}")

    # --- the checks of every step -------------------------------------------------------------

    def _checked_actions(self, actions) -> tuple[np.ndarray, Errors]:
        """Actions as (N, A) float64, non-finite rows replaced by zeros, and their errors."""
        actions = self._array(actions, np.float64).reshape(self.num_envs, self.action_size)
        xp = namespace(actions)
        bad_action = ~xp.isfinite(actions).all(axis=1)
        errors: Errors = {}
        if bad_action.any():
            errors = {int(i): "non-finite action" for i in self._host(self._nonzero(bad_action))}
            actions = xp.where(bad_action[:, None], 0.0, actions)
        return actions, errors

    def _step_physics(self, targets: np.ndarray, errors: Errors) -> None:
        """One control step of every simulation towards PD ``targets`` (N, nu); simulations the
        physics failed in are added to ``errors``."""
        failed = self.sim.step(targets)
        errors.update({int(i): f"MuJoCo: {m}" for i, m in zip(failed.ids, failed.messages)})

    def _failures(self, errors: Errors) -> np.ndarray:
        """(N,) which environments failed this step: those in ``errors`` and those whose state is
        no longer finite (added to ``errors``). A failure ends the episode (terminated)."""
        qpos, qvel = self.sim.live("qpos"), self.sim.live("qvel")
        xp = namespace(qpos)
        unstable = ~(xp.isfinite(qpos).all(axis=1) & xp.isfinite(qvel).all(axis=1))
        if unstable.any():
            errors.update({int(i): "non-finite state" for i in self._host(self._nonzero(unstable))
                           if int(i) not in errors})
        failed = np.zeros(self.num_envs, dtype=bool)
        if errors:
            failed[list(errors)] = True
        return self._array(failed)

    def _autoreset(self, state: np.ndarray, goal: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                   info: dict) -> tuple[np.ndarray, np.ndarray]:
        """Reset the finished environments: their last observations (rows of ``state``,
        ``goal``) go into ``info`` with their ids, their rows become the new episodes' first."""
        done = self._nonzero(terminated | truncated)
        if len(done):
            info["final_state"], info["final_goal"], info["done"] = state[done], goal[done], done
            self._reset_envs(done)
            state[done], goal[done] = self.observe(done)
        return state, goal
