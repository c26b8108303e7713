"""BVH (Biovision Hierarchy) reading and writing.

Reading accepts what real exporters write (any rotation order per joint, position channels on
any joint replacing its OFFSET, 0-channel joints, End Sites, tabs, CRLF, braces on the name's
line, frames wrapped over lines, zero frames) and rejects broken files with a
``MotionFormatError`` naming the file and line. The motion block, most of a file, is parsed
in C by ``np.loadtxt``, which gives each token exactly the float64 of Python's ``float``
(tests/test_bvh_parse_exact.py checks every real file bitwise); frames wrapped over lines and
broken files take an exact slower pass that names the line of a bad value.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from primo.files import atomic_write_text

from . import quaternion as quat
from .clip import Clip
from .errors import MotionFormatError
from .skeleton import CHANNEL_NAMES, POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton

_CHANNEL_LOOKUP = {c.lower(): c for c in CHANNEL_NAMES}
_FRAMES = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.I)
_FRAME_TIME = re.compile(r"^\s*frame\s+time\s*:\s*(\S*)\s*$", re.I)


def _number(path, tok: str, line: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise MotionFormatError(path, f"expected a number for {what}, found {tok!r}", line=line) from None
    if not math.isfinite(v):
        raise MotionFormatError(path, f"{what} is {tok!r}; values must be finite", line=line)
    return v


class _Tokens:
    """Header tokens with their 1-based line numbers; braces are tokens of their own."""

    def __init__(self, path, lines: list[str]):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for i, text in enumerate(lines, start=1):
            if text.strip().upper() == "MOTION":
                self.items.append(("MOTION", i))
                self.end_line = i
                break
            if "{" in text or "}" in text:
                text = text.replace("{", " { ").replace("}", " } ")
            self.items.extend([(tok, i) for tok in text.split()])
        else:  # no MOTION: the file ends at its last non-blank line
            self.end_line = max((i for i, t in enumerate(lines, start=1) if t.strip()), default=1)
        self.pos = 0

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, expecting: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise MotionFormatError(self.path, f"file ends where {expecting} was expected", line=self.end_line)
        self.pos += 1
        return self.items[self.pos - 1]


def _parse_hierarchy(path, lines: list[str]):
    toks = _Tokens(path, lines)
    tok, line = toks.next("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        raise MotionFormatError(path, f"expected HIERARCHY, found {tok!r}", line=line)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float] | None] = []
    channels: list[tuple[str, ...]] = []
    end_parents: list[int] = []
    end_offsets: list[list[float] | None] = []
    # Stack of open blocks: ("joint", index, line) or ("end", end-site index, line).
    stack: list[tuple[str, int, int]] = []
    root_closed = False
    while True:
        tok, line = toks.next("a joint or MOTION")
        word = tok.upper()
        if word in ("ROOT", "JOINT"):
            if root_closed:
                raise MotionFormatError(path, "a second ROOT: files with several skeletons are not supported", line=line)
            if word == "ROOT" and stack:
                raise MotionFormatError(path, "ROOT inside another joint (is a '}' missing?)", line=line)
            if word == "JOINT" and (not stack or stack[-1][0] != "joint"):
                where = "before ROOT" if not stack else "inside an End Site"
                raise MotionFormatError(path, f"JOINT {where}", line=line)
            parts = []
            while (item := toks.peek()) is not None and item[1] == line and item[0] != "{":
                parts.append(item[0])
                toks.pos += 1
            if not parts:
                raise MotionFormatError(path, f"{word} without a name", line=line)
            brace, bline = toks.next("'{'")
            if brace != "{":
                raise MotionFormatError(path, f"expected '{{' after {word} {' '.join(parts)}, found {brace!r}", line=bline)
            parents.append(stack[-1][1] if stack else -1)
            names.append(" ".join(parts))
            offsets.append(None)
            channels.append(())
            stack.append(("joint", len(names) - 1, line))
        elif word == "END":
            site, sline = toks.next("Site")
            if site.upper() != "SITE":
                raise MotionFormatError(path, f"expected 'End Site', found 'End {site}'", line=sline)
            if not stack or stack[-1][0] != "joint":
                raise MotionFormatError(path, "End Site outside a joint", line=line)
            brace, bline = toks.next("'{'")
            if brace != "{":
                raise MotionFormatError(path, f"expected '{{' after End Site, found {brace!r}", line=bline)
            end_parents.append(stack[-1][1])
            end_offsets.append(None)
            stack.append(("end", len(end_parents) - 1, line))
        elif word == "OFFSET":
            if not stack:
                raise MotionFormatError(path, "OFFSET outside a joint", line=line)
            vals = [_number(path, toks.next("an OFFSET value")[0], line, "OFFSET") for _ in range(3)]
            kind, idx, _ = stack[-1]
            target = offsets if kind == "joint" else end_offsets
            if target[idx] is not None:
                raise MotionFormatError(path, "a second OFFSET for the same joint", line=line)
            target[idx] = vals
        elif word == "CHANNELS":
            if not stack or stack[-1][0] != "joint":
                raise MotionFormatError(path, "CHANNELS outside a joint", line=line)
            ntok, _ = toks.next("the channel count")
            if not ntok.isdigit():
                raise MotionFormatError(path, f"expected the channel count, found {ntok!r}", line=line)
            chans = []
            for _ in range(int(ntok)):
                ctok, cline = toks.next("a channel name")
                c = _CHANNEL_LOOKUP.get(ctok.lower())
                if c is None:
                    raise MotionFormatError(
                        path, f"unknown channel name {ctok!r} (expected one of {', '.join(CHANNEL_NAMES)}; "
                        f"CHANNELS says {ntok})", line=cline)
                if c in chans:
                    raise MotionFormatError(path, f"channel {c} listed twice", line=cline)
                chans.append(c)
            idx = stack[-1][1]
            if channels[idx]:
                raise MotionFormatError(path, "a second CHANNELS line for the same joint", line=line)
            channels[idx] = tuple(chans)
        elif tok == "}":
            if not stack:
                raise MotionFormatError(path, "unbalanced '}': no block is open", line=line)
            kind, idx, opened = stack.pop()
            if kind == "joint" and offsets[idx] is None:
                raise MotionFormatError(path, f"joint {names[idx]!r} (line {opened}) has no OFFSET", line=line)
            if kind == "end" and end_offsets[idx] is None:
                raise MotionFormatError(path, f"End Site (line {opened}) has no OFFSET", line=line)
            if not stack:
                root_closed = True
        elif word == "MOTION":
            if stack:
                kind, idx, opened = stack[-1]
                what = f"joint {names[idx]!r}" if kind == "joint" else "End Site"
                raise MotionFormatError(path, f"unbalanced braces: {what} opened at line {opened} is not closed "
                                        "before MOTION", line=line)
            if not names:
                raise MotionFormatError(path, "no ROOT joint before MOTION", line=line)
            break
        else:
            raise MotionFormatError(path, f"unexpected {tok!r} in the hierarchy", line=line)
    sk = Skeleton(tuple(names), np.array(parents), np.array(offsets), tuple(channels),
                  np.array(end_parents, dtype=np.int64), np.array(end_offsets, dtype=np.float64).reshape(-1, 3))
    return sk, line


def _locate_bad_token(path, lines: list[str], first_line: int) -> None:
    """Raise for the first token of the motion block that is not a finite number."""
    for k, text in enumerate(lines):
        for tok in text.split():
            try:
                v = float(tok)
            except ValueError:
                raise MotionFormatError(path, f"expected a number in the motion data, found {tok!r}",
                                        line=first_line + k) from None
            if not math.isfinite(v):
                raise MotionFormatError(path, f"motion value {tok!r} is not finite", line=first_line + k)


def _check_layout(path, counts: np.ndarray, first_line: int, num_channels: int, frames: int, frames_line: int) -> None:
    """Check that the values form ``frames`` frames of ``num_channels``: one frame a line, or
    frames wrapped over lines but never two frames sharing a line."""
    C = num_channels
    filled = np.flatnonzero(counts)
    total = int(counts.sum())
    if C == 0:
        if total:
            raise MotionFormatError(path, "motion values present but no joint has channels",
                                    line=first_line + int(filled[0]))
        return
    exact = counts[filled] == C
    if exact.all():
        found = len(filled)
    elif len(filled) == frames or exact.mean() > 0.5:  # one frame a line, one line off
        k = int(filled[np.flatnonzero(~exact)[0]])
        raise MotionFormatError(path, f"{counts[k]} values on this motion line, expected {C} (one per channel)",
                                line=first_line + k)
    else:
        ends = np.cumsum(counts)
        boundaries = np.arange(1, total // C + 1) * C
        missing = boundaries[~np.isin(boundaries, ends)]
        if len(missing):
            k = int(np.searchsorted(ends, missing[0]))
            raise MotionFormatError(path, f"frame {int(missing[0] // C)} ends in the middle of this line "
                                    f"({C} values per frame)", line=first_line + k)
        if total % C:
            k = int(filled[-1])
            raise MotionFormatError(path, f"the last frame has {total % C} of its {C} values", line=first_line + k)
        found = total // C
    if found != frames:
        span = f"lines {first_line + int(filled[0])}-{first_line + int(filled[-1])}" if len(filled) else "no lines"
        raise MotionFormatError(path, f"Frames: says {frames}, but the motion data holds {found} frames ({span})",
                                line=frames_line)


def parse_bvh(text: str, path: str | Path | None = None) -> Clip:
    """Parse BVH text. ``path`` is used in error messages and as the clip's name."""
    skeleton, frame_time, values = _parse_channels(text, path)
    return _clip_from_channels(skeleton, values, frame_time, Path(path).stem if path else "")


