"""``fleetslam train-features``: the command-line side of scenarios.feature_training (a module of
its own so that scenarios/cli.py stays small). It only parses; the library function checks the
rest; errors are one line on stderr (scenarios.cli), Ctrl-C and SIGTERM leave the last
checkpoint in the output folder."""

from __future__ import annotations

from pathlib import Path

import typer

from fleetslam.scenarios.cli_options import MAX_SEED, integer, number
from fleetslam.scenarios.signals import exit_code_of


def train_features_command(
    out: Path = typer.Option(
        ..., "--out", help="Folder for superpoint_maps.npz and training.json."
    ),
    minutes: float = typer.Option(
        6.0,
        "--minutes",
        parser=number("--minutes", 0.0, 600.0, lo_open=True, unit=" minutes"),
        help="Length of the schedule in minutes of the 2-core reference machine (a fixed step "
        "count: same seed and minutes, same weights); 6 made the shipped weights.",
    ),
    seed: int = typer.Option(
        0, "--seed", parser=integer("--seed", 0, MAX_SEED), help="Seed of data and weights."
    ),
    slam_maps: bool = typer.Option(
        True, "--slam-maps/--no-slam-maps", help="Also train on SLAM maps of simulated drives."
    ),
) -> None:
    """Train SuperPoint keypoints and descriptors for occupancy maps on the simulator's floor
    plans and SLAM maps (needs the learned extra: torch). Use the weights with --detector
    superpoint --descriptor superpoint; the package ships those of --minutes 6 --seed 0."""
    from fleetslam.scenarios.cli import fail, reported
    from fleetslam.scenarios.feature_training import train_features

    def say(line: str) -> None:
        typer.echo(line, err=True)

    try:
        with reported():
            res = train_features(out, minutes, seed, slam_maps, log=say)
    except KeyboardInterrupt as e:
        fail(f"interrupted: the last checkpoint is in {out}", exit_code_of(e))
    r = res.result
    typer.echo(f"{r.parameters} parameters, {r.seconds:.0f} s: wrote {r.weights}")
