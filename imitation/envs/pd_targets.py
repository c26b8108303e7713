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


class PDTargets:
    """The mapping for ``model``'s position actuators (nu,): ``targets(actions)`` and its
    inverse ``actions(targets)``, both (N, nu), radians."""

    def __init__(self, model: mujoco.MjModel, action_scale: float = 1.0):
        hinge_of = model.actuator_trnid[:, 0]
        self.default = model.qpos0[model.jnt_qposadr[hinge_of]].copy()
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        self.reach = np.maximum(hi - self.default, self.default - lo)
        self.action_scale = float(action_scale)

    def targets(self, actions: np.ndarray) -> np.ndarray:
        """PD targets (N, nu) rad for actions (N, nu)."""
        return self.default + actions * (self.action_scale * self.reach)

    def actions(self, targets: np.ndarray) -> np.ndarray:
        """The actions (N, nu) whose PD targets are ``targets`` (N, nu) rad."""
        return (targets - self.default) / (self.action_scale * self.reach)
