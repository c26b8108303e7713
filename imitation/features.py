"""State and goal features: bodies in a heading frame (yaw removed), plain functions on arrays.

A state is, for B bodies, ``[root height, then per body: position (3), rotation (4, w x y z),
linear velocity (3), angular velocity (3)]``, 1 + 13 B numbers, metres, m/s, rad/s, expressed
in a frame turned by a heading (yaw about +z) and placed at a root's horizontal position:
horizontal positions are relative to that root, heights relative to the bodies' own root
(whose height above the ground is the first number).
"""
from __future__ import annotations

import numpy as np

from motion import quaternion as quat

Z = np.array([0.0, 0.0, 1.0])


def heading(q: np.ndarray) -> np.ndarray:
    """Yaw (...) radians of rotations q (..., 4): the direction the local +x axis faces."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) rotations about +z by ``yaw``."""
    return quat.from_axis_angle(Z, yaw)


def body_features(frame_pos: np.ndarray, frame_yaw: np.ndarray, root_height: np.ndarray, xpos: np.ndarray,
                  xquat: np.ndarray, linvel: np.ndarray, angvel: np.ndarray) -> np.ndarray:
    """(N, 1 + 13 B) features of bodies (N, B, ...) seen from frames at ``frame_pos`` (N, 3)
    (only x, y are used) with yaw ``frame_yaw`` (N,); ``root_height`` (N,) is the first number."""
    inv = yaw_quat(-frame_yaw)[:, None]
    origin = np.concatenate([frame_pos[:, :2], np.zeros((len(frame_pos), 1))], axis=1)[:, None]
    pos = quat.rotate(inv, xpos - origin)
    pos[..., 2] = xpos[..., 2] - xpos[:, :1, 2]  # heights relative to the root body
    rot = quat.canonical(quat.multiply(np.broadcast_to(inv, xquat.shape), xquat))
    lin = quat.rotate(inv, linvel)
    ang = quat.rotate(inv, angvel)
    per_body = np.concatenate([pos, rot, lin, ang], axis=-1)
    return np.concatenate([root_height[:, None], per_body.reshape(len(per_body), -1)], axis=1)


def state_features(xpos: np.ndarray, xquat: np.ndarray, linvel: np.ndarray, angvel: np.ndarray) -> np.ndarray:
    """(N, 1 + 13 B) features of bodies (N, B, ...) in their own root's heading frame; body 0
    of the arrays is the root."""
    return body_features(xpos[:, 0], heading(xquat[:, 0]), xpos[:, 0, 2], xpos, xquat, linvel, angvel)
