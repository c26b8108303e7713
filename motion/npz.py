"""primo's own clip format: one ``.npz`` (numpy zip, no pickle) holding a whole Clip.

Arrays (F frames, J joints, E End Sites):
  format            ()      "primo.clip/1"
  name              ()      clip name
  joint_names       (J,)    unicode
  parents           (J,)    int64, -1 for the root
  offsets           (J, 3)  float64, clip units
  channels          (J,)    unicode, each joint's BVH channels joined by spaces
  end_site_parents  (E,)    int64
  end_site_offsets  (E, 3)  float64
  frame_time        ()      float64 seconds
  root_translation  (F, 3)  float64, clip units, clip axes
  rotations         (F, J, 4) float64 local quaternions w, x, y, z
  translations      (F, J, 3) float64, only when the clip animates non-root translations
  loop              ()      bool
  units, up         ()      unicode, "" when unknown
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from primo.files import atomic_open

from .clip import Clip
from .errors import MotionFormatError
from .skeleton import Skeleton

FORMAT = "primo.clip/1"
_REQUIRED = ("format", "joint_names", "parents", "offsets", "channels", "frame_time", "root_translation", "rotations")


def save_clip(clip: Clip, path: str | Path) -> None:
    sk = clip.skeleton
    arrays = dict(
        format=np.array(FORMAT), name=np.array(clip.name), joint_names=np.array(sk.joint_names),
        parents=sk.parents, offsets=sk.offsets, channels=np.array([" ".join(c) for c in sk.channels]),
        end_site_parents=sk.end_site_parents, end_site_offsets=sk.end_site_offsets,
        frame_time=np.array(clip.frame_time), root_translation=clip.root_translation, rotations=clip.rotations,
        loop=np.array(clip.loop), units=np.array(clip.units or ""), up=np.array(clip.up or ""),
    )
    if clip.translations is not None:
        arrays["translations"] = clip.translations
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def load_clip(path: str | Path) -> Clip:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise MotionFormatError(path, f"not a primo clip file ({e})") from None
    found = str(data.get("format", ""))
    if found != FORMAT:
        hint = "; it is a character motion (qpos), e.g. from `primo retarget`" if found.startswith("primo.character_motion") else ""
        raise MotionFormatError(path, f"format {found!r} is not a clip ({FORMAT!r}){hint}", field="format")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise MotionFormatError(path, f"missing arrays {', '.join(missing)}", field=missing[0])
    try:
        sk = Skeleton(tuple(str(n) for n in data["joint_names"]), data["parents"], data["offsets"],
                      [tuple(str(c).split()) for c in data["channels"]],
                      data.get("end_site_parents", np.zeros(0, np.int64)), data.get("end_site_offsets", np.zeros((0, 3))))
        return Clip(sk, float(data["frame_time"]), data["root_translation"], data["rotations"], data.get("translations"),
                    loop=bool(data.get("loop", False)), units=str(data.get("units", "")) or None,
                    up=str(data.get("up", "")) or None, name=str(data.get("name", path.stem)))
    except ValueError as e:
        raise MotionFormatError(path, str(e)) from None
