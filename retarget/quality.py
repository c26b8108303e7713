"""How good a retarget is: measured on the character's own MuJoCo kinematics."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from motion import quaternion as quat
from motion.characters import Character, geom_z_extent

CONTACT_HEIGHT = 0.02  # metres: a foot this close to the ground counts as in contact


@dataclass
class Quality:
    """end_effector_error_*: metres between the character's feet, hands and head and the scaled
    source's. foot_penetration: deepest a foot goes below the ground (m). foot_skating: mean
    horizontal speed of the point a foot stands on while in contact (m/s, ``sole_slip``).
    limit_clipped: hinges whose range clipped the source, with the largest excess (rad).
    heading_change vs source_heading_change: root yaw change over the clip (rad). joint_map: the
    map used; notes: what it could not map as named (a toe from an End Site, or dropped)."""

    frames: int
    end_effector_error_mean: float
    end_effector_error_max: float
    foot_penetration: float
    foot_skating: float
    limit_clipped: dict[str, float]
    heading_change: float
    source_heading_change: float
    joint_map: str = ""
    notes: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        return asdict(self)

    def problems(self, thresholds: "Thresholds | None" = None) -> list[str]:
        """What this retarget fails of ``thresholds`` (default ``Thresholds()``), one line each;
        empty when it maps the source cleanly."""
        t = thresholds or Thresholds()
        out = []
        if self.end_effector_error_mean > t.end_effector_error_mean:
            out.append(f"mean end-effector error {self.end_effector_error_mean * 100:.1f} cm > "
                       f"{t.end_effector_error_mean * 100:.0f} cm")
        if self.foot_penetration > t.foot_penetration:
            out.append(f"foot penetration {self.foot_penetration * 1000:.0f} mm > {t.foot_penetration * 1000:.0f} mm")
        if self.foot_skating > t.foot_skating:
            out.append(f"foot skating {self.foot_skating:.2f} m/s > {t.foot_skating:.2f} m/s")
        heading_error = abs(self.heading_change - self.source_heading_change)
        if heading_error > t.heading_error:
            out.append(f"heading change {np.degrees(self.heading_change):.1f} deg, source "
                       f"{np.degrees(self.source_heading_change):.1f} deg "
                       f"(off by > {np.degrees(t.heading_error):.0f} deg)")
        worst = max(self.limit_clipped.items(), key=lambda kv: kv[1], default=("", 0.0))
        if worst[1] > t.limit_excess:
            out.append(f"joint limit clipped {worst[0]} by {worst[1]:.2f} rad > {t.limit_excess:.2f} rad")
        return out

    def lines(self) -> list[str]:
        clipped = ", ".join(f"{k} {v:.2f}" for k, v in sorted(self.limit_clipped.items(), key=lambda kv: -kv[1])[:5])
        return [
            f"end effectors (feet, hands, head): mean error {self.end_effector_error_mean * 100:.1f} cm, "
            f"max {self.end_effector_error_max * 100:.1f} cm",
            f"feet: penetration {self.foot_penetration * 1000:.1f} mm, skating {self.foot_skating:.3f} m/s in contact",
            f"joint limits: {len(self.limit_clipped)} hinges clipped" + (f" (rad: {clipped})" if clipped else ""),
            f"heading change {np.degrees(self.heading_change):.1f} deg (source {np.degrees(self.source_heading_change):.1f} deg)",
        ] + ([f"joint map: {self.joint_map}"] if self.joint_map else []) + list(self.notes)


@dataclass(frozen=True)
class Thresholds:
    """Bounds a clean retarget meets (``Quality.problems``). The humanoid's proportions differ
    from every source's (its trunk is a third longer than CMU's), so end effectors cannot meet
    the scaled source exactly: these are bounds that every walk of the shared locomotion corpus
    (CMU, iClone, Bandai Namco) meets with margin, while the broken maps and axes measured on
    them (legs or arms swapped left for right, knee and ankle confused, a wrong up axis) each
    break at least one (README, Retargeting, has the figures).

    end_effector_error_mean: m. foot_penetration: m. foot_skating: m/s in contact (Bandai's
    walks reach 0.63: their feet swing so low that take-off and landing frames count as
    contact). heading_error: rad between the retarget's heading change and the source's.
    limit_excess: rad by which a joint range may clip the source (dances reach 0.5).
    """

    end_effector_error_mean: float = 0.2
    foot_penetration: float = 0.03
    foot_skating: float = 0.8
    heading_error: float = float(np.radians(3.0))
    limit_excess: float = 1.0


def heading(forward: np.ndarray) -> np.ndarray:
    """Unwrapped yaw (F,) radians of horizontal forward directions (F, 3)."""
    return np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))


def foot_bottoms(character: Character, fk: dict[str, np.ndarray]) -> np.ndarray:
    """(F, feet) lowest z of each foot body's geoms."""
    lo, _ = geom_z_extent(character.model, geom_xpos=fk["geom_xpos"], geom_xmat=fk["geom_xmat"])
    body = character.model.geom_bodyid
    return np.stack([lo[:, body == character.body_id(f)].min(axis=1) for f in character.feet], axis=1)