def _parse_channels(text: str, path) -> tuple[Skeleton, float, np.ndarray]:
    """The skeleton, the frame time and the motion block's (F, C) channel values, each
    exactly the float64 that Python's ``float`` gives its token."""
    lines = text.split("\n")
    skeleton, motion_line = _parse_hierarchy(path, lines)
    k = motion_line  # 0-based index of the line after MOTION
    while k < len(lines) and not lines[k].strip():
        k += 1
    m = _FRAMES.match(lines[k]) if k < len(lines) else None
    if not m:
        raise MotionFormatError(path, "expected 'Frames: N' after MOTION", line=min(k + 1, len(lines)))
    frames_line = k + 1
    if not m.group(1).isdigit():
        raise MotionFormatError(path, f"Frames: must be a whole number, found {m.group(1)!r}", line=frames_line)
    frames = int(m.group(1))
    k += 1
    m = _FRAME_TIME.match(lines[k]) if k < len(lines) else None
    if not m:
        raise MotionFormatError(path, "expected 'Frame Time: seconds' after Frames:", line=min(k + 1, len(lines)))
    frame_time = _number(path, m.group(1), k + 1, "Frame Time")
    if frame_time <= 0:
        raise MotionFormatError(path, f"Frame Time must be positive, found {m.group(1)}", line=k + 1)
    k += 1
    data_lines = lines[k:]
    first_line = k + 1
    C = skeleton.num_channels
    values = None
    if C and frames:
        try:  # fast path: one frame per line, parsed in C
            values = np.loadtxt(data_lines, comments=None, ndmin=2, dtype=np.float64)
        except ValueError:
            values = None
        if values is not None and values.shape != (frames, C):
            values = None
    if values is None:  # wrapped frames, zero frames, or a broken file: find out which
        values = _parse_values_slowly(path, data_lines, first_line, C, frames, frames_line)
    if not np.isfinite(values).all():
        bad = int(np.flatnonzero(~np.isfinite(values.reshape(-1)))[0])
        counts = np.fromiter((len(t.split()) for t in data_lines), dtype=np.int64, count=len(data_lines))
        k = int(np.searchsorted(np.cumsum(counts), bad, side="right"))
        raise MotionFormatError(path, f"motion value {values.reshape(-1)[bad]} is not finite", line=first_line + k)
    return skeleton, frame_time, values.reshape(frames, C)


