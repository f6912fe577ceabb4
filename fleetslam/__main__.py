"""``python -m fleetslam``: the command line."""

from fleetslam.scenarios.cli import main

main()
