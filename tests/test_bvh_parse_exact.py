"""The motion block's values are exactly what Python's float() gives each token.

Parsing decimal text is deterministic, so this is a bitwise comparison, on every real BVH file
(../shared/motions/ and data_fixtures/) and on the same data rewritten with the layouts
exporters use (CRLF, tabs, trailing spaces, frames wrapped over lines).
"""
from pathlib import Path

import numpy as np
import pytest

from motion import bvh

REPO = Path(__file__).resolve().parents[1]
FILES = sorted((REPO.parent / "shared" / "motions").rglob("*.bvh")) + sorted((REPO / "data_fixtures").rglob("*.bvh"))


def motion_block(text: str) -> tuple[str, list[str]]:
    """(header through the Frame Time line, the data lines after it)."""
    lines = text.split("\n")
    k = next(i for i, t in enumerate(lines) if t.strip().lower().startswith("frame time"))
    return "\n".join(lines[: k + 1]), lines[k + 1:]


def python_floats(data_lines: list[str], channels: int) -> np.ndarray:
    return np.array([float(t) for line in data_lines for t in line.split()], dtype=np.float64).reshape(-1, channels)


def assert_bitwise(got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == np.float64 and got.shape == want.shape
    differ = got.view(np.int64) != want.view(np.int64)  # also tells -0.0 from 0.0
    assert not differ.any(), f"{int(differ.sum())} values differ, first at {np.argwhere(differ)[0]}"


def test_there_are_real_files():
    assert any(f.parent.name == "data_fixtures" for f in FILES)


@pytest.mark.parametrize("path", FILES, ids=[f"{f.parent.name}/{f.name}" for f in FILES])
def test_values_are_pythons_floats(path):
    text = bvh._read_text(path)
    skeleton, _, values = bvh._parse_channels(text, path)
    _, data = motion_block(text)
    assert_bitwise(values, python_floats(data, skeleton.num_channels))


def layouts(header: str, data: list[str], channels: int) -> dict[str, str]:
    rows = [line.split() for line in data if line.strip()]
    wrapped = []
    for row in rows:  # each frame over two lines, split mid-joint
        cut = max(1, channels // 2 + 1)
        wrapped += [" ".join(row[:cut]), " ".join(row[cut:])]
    return {
        "crlf": "\r\n".join([header.replace("\n", "\r\n")] + [" ".join(r) for r in rows]) + "\r\n",
        "tabs_and_trailing_spaces": "\n".join([header] + ["\t".join(r) + " \t " for r in rows]) + "\n\n",
        "padded_with_spaces": "\n".join([header] + ["  " + "   ".join(r) for r in rows]),
        "wrapped": "\n".join([header] + wrapped) + "\n",
    }


# One file of each exporter is enough for the layouts: the tokens are the same.
LAYOUT_FILES = [f for f in FILES if f.name in ("01_01.bvh", "rokoko_jesse_dance.bvh", "walk_cycle.bvh")]


@pytest.mark.parametrize("path", LAYOUT_FILES, ids=[f.name for f in LAYOUT_FILES])
def test_values_exact_in_every_layout(path):
    text = bvh._read_text(path)
    header, data = motion_block(text)
    skeleton, _, want = bvh._parse_channels(text, path)
    for name, variant in layouts(header, data, skeleton.num_channels).items():
        _, _, got = bvh._parse_channels(variant, f"{path.name} ({name})")
        assert_bitwise(got, want)