def _parse_values_slowly(path, data_lines: list[str], first_line: int, C: int, frames: int,
                         frames_line: int) -> np.ndarray:
    counts = np.fromiter((len(t.split()) for t in data_lines), dtype=np.int64, count=len(data_lines))
    values = np.zeros(0)
    if counts.sum():
        try:
            values = np.array(" ".join(data_lines).split(), dtype=np.float64)
        except ValueError:
            _locate_bad_token(path, data_lines, first_line)
            raise
    _check_layout(path, counts, first_line, C, frames, frames_line)
    return values.reshape(frames, C)


def _clip_from_channels(sk: Skeleton, values: np.ndarray, frame_time: float, name: str) -> Clip:
    F, J = len(values), sk.num_joints
    col = np.cumsum([0] + [len(c) for c in sk.channels])
    # Rotation channels one row each, (R, F) half angles: every joint's trigonometry in one
    # call, and the composition of each rotation order on contiguous rows.
    rot_cols: list[int] = []
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_joints: list[int] = []  # position channels: joint, axis (0=x, 1=y, 2=z), column
    pos_axes: list[int] = []
    pos_cols: list[int] = []
    for j, chans in enumerate(sk.channels):
        rows = []
        for i, c in enumerate(chans):
            if c in ROTATION_CHANNELS:
                rows.append(len(rot_cols))
                rot_cols.append(col[j] + i)
            else:
                pos_joints.append(j), pos_axes.append(POSITION_CHANNELS.index(c)), pos_cols.append(col[j] + i)
        joints, joint_rows = by_order.setdefault(sk.rotation_order(j), ([], []))
        joints.append(j)
        joint_rows.append(rows)
    half = values.T[rot_cols] * (0.5 * np.pi / 180.0)
    cos, sin = np.cos(half), np.sin(half)
    rot = np.empty((4, J, F))
    for order, (joints, joint_rows) in by_order.items():
        rows = np.array(joint_rows, dtype=np.int64).reshape(len(joints), len(order)).T
        for axis, component in enumerate(quat.from_euler_components(cos[rows], sin[rows], order)):
            rot[axis, joints] = component
    rotations = np.ascontiguousarray(rot.transpose(2, 1, 0))

    # Position channels replace their joint's OFFSET components, all in one copy; the root's
    # go to root_translation (translations' root column is not used: it keeps the OFFSET).
    local = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    local[:, pos_joints, pos_axes] = values[:, pos_cols]
    root = local[:, 0].copy()
    translations = None
    if any(j > 0 for j in pos_joints):
        translations = local
        translations[:, 0] = sk.offsets[0]
    return Clip(sk, frame_time, root, rotations, translations, name=name)


