"""A plug-in module that exits while it is imported (FLEETSLAM_TEST_BAD=interrupt: raises
KeyboardInterrupt instead): loading it must be a one-line error, exit 2, not a silent exit 0."""

import os
import sys

if os.environ.get("FLEETSLAM_TEST_BAD") == "interrupt":
    raise KeyboardInterrupt
sys.exit(0)


def pair(a, b, *, rng):  # never reached
    raise AssertionError
