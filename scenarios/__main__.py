"""``python -m scenarios`` is the ``fleetslam`` command."""

from fleetslam.scenarios.cli import main

main()