def _read_text(path: Path) -> str:
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # old exporters write names in a legacy code page


def load_bvh(path: str | Path) -> Clip:
    """Read a BVH file. Units and axes stay the file's own; see ``Clip.to_metres``/``to_z_up``."""
    path = Path(path)
    return parse_bvh(_read_text(path), path)


# --- writing --------------------------------------------------------------------------------

def _written_channels(clip: Clip) -> list[tuple[str, ...]]:
    """Each joint's channels as written: the skeleton's own, plus whatever the motion needs
    that they cannot express (so writing never loses motion)."""
    sk = clip.skeleton
    out = []
    for j in range(sk.num_joints):
        chans = list(sk.channels[j])
        local = clip.root_translation if j == 0 else (clip.translations[:, j] if clip.translations is not None else None)
        if local is not None and len(local):
            pos_axes = sk.position_axes(j)
            fixed = [a for a in range(3) if a not in pos_axes]
            if not np.allclose(local[:, fixed], sk.offsets[j, fixed], rtol=0, atol=1e-12):
                chans = [c for c in chans if c not in POSITION_CHANNELS]
                chans = list(POSITION_CHANNELS) + chans
        order = sk.rotation_order(j)
        q = clip.rotations[:, j]
        if len(order) < 3 and len(q):
            representable = True
            if len(order) == 0:
                representable = np.allclose(np.abs(q[:, 0]), 1.0, rtol=0, atol=1e-12)
            elif len(order) == 1:
                a = "XYZ".index(order)
                others = [1 + i for i in range(3) if i != a]
                representable = np.allclose(q[:, others], 0.0, rtol=0, atol=1e-12)
            else:
                representable = False
            if not representable:
                missing = [c for c in ("Z", "Y", "X") if c not in order]
                full = [f"{a}rotation" for a in order + "".join(missing)]
                chans = [c for c in chans if c not in ROTATION_CHANNELS] + full
        out.append(tuple(chans))
    return out


