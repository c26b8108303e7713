"""CharacterMotion: a reference motion for one character, as MuJoCo coordinates.

Also the exact conversions between a character's keyframe clips (its ``KeyframeLayout``,
DeepMimic-style) and qpos: each spherical joint's rotation becomes its three hinge angles by an
intrinsic Euler decomposition in the hinges' own axis order, a revolute joint's angle is the
twist about its axis (sign kept), the root is the free joint.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from primo.files import atomic_open

from .. import quaternion as quat
from ..clip import Clip
from ..errors import MotionFormatError
from ..keyframes import save_keyframes
from .character import Character

FORMAT = "primo.character_motion/1"
_Y_UP_TO_Z_UP = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])


@dataclass(eq=False)
class CharacterMotion:
    """qpos: (F, nq) MuJoCo generalized coordinates per frame (metres, radians; the free
    joint's quaternion w, x, y, z). qvel: (F, nv), consistent with ``mj_differentiatePos``
    (forward differences; the last frame repeats the one before). fps: frames per second.
    character: the character's name. source: where the motion came from. loop: cyclic."""

    character: str
    qpos: np.ndarray
    qvel: np.ndarray
    fps: float
    source: str = ""
    loop: bool = False

    @property
    def num_frames(self) -> int:
        return len(self.qpos)

    @property
    def duration(self) -> float:
        return max(self.num_frames - 1, 0) / self.fps

    def save(self, path: str | Path, character: Character | None = None) -> None:
        """Write as ``.npz`` (arrays as named here, plus ``format``) or as keyframe
        ``.json``/``.txt`` (needs ``character`` for its layout). Atomic."""
        path = Path(path)
        if path.suffix.lower() == ".npz":
            with atomic_open(path, "wb") as f:
                np.savez_compressed(f, format=np.array(FORMAT), character=np.array(self.character),
                                    qpos=self.qpos, qvel=self.qvel, fps=np.array(self.fps),
                                    source=np.array(self.source), loop=np.array(self.loop))
        elif path.suffix.lower() in (".json", ".txt"):
            if character is None or character.layout is None:
                raise ValueError(f"{path}: keyframes need a character with a keyframe layout")
            save_keyframes(clip_from_qpos(character, self.qpos, self.fps, loop=self.loop).to_up("y"), path,
                           character.layout)
        else:
            raise ValueError(f"{path}: a character motion is saved as .npz or keyframe .json/.txt")

    @staticmethod
    def load(path: str | Path) -> "CharacterMotion":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (ValueError, OSError, EOFError) as e:
            raise MotionFormatError(path, f"not a character motion file ({e})") from None
        if str(data.get("format", "")) != FORMAT:
            raise MotionFormatError(path, f"not a character motion (format {str(data.get('format', ''))!r}, "
                                          f"expected {FORMAT!r}; a plain clip needs `primo retarget` first)",
                                    field="format")
        return CharacterMotion(str(data["character"]), data["qpos"], data["qvel"], float(data["fps"]),
                               str(data["source"]), bool(data["loop"]))

    def check_for(self, character: Character) -> None:
        """Raise ValueError unless this motion's coordinates fit ``character``."""
        m = character.model
        if self.character != character.name or self.qpos.shape[1:] != (m.nq,) or self.qvel.shape[1:] != (m.nv,):
            raise ValueError(f"motion {self.source!r} is for the {self.character} (nq {self.qpos.shape[1]}), "
                             f"not the {character.name} (nq {m.nq})")


def is_character_motion(path: str | Path) -> bool:
    """Whether ``path`` is a character motion .npz (rather than a clip or something else)."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return "format" in z.files and str(z["format"]) == FORMAT
    except (ValueError, OSError, EOFError, zipfile.BadZipFile):
        return False  # not a character motion; reading it as a clip reports what is wrong


def finite_difference_qvel(model: mujoco.MjModel, qpos: np.ndarray, fps: float) -> np.ndarray:
    """(F, nv) velocities by forward differences, as ``mj_differentiatePos`` defines them:
    hinge and slide rates, and for free and ball joints the world linear velocity and the
    angular velocity in the joint's local frame. Vectorised over frames."""
    F = len(qpos)
    qvel = np.zeros((F, model.nv))
    if F < 2:
        return qvel
    dt = 1.0 / fps
    q0, q1 = qpos[:-1], qpos[1:]
    FREE, BALL, SLIDE, HINGE = (int(t) for t in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL,
                                                   mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE))
    for j in range(model.njnt):
        # int(): numpy ints compare equal to MuJoCo's enums but are not found in tuples of them.
        a, d, t = model.jnt_qposadr[j], model.jnt_dofadr[j], int(model.jnt_type[j])
        if t == FREE:
            qvel[:-1, d:d + 3] = (q1[:, a:a + 3] - q0[:, a:a + 3]) / dt
            a, d = a + 3, d + 3
        if t in (FREE, BALL):
            dq = quat.multiply(quat.conjugate(q0[:, a:a + 4]), q1[:, a:a + 4])
            dq = quat.canonical(quat.normalize(dq))
            s = np.linalg.norm(dq[:, 1:], axis=1, keepdims=True)
            theta = 2.0 * np.arctan2(s, dq[:, :1])
            axis = np.divide(dq[:, 1:], s, out=np.zeros_like(dq[:, 1:]), where=s > 1e-15)
            qvel[:-1, d:d + 3] = axis * theta / dt
        elif t in (HINGE, SLIDE):
            qvel[:-1, d] = (q1[:, a] - q0[:, a]) / dt
    qvel[-1] = qvel[-2]
    return qvel


