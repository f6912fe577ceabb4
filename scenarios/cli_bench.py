"""``fleetslam bench merge`` and ``fleetslam bench slam``: the command-line side of
scenarios.bench (a module of its own so that scenarios/cli.py stays small). Each command only
parses: it checks ``--out`` first, then the library function looks the method names up before
any work; errors become one line on stderr as everywhere in the CLI (scenarios.cli)."""

from __future__ import annotations

from pathlib import Path

import typer

from fleetslam.scenarios.cli_options import scheduler_option, workers_option
from fleetslam.scenarios.signals import exit_code_of
from fleetslam.slam.output import new_out_dir

bench_app = typer.Typer(
    no_args_is_help=True, help="Rank merge or SLAM methods (yours by name) beside the built-ins."
)


def _bench_command(which: str, doc: str) -> None:
    """Add ``bench <which>``, which runs ``scenarios.bench.bench_<which>`` and prints its table
    on stdout (the files written on stderr)."""

    def command(
        method: list[str] = typer.Option(
            None,
            "--method",
            help="A method to rank beside the built-ins (repeatable): a registered name, an "
            "entry point's name or package.module:attribute.",
        ),
        out: Path = typer.Option(..., "--out", help="Folder for results.csv and table.md."),
        quick: bool = typer.Option(False, "--quick", help="A few cases (CI-sized)."),
        workers: int = workers_option(),
        scheduler: str = scheduler_option(),
        detector: list[str] = typer.Option(
            None,
            "--detector",
            help="merge only: also rank the feature method with this detector (repeatable), "
            "e.g. superpoint (needs torch), as feature+<detector>",
        ),
    ) -> None:
        # imported here: scenarios.cli imports this module, and the benchmarks bring the
        # whole testbed, which `fleetslam --help` need not load
        from fleetslam.scenarios import bench
        from fleetslam.scenarios.cli import fail, reported

        run = bench.bench_merge if which == "merge" else bench.bench_slam
        if detector and which != "merge":
            fail("--detector is an option of bench merge (the feature method's detectors)")
        extra = {"detectors": detector} if detector else {}
        try:
            with reported(), new_out_dir(out):
                res = run(method or [], out, quick=quick, workers=workers, scheduler=scheduler,
                          progress=True, **extra)  # fmt: skip
        except KeyboardInterrupt as e:
            fail("interrupted: the benchmark wrote nothing", exit_code_of(e))
        typer.echo(res.table)
        for line in res.warnings():
            typer.echo(line, err=True)
        errors = f"; {len(res.errors)} cases could not be scored (errors.md)" if res.errors else ""
        typer.echo(f"wrote {out / 'results.csv'} and {out / 'table.md'}{errors}", err=True)

    command.__doc__ = doc
    bench_app.command(which)(command)


_bench_command(
    "merge",
    """Rank pair methods beside feature, histogram and baseline (results.csv, table.md).

    The cases: simulated pairs at mixed resolutions and overlaps, real-map cuts and pairs that
    share nothing; success within 0.5 deg and one coarse cell, false merges, errors, time.""",
)
_bench_command(
    "slam",
    """Rank SLAM methods beside the built-in grid SLAM (results.csv, table.md).

    The cases: the office and loop scenarios at two (r, T) and the Intel log with its
    relations; ATE, RPE, map IoU, relations error, ms per scan.""",
)