def format_bvh(clip: Clip) -> str:
    sk = clip.skeleton
    channels = _written_channels(clip)
    children: list[list[int]] = [[] for _ in range(sk.num_joints)]
    for j in range(1, sk.num_joints):
        children[sk.parents[j]].append(j)
    ends: list[list[int]] = [[] for _ in range(sk.num_joints)]
    for e, p in enumerate(sk.end_site_parents):
        ends[p].append(e)

    def vec(v) -> str:
        return " ".join(f"{x:.9g}" for x in v)

    out = ["HIERARCHY"]
    written: list[int] = []  # depth-first order, the order of BVH's channel values
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing)
    while stack:
        j, depth, closing = stack.pop()
        ind = "\t" * depth
        if closing:
            out.append(f"{ind}}}")
            continue
        written.append(j)
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {sk.joint_names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {vec(sk.offsets[j])}")
        if channels[j]:
            out.append(f"{ind}\tCHANNELS {len(channels[j])} {' '.join(channels[j])}")
        for e in ends[j]:
            out += [f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {vec(sk.end_site_offsets[e])}", f"{ind}\t}}"]
        stack.append((j, depth, True))
        for c in reversed(children[j]):
            stack.append((c, depth + 1, False))
    out += ["MOTION", f"Frames: {clip.num_frames}", f"Frame Time: {clip.frame_time:.9g}"]

    if clip.num_frames:
        values = _channel_values(clip, channels, written)
        row = " ".join(["%.9g"] * values.shape[1])
        out.append("\n".join(row % tuple(v) for v in values.tolist()))
    return "\n".join(out) + "\n"


def _channel_values(clip: Clip, channels: list[tuple[str, ...]], order: list[int]) -> np.ndarray:
    """(F, C) channel values, degrees and clip units, for the written channel layout, joints
    in ``order`` (the hierarchy's depth-first order)."""
    sk, F = clip.skeleton, clip.num_frames
    columns = []
    for j in order:
        chans = channels[j]
        rot_order = "".join(c[0] for c in chans if c in ROTATION_CHANNELS)
        q = clip.rotations[:, j]
        if len(rot_order) == 3:
            euler = quat.to_euler(q, rot_order)
        elif len(rot_order) == 1:  # a single-axis joint: its angle is the twist about that axis
            a = "XYZ".index(rot_order)
            euler = np.degrees(2.0 * np.arctan2(q[:, 1 + a], q[:, 0]))[:, None]
        local = clip.root_translation if j == 0 else (
            clip.translations[:, j] if clip.translations is not None else np.broadcast_to(sk.offsets[j], (F, 3)))
        r = 0
        for c in chans:
            if c in POSITION_CHANNELS:
                columns.append(local[:, POSITION_CHANNELS.index(c)])
            else:
                columns.append(euler[:, r])
                r += 1
    return np.stack(columns, axis=1) if columns else np.zeros((F, 0))


def save_bvh(clip: Clip, path: str | Path) -> None:
    """Write ``clip`` as BVH, atomically. Joints keep their channel layout; a joint whose
    motion its channels cannot hold (e.g. a rotation on a 0-channel joint) gains channels.
    Joints are written depth first, so a skeleton listed in another order (DeepMimic's
    humanoid) reads back with its joints in depth-first order, names unchanged."""
    atomic_write_text(path, format_bvh(clip))
