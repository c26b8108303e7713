"""A procedural walk with planted feet: the planner behind primo's authored walking corpora.

The pelvis follows a path of constant speed and turning rate; feet alternate stance (fixed on
the ground where they were placed, so they neither slide nor sink) and swing (an arc from one
footstep to the next); the pelvis height follows the inverted-pendulum bob of walking and stays
within the legs' reach. Characters turn the plan into joint positions with their own leg IK.
All arrays are world frame, z-up, metres; yaw in radians about +z, 0 facing +x.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Gait:
    speed: float = 0.8          # m/s along the path
    turn_rate: float = 0.0      # rad/s, + turns left
    cycle: float = 1.0          # s per two steps
    stance: float = 0.6         # fraction of a cycle a foot is on the ground
    step_height: float = 0.08   # m, swing apex above the stance height
    pelvis_height: float = 0.82  # m, mean
    bob: float = 0.01           # m, up at mid-stance, down at double support
    hip_width: float = 0.085    # m, half the distance between the hips
    foot_height: float = 0.05   # m, ankle joint above the sole


@dataclass
class Plan:
    """times (F,), pelvis (F, 3), yaw (F,), per foot ("left", "right"): ankle (F, 3),
    foot_yaw (F,), in_stance (F,) bool."""

    times: np.ndarray
    pelvis: np.ndarray
    yaw: np.ndarray
    ankle: dict[str, np.ndarray]
    foot_yaw: dict[str, np.ndarray]
    in_stance: dict[str, np.ndarray]


def _path(g: Gait, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis ground position (..., 2) and heading (...) at times t, exact for a circular arc."""
    yaw = g.turn_rate * t
    if abs(g.turn_rate) < 1e-12:
        return np.stack([g.speed * t, np.zeros_like(t)], axis=-1), yaw
    r = g.speed / g.turn_rate
    return np.stack([r * np.sin(yaw), r * (1 - np.cos(yaw))], axis=-1), yaw


def plan(g: Gait, seconds: float, fps: float) -> Plan:
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    xy, yaw = _path(g, t)
    phase = 2 * np.pi * t / g.cycle
    z = g.pelvis_height + g.bob * np.cos(2 * phase)
    pelvis = np.column_stack([xy, z])
    ankle, foot_yaw, in_stance = {}, {}, {}
    half = g.stance / 2
    for side, sign, offset in (("left", 1.0, 0.0), ("right", -1.0, 0.5)):
        # Footstep k is placed at mid-stance time (k + offset) * cycle beside the path.
        k = np.floor(t / g.cycle - offset + 0.5)
        s = t / g.cycle - offset - k                  # in [-0.5, 0.5): 0 at mid-stance
        steps = np.arange(k.min() - 1, k.max() + 2)
        st = (steps + offset) * g.cycle
        sxy, syaw = _path(g, st)
        place = sxy + sign * g.hip_width * np.stack([-np.sin(syaw), np.cos(syaw)], axis=-1)
        idx = (k - steps[0]).astype(int)
        stance = np.abs(s) <= half
        # Swing after stance of step k (s > half) goes to step k + 1; before it (s < -half) comes from k - 1.
        nxt = np.where(s > half, idx + 1, idx)
        prv = np.where(s > half, idx, idx - 1)
        u = np.where(s > half, (s - half) / (1 - g.stance), (s + 1 - half) / (1 - g.stance))
        u = np.clip(u, 0, 1)
        smooth = 0.5 - 0.5 * np.cos(np.pi * u)        # zero velocity at lift-off and touch-down
        pos = np.where(stance[:, None], place[idx], place[prv] + smooth[:, None] * (place[nxt] - place[prv]))
        height = np.where(stance, 0.0, g.step_height * np.sin(np.pi * u))
        ankle[side] = np.column_stack([pos, g.foot_height + height])
        foot_yaw[side] = np.where(stance, syaw[idx], syaw[prv] + smooth * (syaw[nxt] - syaw[prv]))
        in_stance[side] = stance
    return Plan(t, pelvis, yaw, ankle, foot_yaw, in_stance)


def two_link_knee(hip: np.ndarray, ankle: np.ndarray, forward: np.ndarray, upper: float, lower: float) -> np.ndarray:
    """Knee positions (F, 3) joining hip and ankle with bones ``upper`` and ``lower``, bending
    towards ``forward`` (F, 3). Raises if an ankle is out of reach."""
    d = ankle - hip
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(dist > upper + lower - 1e-6):
        raise ValueError(f"ankle out of reach by {float((dist - upper - lower).max()):.3f} m: lower the pelvis")
    u = d / dist
    a = (upper ** 2 - lower ** 2 + dist ** 2) / (2 * dist)
    b = np.sqrt(np.maximum(upper ** 2 - a ** 2, 0))
    n = forward - np.sum(forward * u, axis=-1, keepdims=True) * u
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return hip + a * u + b * n
