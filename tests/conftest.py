"""Shared fixtures: the real data folder (tests that need it skip when it is absent)."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("FLEETSLAM_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture
def data_dir() -> Path:
    """../shared/data (or $FLEETSLAM_DATA); skips the test when it is absent."""
    if not DATA.is_dir():
        pytest.skip(f"real data not found at {DATA}")
    return DATA


def data_file(rel: str) -> Path:
    """The file ``rel`` of the real data (or of ``$FLEETSLAM_DATA/..`` for ``../tools/...``);
    skips the calling test when it is absent. For helpers that are not fixtures."""
    path = DATA / rel
    if not path.exists():
        pytest.skip(f"real data absent: {path}")
    return path
