"""Shared fixtures: the real data folder (tests that need it skip when it is absent)."""

import os
import signal
from pathlib import Path

import pytest

# A suite started in the background by a non-interactive shell inherits SIGINT ignored, and so
# would every run it starts (fleetslam keeps an ignored SIGINT ignored, as a background job
# should): the Ctrl-C tests need it delivered, as in a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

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
