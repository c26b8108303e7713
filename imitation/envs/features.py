"""State and goal features: bodies in a heading frame (yaw removed), plain functions on arrays.

A state is, for B bodies, ``[root height, then per body: position (3), rotation (4, w x y z),
linear velocity (3), angular velocity (3)]``, 1 + 13 B numbers, metres, m/s, rad/s, expressed
in a frame turned by a heading (yaw about +z) and placed at a root's horizontal position:
horizontal positions are relative to that root, heights relative to the bodies' own root
(whose height above the ground is the first number).

Written once against the array namespace (``arrays``): numpy arrays for the native backend,
torch tensors on the warp backend's device give torch tensors there.
"""
from __future__ import annotations

import numpy as np

from motion import quaternion as quat

from .arrays import copy, empty, namespace, zeros

Z = np.array([0.0, 0.0, 1.0])


def heading(q: np.ndarray) -> np.ndarray:
    """Yaw (...) radians of rotations q (..., 4): the direction the local +x axis faces."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return namespace(q).arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) rotations about +z by ``yaw``."""
    return quat.from_axis_angle(Z, yaw)


# Every rotation the features apply is a yaw: written out, these cost a fraction of the
# general quaternion product and rotation on the task's small arrays.

def yaw_rotate(yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v turned about +z by ``yaw`` (n,): v (n, 3), or (..., n, M, 3) with any
    leading dimensions (one batched matrix product)."""
    xp = namespace(yaw)
    c, s = xp.cos(yaw), xp.sin(yaw)
    rt = zeros((len(yaw), 3, 3), like=v)  # the transposed rotation: row vectors times it
    rt[:, 0, 0], rt[:, 0, 1], rt[:, 1, 0], rt[:, 1, 1], rt[:, 2, 2] = c, s, -s, c, 1.0
    if v.ndim == 2:
        return (v[:, None, :] @ rt)[:, 0]
    return v @ rt


def yaw_multiply(yaw: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotations q (..., n, B, 4) followed, in the world, by a turn about +z by ``yaw`` (n,):
    the product yaw_quat(yaw) * q."""
    xp = namespace(yaw)
    c, s = xp.cos(0.5 * yaw)[:, None], xp.sin(0.5 * yaw)[:, None]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = empty(q.shape, like=q)
    out[..., 0] = c * w - s * z
    out[..., 1] = c * x - s * y
    out[..., 2] = c * y + s * x
    out[..., 3] = c * z + s * w
    return out


def body_features(frame_pos: np.ndarray, frame_yaw: np.ndarray, vectors: np.ndarray, xquat: np.ndarray) -> np.ndarray:
    """(..., n, 1 + 13 B) features of bodies seen from n frames at ``frame_pos`` (n, 2+) (x, y
    used) with yaw ``frame_yaw`` (n,). ``vectors`` (..., n, 3 B, 3): the bodies' world
    positions, linear and angular velocities side by side (body 0 the root), modified in place;
    ``xquat`` (..., n, B, 4) world rotations. Leading dimensions are sets of bodies seen from
    the same frames (a state and its goals). The first number is the root's height."""
    B = xquat.shape[-2]
    out = empty(xquat.shape[:-2] + (1 + 13 * B,), like=xquat)
    out[..., 0] = vectors[..., 0, 2]
    vectors[..., :B, :2] -= frame_pos[:, None, :2]
    vectors[..., :B, 2] -= copy(vectors[..., :1, 2])  # heights relative to the root body (a copy: torch
    # does not buffer an in-place operand that overlaps its target, as numpy does)
    turned = yaw_rotate(-frame_yaw, vectors)  # one rotation for positions and velocities
    per_body = out[..., 1:].reshape(xquat.shape[:-1] + (13,))
    per_body[..., 0:3] = turned[..., :B, :]
    per_body[..., 3:7] = quat.canonical(yaw_multiply(-frame_yaw, xquat))
    per_body[..., 7:10] = turned[..., B:2 * B, :]
    per_body[..., 10:13] = turned[..., 2 * B:, :]
    return out


def placed_features(frame_pos: np.ndarray, frame_yaw: np.ndarray, vectors: np.ndarray, xquat: np.ndarray,
                    yaw: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``body_features`` of bodies given in their own (clip) frame and placed in the world by a
    turn ``yaw`` (n,) about +z and a horizontal shift ``offset`` (n, 2), seen from the n frames
    at ``frame_pos`` (n, 2+) with yaw ``frame_yaw`` (n,). ``vectors`` (..., n, 3 B, 3) positions,
    linear and angular velocities side by side, ``xquat`` (..., n, B, 4), as for
    ``body_features`` (not modified). The placement and the frame compose into one turn by
    yaw - frame_yaw and one shift, so each array is rotated once."""
    B = xquat.shape[-2]
    turn = yaw - frame_yaw
    turned = yaw_rotate(turn, vectors)
    # R(-frame_yaw) (R(yaw) p + offset - frame_pos) = R(turn) p + R(-frame_yaw) (offset - frame_pos)
    xp = namespace(frame_yaw)
    c, s = xp.cos(frame_yaw), xp.sin(frame_yaw)
    dx, dy = offset[:, 0] - frame_pos[:, 0], offset[:, 1] - frame_pos[:, 1]
    out = empty(xquat.shape[:-2] + (1 + 13 * B,), like=xquat)
    out[..., 0] = vectors[..., 0, 2]  # heights are unchanged by turns about +z and horizontal shifts
    per_body = out[..., 1:].reshape(xquat.shape[:-1] + (13,))
    per_body[..., 0] = turned[..., :B, 0] + (c * dx + s * dy)[:, None]
    per_body[..., 1] = turned[..., :B, 1] + (c * dy - s * dx)[:, None]
    per_body[..., 2] = vectors[..., :B, 2] - vectors[..., :1, 2]
    per_body[..., 3:7] = quat.canonical(yaw_multiply(turn, xquat))
    per_body[..., 7:10] = turned[..., B:2 * B, :]
    per_body[..., 10:13] = turned[..., 2 * B:, :]
    return out


def state_features(xpos: np.ndarray, xquat: np.ndarray, linvel: np.ndarray, angvel: np.ndarray) -> np.ndarray:
    """(N, 1 + 13 B) features of bodies (N, B, ...) in their own root's heading frame; body 0
    of the arrays is the root."""
    vectors = namespace(xpos).concatenate([xpos, linvel, angvel], axis=1)
    return body_features(xpos[:, 0], heading(xquat[:, 0]), vectors, xquat)


def heading_frame(origin: np.ndarray, yaw: np.ndarray, positions: np.ndarray | None = None,
                  vectors: np.ndarray | None = None, rotations: np.ndarray | None = None):
    """Objects seen from n heading frames at ``origin`` (n, 2+) (x, y used; heights stay above
    the ground) with yaw ``yaw`` (n,): ``positions`` (n, K, 3) relative to the origin and turned,
    ``vectors`` (n, M, 3) (velocities, directions) turned, ``rotations`` (n, R, 4) with the yaw
    removed, canonical (w >= 0). Each comes back in its shape, None where none was given."""
    out_p = out_v = out_q = None
    if positions is not None:
        p = copy(positions)
        p[..., :2] -= origin[:, None, :2]
        out_p = yaw_rotate(-yaw, p)
    if vectors is not None:
        out_v = yaw_rotate(-yaw, vectors)
    if rotations is not None:
        out_q = quat.canonical(yaw_multiply(-yaw, rotations))
    return out_p, out_v, out_q
