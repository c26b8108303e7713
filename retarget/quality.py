"""How good a retarget is: measured on the character's own MuJoCo kinematics."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from motion import quaternion as quat
from motion.characters import Character, geom_z_extent

CONTACT_HEIGHT = 0.02  # metres: a foot this close to the ground counts as in contact


@dataclass
class Quality:
    """end_effector_error_*: metres between the character's feet, hands and head and the scaled
    source's. foot_penetration: deepest a foot goes below the ground (m). foot_skating: mean
    horizontal speed of a foot's lowest point while in contact (m/s). limit_clipped: hinges whose
    range clipped the source, with the largest excess (rad). heading_change vs
    source_heading_change: root yaw change over the clip (rad)."""

    frames: int
    end_effector_error_mean: float
    end_effector_error_max: float
    foot_penetration: float
    foot_skating: float
    limit_clipped: dict[str, float]
    heading_change: float
    source_heading_change: float

    def as_dict(self) -> dict:
        return asdict(self)

    def lines(self) -> list[str]:
        clipped = ", ".join(f"{k} {v:.2f}" for k, v in sorted(self.limit_clipped.items(), key=lambda kv: -kv[1])[:5])
        return [
            f"end effectors (feet, hands, head): mean error {self.end_effector_error_mean * 100:.1f} cm, "
            f"max {self.end_effector_error_max * 100:.1f} cm",
            f"feet: penetration {self.foot_penetration * 1000:.1f} mm, skating {self.foot_skating:.3f} m/s in contact",
            f"joint limits: {len(self.limit_clipped)} hinges clipped" + (f" (rad: {clipped})" if clipped else ""),
            f"heading change {np.degrees(self.heading_change):.1f} deg (source {np.degrees(self.source_heading_change):.1f} deg)",
        ]


def heading(forward: np.ndarray) -> np.ndarray:
    """Unwrapped yaw (F,) radians of horizontal forward directions (F, 3)."""
    return np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))


def foot_bottoms(character: Character, fk: dict[str, np.ndarray]) -> np.ndarray:
    """(F, feet) lowest z of each foot body's geoms."""
    lo, _ = geom_z_extent(character.model, geom_xpos=fk["geom_xpos"], geom_xmat=fk["geom_xmat"])
    body = character.model.geom_bodyid
    return np.stack([lo[:, body == character.body_id(f)].min(axis=1) for f in character.feet], axis=1)


def measure(character: Character, fk: dict[str, np.ndarray], fps: float, targets: dict[str, np.ndarray],
            source_forward: np.ndarray, limit_excess: dict[str, float]) -> Quality:
    """targets: character body name -> (F, 3) source positions it should reach (world, m);
    a body named with a "#geom" suffix means that body's first geom centre (the head)."""
    errors = []
    for name, target in targets.items():
        body, _, geom = name.partition("#")
        b = character.body_id(body)
        got = fk["geom_xpos"][:, character.model.body_geomadr[b]] if geom else fk["xpos"][:, b]
        errors.append(np.linalg.norm(got - target, axis=-1))
    err = np.stack(errors, axis=1)
    bottoms = foot_bottoms(character, fk)
    penetration = float(max(0.0, -bottoms.min(initial=0.0)))
    lowest_xy = np.stack([fk["xpos"][:, character.body_id(f), :2] for f in character.feet], axis=1)
    speed = np.linalg.norm(np.diff(lowest_xy, axis=0), axis=-1) * fps
    contact = (bottoms[1:] < CONTACT_HEIGHT) & (bottoms[:-1] < CONTACT_HEIGHT)
    skating = float(speed[contact].mean()) if contact.any() else 0.0
    root_fwd = _root_forward(fk["xquat"][:, 1])
    h, hs = heading(root_fwd), heading(source_forward)
    return Quality(frames=len(err), end_effector_error_mean=float(err.mean()), end_effector_error_max=float(err.max()),
                   foot_penetration=penetration, foot_skating=skating,
                   limit_clipped={k: v for k, v in limit_excess.items() if v > 1e-9},
                   heading_change=float(h[-1] - h[0]), source_heading_change=float(hs[-1] - hs[0]))


def _root_forward(q: np.ndarray) -> np.ndarray:
    return quat.rotate(q, np.array([1.0, 0.0, 0.0]))
