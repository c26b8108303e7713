from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
MOTIONS = SHARED / "motions"
sys.path.insert(0, str(REPO))


def shared_bvh_files() -> list[Path]:
    return sorted(MOTIONS.glob("**/*.bvh"))


def deepmimic_clips() -> list[Path]:
    return sorted((MOTIONS / "deepmimic").glob("*.txt"))


def needs_shared(path: Path = MOTIONS):
    return pytest.mark.skipif(not path.exists(), reason=f"shared data not found at {path} (../shared beside the repo)")


@pytest.fixture(scope="session")
def humanoid_set() -> Path:
    """The bundled humanoid primitive set's folder."""
    from imitation.learning.primitive_set import bundled_sets
    return bundled_sets()["humanoid"]