def sole_slip(character: Character, foot: str, fk: dict[str, np.ndarray],
              flat: float = np.sin(np.radians(5.0))) -> np.ndarray:
    """(F - 1,) horizontal distance (m) that the lowest point of ``foot``'s first geom at frame t
    moves by frame t + 1: the slip of the point the foot stands on, so a foot rolling over its
    heel or toe does not count as sliding (the ankle above it moves while the edge stays put).
    The point is fixed on the geom: a box's sole centre when it is flat, moving smoothly to the
    lowest edge or corner as the box tilts past ``flat`` (sine of the tilt); other geom types
    use their centre."""
    g = character.model.body_geomadr[character.body_id(foot)]
    R = fk["geom_xmat"][:, g].reshape(-1, 3, 3)
    local = np.zeros((len(R), 3))
    if character.model.geom_type[g] == int(mujoco.mjtGeom.mjGEOM_BOX):
        local = -character.model.geom_size[g] * np.clip(R[:, 2, :] / flat, -1.0, 1.0)  # R[:, 2, i]: axis i's world z
    point_now = fk["geom_xpos"][:-1, g] + np.einsum("fij,fj->fi", R[:-1], local[:-1])
    point_next = fk["geom_xpos"][1:, g] + np.einsum("fij,fj->fi", R[1:], local[:-1])
    return np.linalg.norm((point_next - point_now)[:, :2], axis=-1)


def measure(character: Character, fk: dict[str, np.ndarray], fps: float, targets: dict[str, np.ndarray],
            source_forward: np.ndarray, limit_excess: dict[str, float], joint_map: str = "",
            notes: tuple[str, ...] = ()) -> Quality:
    """targets: character body name -> (F, 3) source positions it should reach (world, m);
    a body named with a "#geom" suffix means that body's first geom centre (the head).
    joint_map, notes: the map used and what it could not map as named (toes), for the report."""
    errors = []
    for name, target in targets.items():
        body, _, geom = name.partition("#")
        b = character.body_id(body)
        got = fk["geom_xpos"][:, character.model.body_geomadr[b]] if geom else fk["xpos"][:, b]
        errors.append(np.linalg.norm(got - target, axis=-1))
    err = np.stack(errors, axis=1)
    bottoms = foot_bottoms(character, fk)
    penetration = float(max(0.0, -bottoms.min(initial=0.0)))
    speed = np.stack([sole_slip(character, f, fk) for f in character.feet], axis=1) * fps
    contact = (bottoms[1:] < CONTACT_HEIGHT) & (bottoms[:-1] < CONTACT_HEIGHT)
    skating = float(speed[contact].mean()) if contact.any() else 0.0
    root_fwd = _root_forward(fk["xquat"][:, 1])
    h, hs = heading(root_fwd), heading(source_forward)
    return Quality(frames=len(err), end_effector_error_mean=float(err.mean()), end_effector_error_max=float(err.max()),
                   foot_penetration=penetration, foot_skating=skating,
                   limit_clipped={k: v for k, v in limit_excess.items() if v > 1e-9},
                   heading_change=float(h[-1] - h[0]), source_heading_change=float(hs[-1] - hs[0]),
                   joint_map=joint_map, notes=tuple(notes))


def _root_forward(q: np.ndarray) -> np.ndarray:
    return quat.rotate(q, np.array([1.0, 0.0, 0.0]))
