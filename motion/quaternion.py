"""Quaternion math on numpy arrays.

Every quaternion here is (w, x, y, z), scalar first, as in MuJoCo. Functions broadcast over
leading dimensions: ``q: (..., 4)``, ``v: (..., 3)``. Rotations are active: ``rotate(q, v)``
expresses in the parent frame a vector given in the child frame. scipy's ``Rotation`` is used
only at the boundary (Euler angles), through ``scalar_first=True``.

``multiply``, ``conjugate``, ``rotate`` and ``canonical`` also take torch tensors (the env math
on the warp backend's device, ``imitation.envs.arrays``) and give tensors of the first
argument's dtype on its device: they are arithmetic on components plus a new array made by
``_empty``, so this module imports no torch.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _empty(shape: tuple, like):
    """An uninitialised float array of ``shape``: numpy float64 for numpy input, a tensor of
    ``like``'s dtype and device for a torch tensor (its ``new_empty``)."""
    return like.new_empty(shape) if hasattr(like, "new_empty") else np.empty(shape)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``). (..., 4) x (..., 4) -> (..., 4)."""
    out = _empty(np.broadcast_shapes(a.shape, b.shape), a)
    out[..., 0], out[..., 1], out[..., 2], out[..., 3] = multiply_components(
        (a[..., 0], a[..., 1], a[..., 2], a[..., 3]), (b[..., 0], b[..., 1], b[..., 2], b[..., 3]))
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion. (..., 4) -> (..., 4)."""
    out = -q  # the vector part negated, w kept: exactly q * (1, -1, -1, -1)
    out[..., 0] = q[..., 0]
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4) -> (..., 3)."""
    out = _empty(np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,), q)
    # Written out per component: np.cross costs several times more on small arrays.
    out[..., 0], out[..., 1], out[..., 2] = rotate_components(
        (q[..., 0], q[..., 1], q[..., 2], q[..., 3]), (v[..., 0], v[..., 1], v[..., 2]))
    return out


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale to unit norm. (..., 4) -> (..., 4)."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def canonical(q: np.ndarray) -> np.ndarray:
    """The sign of ``q`` with w >= 0 (q and -q are the same rotation). Arithmetic only, so that
    torch tensors (the env math on a device) take it too."""
    return q * (1.0 - 2.0 * (q[..., :1] < 0.0))


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in radians, in [0, pi], of unit quaternions (..., 4) -> (...)."""
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def from_axis_angle(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Quaternions for rotations of ``theta`` (...) radians about unit ``axis`` (..., 3)."""
    half = 0.5 * np.asarray(theta)[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def from_euler(angles: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """Intrinsic Euler angles to quaternions.

    angles: (..., len(order)), composed in the order listed: ``order="ZYX"`` gives
    R = Rz(a0) Ry(a1) Rx(a2), as BVH's CHANNELS lines mean. Any subset of axes, repeats allowed.
    """
    angles = np.asarray(angles, dtype=np.float64)
    half = np.ascontiguousarray(np.moveaxis(angles, -1, 0)) * (0.5 * np.pi / 180.0 if degrees else 0.5)
    return np.stack(from_euler_components(np.cos(half), np.sin(half), order), axis=-1)


def from_euler_components(c: np.ndarray, s: np.ndarray, order: str) -> tuple[np.ndarray, ...]:
    """``from_euler`` given the cosines ``c`` and sines ``s`` of the half angles, each
    (len(order), ...); returns the quaternions' (w, x, y, z) component arrays, (...) each.

    The BVH reader computes each channel's trigonometry once, for all joints together, and
    composes here one rotation order at a time.
    """
    shape = c.shape[1:]
    q = [np.ones(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape)]
    for n, axis_name in enumerate(order.upper()):
        # q * (c + s e_k): only the terms an elemental rotation has; (k, i, j) cyclic.
        k = "XYZ".index(axis_name)
        i, j = (k + 1) % 3, (k + 2) % 3
        w, vk, vi, vj = q[0], q[1 + k], q[1 + i], q[1 + j]
        cn, sn = c[n], s[n]
        q[0] = cn * w - sn * vk
        q[1 + k] = cn * vk + sn * w
        q[1 + i] = cn * vi + sn * vj
        q[1 + j] = cn * vj - sn * vi
    return tuple(q)


def multiply_components(a, b):
    """``multiply`` on quaternions given as 4 separate component arrays (w, x, y, z).

    Contiguous component arrays make numpy's loops several times faster than strided views of
    (..., 4) arrays: forward kinematics and Euler conversion use this form.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def rotate_components(q, v):
    """``rotate`` with quaternion components (w, x, y, z) and vector components (x, y, z)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def to_euler(q: np.ndarray, order: str, degrees: bool = True) -> np.ndarray:
    """Unit quaternions (..., 4) to intrinsic Euler angles (..., 3) in a three-axis ``order``."""
    shape = q.shape[:-1]
    r = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    with warnings.catch_warnings():
        # At gimbal lock scipy picks one of the equivalent triples; the rotation is still exact.
        warnings.filterwarnings("ignore", message="Gimbal lock")
        return r.as_euler(order.upper(), degrees=degrees).reshape(shape + (3,))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    q0, q1: (..., 4) unit quaternions; t: (...) in [0, 1]. Exact (bitwise ``q0``, ``q1``) where t
    is 0 or 1.
    """
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    end = q1
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-8
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    out = normalize(out)
    out = np.where(t == 0.0, q0, out)
    return np.where(t == 1.0, end, out)


def reflect(q: np.ndarray, axis: int) -> np.ndarray:
    """Conjugate a rotation by the reflection that negates world ``axis`` (0, 1 or 2).

    For M = diag with -1 at ``axis``, returns the quaternion of M R M: the vector part is
    negated except its ``axis`` component (a rotation's axis is a pseudovector).
    """
    sign = -np.ones(4)
    sign[0] = 1.0
    sign[1 + axis] = 1.0
    return q * sign