def hinge_angles(q: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Angles (F, n) of n hinges about unit ``axes`` (n, 3) (each +-x, +-y or +-z, distinct)
    composed intrinsically, that make rotations ``q`` (F, 4)."""
    letters = "".join("XYZ"[int(np.argmax(np.abs(a)))] for a in axes)
    signs = np.array([np.sign(a[np.argmax(np.abs(a))]) for a in axes])
    if len(axes) == 1:
        k = "XYZ".index(letters)
        return (2.0 * np.arctan2(q[:, 1 + k] * signs[0], q[:, 0]))[:, None]
    if len(axes) != 3 or len(set(letters)) != 3:
        raise ValueError(f"hinges about {letters} cannot hold an arbitrary rotation")
    return quat.to_euler(q, letters, degrees=False) * signs


def qpos_from_clip(character: Character, clip: Clip) -> np.ndarray:
    """(F, nq) qpos of ``character`` playing a clip of its keyframe layout (by joint names),
    in any up axis (y-up keyframes are turned to z-up). Exact: the character's FK of the
    result is the clip's FK wherever the hinges can express the rotation (all but revolute
    joints moved off their axis, which are projected on it)."""
    layout = character.layout
    if layout is None:
        raise ValueError(f"the {character.name} has no keyframe layout")
    missing = [n for n in layout.joint_names if n not in clip.joint_names]
    if missing:
        raise ValueError(f"clip {clip.name!r} is not a {layout.name} clip: it lacks joints {', '.join(missing)}")
    z = clip if clip.up == "z" else clip.to_up("z", from_up=clip.up or layout.up)
    model = character.model
    qpos = np.tile(model.qpos0, (z.num_frames, 1))
    for name in layout.joint_names:
        j = z.skeleton.index(name)
        local = z.rotations[:, j]
        body = character.body_id(name)
        if name == layout.joint_names[0]:
            adr = model.jnt_qposadr[model.body_jntadr[body]]
            qpos[:, adr:adr + 3] = z.root_translation
            qpos[:, adr + 3:adr + 7] = quat.canonical(local)
            continue
        hinges = character.hinges[name]
        if not hinges:
            continue
        # Hinges turn the body after its fixed frame: local = body_quat * hinge rotations.
        local = quat.multiply(quat.conjugate(model.body_quat[body]), local)
        angles = np.unwrap(hinge_angles(local, np.array([h.axis for h in hinges])), axis=0)
        for h, a in zip(hinges, angles.T):
            qpos[:, h.qpos] = a
    return qpos


def clip_from_qpos(character: Character, qpos: np.ndarray, fps: float, loop: bool = False) -> Clip:
    """The character's keyframe-layout clip (z-up) of ``qpos`` (F, nq): the inverse of
    ``qpos_from_clip``."""
    layout = character.layout
    if layout is None:
        raise ValueError(f"the {character.name} has no keyframe layout")
    model = character.model
    F = len(qpos)
    skeleton = layout.skeleton().rotated(_Y_UP_TO_Z_UP)
    rotations = np.tile(quat.IDENTITY, (F, len(layout.joint_names), 1))
    root = np.zeros((F, 3))
    for j, name in enumerate(layout.joint_names):
        body = character.body_id(name)
        if j == 0:
            adr = model.jnt_qposadr[model.body_jntadr[body]]
            root = qpos[:, adr:adr + 3]
            rotations[:, 0] = quat.normalize(qpos[:, adr + 3:adr + 7])
            continue
        q = np.tile(model.body_quat[body], (F, 1))
        for h in character.hinges[name]:
            q = quat.multiply(q, quat.from_axis_angle(h.axis, qpos[:, h.qpos]))
        rotations[:, j] = q
    return Clip(skeleton, 1.0 / fps, root, rotations, loop=loop, units="m", up="z", name=character.name)


def motion_from_clip(character: Character, clip: Clip, fps: float | None = None, source: str = "") -> CharacterMotion:
    """A keyframe-layout clip as a CharacterMotion, resampled to ``fps`` if given."""
    if fps is not None and abs(fps - clip.fps) > 1e-9:
        clip = clip.resample(fps)
    qpos = qpos_from_clip(character, clip)
    return CharacterMotion(character.name, qpos, finite_difference_qvel(character.model, qpos, clip.fps),
                           clip.fps, source or clip.name, clip.loop)


