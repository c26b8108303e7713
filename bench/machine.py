"""What every benchmark prints about the machine it ran on, and its shared argument type."""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
from pathlib import Path

import numpy as np


def cpu_model() -> str:
    """The CPU's model name where Linux tells it, else platform.processor()."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> float | None:
    """The 1-minute load average (runnable processes, all users), where the OS tells it: on a
    machine shared with other work, timings are only comparable at similar loads."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        return None


def machine_info(*packages: str) -> dict:
    """CPU, core count, platform, load average now, Python and numpy versions, and those of
    ``packages``."""
    info = {"cpu": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "load_average_1min": load_average(), "python": platform.python_version(), "numpy": np.__version__}
    info.update({p: importlib.metadata.version(p) for p in packages})
    return info


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value
