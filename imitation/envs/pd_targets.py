"""Actions to PD targets for the imitation-trained characters: one mapping for every task.

Primitives pre-trained on the imitation task are reused, frozen, on the transfer tasks, so an
action must mean the same PD targets on all of them. A target is the default pose (the model's
``qpos0`` at each actuated hinge) plus the action times ``action_scale`` times the joint's
reach, the larger distance from the default angle to an end of its control range: an action in
[-1, 1] reaches the whole range (a knee, range [-3.14, 0], bends fully at -1; beyond the range
MuJoCo clamps the target, as the actuators are ``ctrllimited``).
"""
from __future__ import annotations

import mujoco
import numpy as np

from .arrays import constant, namespace


class PDTargets:
    """The mapping for ``model``'s position actuators (nu,): ``targets(actions)`` and its
    inverse ``actions(targets)``, both (N, nu), radians."""

    def __init__(self, model: mujoco.MjModel, action_scale: float = 1.0):
        hinge_of = model.actuator_trnid[:, 0]
        self.default = model.qpos0[model.jnt_qposadr[hinge_of]].copy()
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        self.reach = np.maximum(hi - self.default, self.default - lo)
        self.action_scale = float(action_scale)
        self._on_device: dict = {}

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu) (numpy, or torch on the actions' device)."""
        default, reach = self._constants(actions)
        return default + actions * (self.action_scale * reach)

    def _constants(self, like) -> tuple:
        """(default, reach) as arrays of ``like``'s kind (tensors kept per device)."""
        if namespace(like) is np:
            return self.default, self.reach
        key = str(like.device)
        if key not in self._on_device:
            self._on_device[key] = constant(self.default, like), constant(self.reach, like)
        return self._on_device[key]

    def actions(self, targets: np.ndarray) -> np.ndarray:
        """The actions (N, nu) whose PD targets are ``targets`` (N, nu) rad."""
        return (targets - self.default) / (self.action_scale * self.reach)
