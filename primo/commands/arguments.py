"""Argument types that several commands share, light to import: ``primo serve`` and ``primo
jobs`` build their parsers without the motion or training modules (and so without MuJoCo)."""
from __future__ import annotations

import argparse
import json
import re


def parse_samples(text: str) -> int:
    """A sample count: 20M, 500k, 1.5M, 2e6 or 4096."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kKmMgG]?)\s*", str(text))
    if not m:
        raise argparse.ArgumentTypeError(f"not a sample count: {text!r} (e.g. 20M, 500k, 4096)")
    scale = {"": 1, "k": 10 ** 3, "m": 10 ** 6, "g": 10 ** 9}[m.group(2).lower()]
    value = int(round(float(m.group(1)) * scale))
    if value < 1:
        raise argparse.ArgumentTypeError(f"sample count must be at least 1, got {text!r}")
    return value


def key_value(text: str) -> tuple[str, object]:
    """KEY=VALUE with VALUE read as JSON when it is JSON (8, 3e-4, true, "x"), else as text."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def add_training_device(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--device`` of a training command (``pretrain``, ``transfer``): the
    env's physics, and where the learner runs. Checked where they are used (an unknown backend or
    device, or CUDA that torch cannot see, is one error line)."""
    parser.add_argument("--backend", default="native",
                        help="physics backend of the training: native (default; MuJoCo's batch on the CPU) or warp "
                             "(MuJoCo Warp, on --device)")
    parser.add_argument("--device", default="cpu",
                        help="where the learner (policy, PPO update) runs, and the warp backend's physics: cpu "
                             "(default) or cuda; the native backend's physics stays on the CPU")
