"""The ``fleetslam`` command line. Each command parses its arguments and calls one library
function; every error (a FleetslamError, a bad option, an unknown command) becomes one line
``error: ...`` on stderr and a non-zero exit, never a traceback.

Exit codes: 0 done, 2 bad input (options, files, an output folder another command is writing
into), 3 a well-formed request that cannot be met (``plan``: blocked start or goal, no path), 4
a plug-in failed, 5 the output could not be written (disk full, I/O error), 130 interrupted by
Ctrl-C, 143 stopped by SIGTERM. ``fleetslam run`` prints its run folder's path on stdout
(everything else goes to stderr), also when it is stopped once its folder is claimed.
"""

from __future__ import annotations

import ipaddress
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer

from fleetslam.scenarios.cli_bench import bench_app
from fleetslam.scenarios.cli_options import (
    MAX_DURATION,
    MAX_R,
    MAX_SEED,
    MAX_WORKERS,
    MIN_R,
    MIN_T,
    SEED_HELP,
    Duration,
    Seed,
    integer,
    number,
    numbers,
    scheduler_option,
    workers_option,
)
from fleetslam.scenarios.cli_train import train_features_command
from fleetslam.scenarios.signals import (
    STOPS,
    Interrupted,
    StopRequest,
    exit_code_of,
    signals_held,
)
from fleetslam.slam.errors import FleetslamError
from fleetslam.slam.output import LOCK_NAME, check_out_name, new_out_dir

try:  # typer >= 0.20 vendors click as typer._click; older typer uses click itself
    from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError
except ImportError:  # pragma: no cover
    from click.exceptions import ClickException, NoArgsIsHelpError, UsageError


app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False)
app.add_typer(bench_app, name="bench")  # scenarios/cli_bench.py
app.command("train-features")(train_features_command)  # scenarios/cli_train.py


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


@contextmanager
def reported() -> Iterator[None]:
    """A FleetslamError inside the block becomes a one-line error and its exit code."""
    try:
        yield
    except FleetslamError as e:
        fail(str(e), e.exit_code)


def out_path(text) -> Path:
    """A typer ``parser`` for ``--out``: refuses an empty name (which would mean the current
    folder) and control characters such as a newline (FleetslamError, exit 2)."""
    return check_out_name(str(text))


def _how(code: int) -> str:
    return "SIGTERM" if code == 143 else "Ctrl-C" if code == 130 else f"signal {code - 128}"


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"fleetslam {version('fleetslam')}")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            typer.echo("fleetslam (not installed)")
        raise typer.Exit(0)


@app.callback()
def fleetslam(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Multi-robot 2D lidar SLAM testbed: run scenarios, replay logs, merge maps, plan, sweep.

    Exit codes: 0 done, 2 bad input, 3 no plan possible, 4 a plug-in failed, 5 the output
    could not be written (disk full), 130 Ctrl-C, 143 SIGTERM."""


# --- run / scenarios / view (scenarios) -----------------------------------------------------
@app.command()
def run(
    scenario: str = typer.Argument(
        None, help="Scenario file or built-in name (default: office_3qcars)."
    ),
    out: Path = typer.Option(
        None, "--out", parser=out_path, help="Run folder (default: runs/<name>-<time>)."
    ),
    seed: int = typer.Option(None, "--seed", parser=Seed, help=SEED_HELP),
    duration: float = typer.Option(
        None,
        "--duration",
        parser=Duration,
        help=f"Override the simulated seconds (0 < S <= {MAX_DURATION:g}).",
    ),
    no_record: bool = typer.Option(False, "--no-record", help="Do not write recording.rrd."),
    slam_workers: int = typer.Option(
        None,
        "--slam-workers",
        parser=integer("--slam-workers", 0, MAX_WORKERS),
        help="Processes for the cars' SLAM (default: one per core with 2+ cars; 0: in-process).",
    ),
    bag: bool = typer.Option(
        False, "--bag", help="Also write bag/: a ROS 2 bag (MCAP) of scans, odometry, tf, truth."
    ),
) -> None:
    """Run a scenario headless and write its run folder; its path is printed on stdout.

    SIGTERM (kill) stops a run like Ctrl-C: the folder is written, exit 143 (130 for Ctrl-C).
    A folder another run is writing into is refused (exit 2); a write that fails (disk full)
    ends the run with exit 5."""
    from fleetslam.scenarios.progress import print_summary, progress_bar  # noqa: F401
    from fleetslam.scenarios.runner import Runner  # noqa: F401 - imported before the claim
    from fleetslam.scenarios.schema import load_scenario

    with reported():
        spec, path = load_scenario(scenario, seed=seed, duration=duration)
        out = out or Path("runs") / f"{spec.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        with new_out_dir(out):  # claimed until the run folder is written
            code = _run_claimed(spec, out, path.parent, not no_record, slam_workers, bag)
    raise typer.Exit(code)


def _run_claimed(spec, out: Path, base_dir: Path, record: bool, slam_workers, bag: bool) -> int:
    """Build the run and run it into the claimed folder ``out``; returns the exit code. From
    here on the folder is written and its path printed whatever happens: a signal during
    start-up leaves scenario.yaml and metrics.json (``write_unstarted``), a later one the run
    so far. A bad input found while the run is built is raised (FleetslamError), folder empty."""
    from fleetslam.scenarios.progress import print_summary, progress_bar
    from fleetslam.scenarios.runner import Runner, write_unstarted
    from fleetslam.slam.output import OutputError

    claimed_at = time.perf_counter()
    runner = None
    # a new folder gets its t = 0 metrics.json at once: a SIGKILL while the run is built leaves
    # one too (a folder holding an earlier run keeps its files until the run starts)
    fresh = all(p.name == LOCK_NAME for p in out.iterdir())
    early = ["scenario.yaml", "metrics.json"] if fresh else []
    try:
        # a signal while the run is built is acted on once it is built: one landing in an
        # import of a compiled module would come out as an ImportError
        with StopRequest() as startup:
            try:
                if early:
                    write_unstarted(spec, out, 0.0)
                runner = Runner(spec, out, base_dir, record, slam_workers, bag)
            except Exception:
                if startup.signum is None:
                    raise
                raise Interrupted(startup.signum) from None  # a second signal, mid-import
        startup.check()
        with progress_bar(spec.name, float(spec.duration)) as update:
            result = runner.run(update)
    except KeyboardInterrupt as e:
        code = exit_code_of(e)
        note = "metrics.json has interrupted: true"
        with signals_held():  # the folder is written, whatever signal comes next
            try:
                if runner is None:  # stopped while the run was being built
                    write_unstarted(spec, out, time.perf_counter() - claimed_at)
                else:  # a no-op when run() got to write the folder
                    runner.finish(interrupted=True)
                    if runner.output_error() is not None:
                        note += f"; incomplete: {runner.output_error()}"
            except OutputError as failed:
                note = f"incomplete: {failed}"
            typer.echo(f"error: interrupted by {_how(code)}: the partial run is in {out} ({note})",
                       err=True)  # fmt: skip
            typer.echo(str(out))
        return code
    except FleetslamError as e:  # mid-run: a plug-in failed or an output could not be written
        if runner is None:  # the scenario could not be built: the folder is left as it was
            for name in early:
                (out / name).unlink(missing_ok=True)
            raise
        typer.echo(f"error: {_one_line(str(e))}; the partial run is in {out}", err=True)
        typer.echo(str(out))
        return e.exit_code
    with signals_held():  # the work is done: a signal now changes nothing (exit 0)
        print_summary(result)
        typer.echo(str(out))
    return 0


@app.command("plugins")
def list_plugins() -> None:
    """List the SLAM and merge methods: built-ins and plug-ins, with where they come from."""
    from fleetslam.scenarios.plugins import available_methods

    for p in available_methods():
        typer.echo(f"{p.kind:<6} {p.name:<24} {p.origin}")


@app.command("scenarios")
def list_scenarios() -> None:
    """List the built-in scenarios."""
    from fleetslam.scenarios.progress import print_scenarios

    with reported():
        print_scenarios()


def _check_bind(bind: str) -> str:
    try:
        ipaddress.ip_address(bind)
    except ValueError:
        raise typer.BadParameter(
            f"give an IP address such as 127.0.0.1 (this machine only) or 0.0.0.0 (every "
            f"interface), got {bind!r}",
            param_hint="'--bind'",
        ) from None
    return bind


@app.command()
def view(
    run_dir: Path = typer.Argument(..., help="A run folder written by 'fleetslam run'."),
    web: bool = typer.Option(
        False, "--web", help="Serve rerun's web viewer (works without a display); open its URL."
    ),
    bind: str = typer.Option(
        "127.0.0.1", "--bind", callback=_check_bind, help="Address the viewer's servers listen on."
    ),
    port: int = typer.Option(
        None,
        "--port",
        parser=integer("--port", 0, 65535),
        help="Port: the web viewer's HTTP port with --web (default 9090, 0: any free port); "
        "else the native viewer's gRPC port (rerun's default 9876).",
    ),
) -> None:
    """Open a run's recording in the rerun viewer (native window, or --web in a browser)."""
    from fleetslam.scenarios.viewer import serve_web_viewer, view_recording

    with reported():
        if web:
            raise typer.Exit(serve_web_viewer(run_dir, bind, 9090 if port is None else port))
        raise typer.Exit(view_recording(run_dir, bind, port))


# --- replay / dataset (slam) ----------------------------------------------------------------
def _number_list(option: str, lo: float, hi: float, unit: str):
    """A typer ``parser`` for ``option``: comma-separated finite numbers in [lo, hi]."""
    one = number(option, lo, hi, unit=unit)

    def parse(text) -> list[float]:
        return [one(v.strip()) for v in str(text).split(",")]

    return parse


def _relations_list(text: str | None, logs: list[Path]) -> list[Path | None] | None:
    """``--relations`` as one file per log (an empty entry: none for that log); a single log's
    file whose name holds a comma is taken whole when that file exists."""
    if text is None:
        return None
    if len(logs) == 1 and Path(text).is_file():
        return [Path(text)]
    return [Path(v.strip()) if v.strip() else None for v in text.split(",")]


def _replay_summary(m: dict, relations) -> list[str]:
    lines = [
        f"scans used {m['scans_used']}, map {m['map_shape'][0]} x {m['map_shape'][1]}, "
        f"{m['slam_seconds']:.1f} s, {m['loop_closures']} loop closures, "
        f"{m['skipped_lines']} malformed lines skipped"
    ]
    if relations is not None:
        s = relations
        lines.append(
            f"relations used {s.used}: {s.trans_mean:.4f} +- {s.trans_std:.4f} m, "
            f"{s.rot_mean_deg:.3f} +- {s.rot_std_deg:.3f} deg"
        )
    return lines


@app.command()
def replay(
    logs: list[Path] = typer.Argument(
        ...,
        help="Logs: CARMEN (.log/.gz/.clf), intel_gfs .json, exp2 .dat, ROS bags (.bag, .mcap, "
        ".db3, or a ROS 2 bag folder). Two or more: each into OUT/<stem>/.",
    ),
    r: str = typer.Option(
        "20",
        "--r",
        parser=_number_list("--r", MIN_R, MAX_R, " cells/m"),
        help=f"Grid resolution, cells per metre ({MIN_R:g} <= r <= {MAX_R:g}): one for all logs "
        "or R1,R2,... one per log.",
    ),
    T: str = typer.Option(
        "2.5",
        "--T",
        parser=_number_list("--T", MIN_T, 1000, " Hz"),
        help=f"Scan rate, scans per second ({MIN_T:g} <= T <= 1000; high: use all): one for all "
        "logs or T1,T2,... one per log.",
    ),
    relations: str = typer.Option(
        None,
        "--relations",
        help="Kuemmerle relations file: one for all logs or F1,F2,... one per log (an empty "
        "entry skips a log: a.rel,,b.rel).",
    ),
    out: Path = typer.Option(..., "--out", parser=out_path, help="Output folder."),
    merge: bool = typer.Option(
        False, "--merge", help="Merge the maps as 'fleetslam merge' does into OUT/merge/."
    ),
    truth: Path = typer.Option(
        None,
        "--truth",
        help="truth.json ('fleetslam dataset split'): score the merge into "
        "OUT/merge/metrics.json (needs --merge).",
    ),
    prior: Path = typer.Option(
        None,
        "--prior",
        help="Priors YAML: map (log stem) -> {x, y, theta, sigma_xy, sigma_theta} in the first "
        "log's frame (needs --merge).",
    ),
    scan_topic: str = typer.Option("/scan", "--scan-topic", help="A bag's LaserScan topic."),
    odom_topic: str = typer.Option("/odom", "--odom-topic", help="A bag's odometry topic."),
    backend: str = typer.Option("graph", "--backend", help="'graph' (loop closure) or 'none'."),
    max_range: float = typer.Option(
        40.0,
        "--max-range",
        parser=number("--max-range", 0, 1000, lo_open=True, unit=" m"),
        help="Use returns up to this, m (0 < m <= 1000).",
    ),
    no_return_range: float = typer.Option(
        0.0,
        "--no-return-range",
        parser=number("--no-return-range", 0, 1000, unit=" m"),
        help="Trace free space this far along beams without a return, m (0: none; a run's "
        "bag: the lidar's max_range reproduces the run's SLAM).",
    ),
) -> None:
    """Run the grid SLAM on real laser logs, each at its own r and T: trajectory.tum,
    map.yaml/pgm, metrics.json (one log: in OUT; several or --merge: in OUT/<stem>/, with
    OUT/replay.json); --merge fuses the maps into OUT/merge/ (the first log's map is the
    reference), --truth scores that merge."""
    from fleetslam.scenarios.log_merge import MERGE_FOLDER, replay_logs
    from fleetslam.scenarios.progress import replay_progress

    if backend not in ("graph", "none"):
        fail(f"--backend is 'graph' or 'none', got {backend!r}")
    try:
        with reported(), new_out_dir(out):
            res = replay_logs(
                logs,
                out,
                r=r,
                T=T,
                relations=_relations_list(relations, logs),
                merge=merge,
                truth=truth,
                prior=prior,
                backend=backend,
                max_range=max_range,
                no_return_range=no_return_range,
                scan_topic=scan_topic,
                odom_topic=odom_topic,
                progress=replay_progress,
            )
    except KeyboardInterrupt as e:
        code = exit_code_of(e)
        with signals_held():
            if len(logs) == 1 and not merge:
                kept = f"the scans replayed so far are in {out} (metrics.json: interrupted)"
            else:
                kept = f"the logs mapped so far are in {out} (listed in replay.json)"
            typer.echo(f"error: interrupted by {_how(code)}: {kept}", err=True)
            typer.echo(str(out))
        raise typer.Exit(code) from None
    several = len(res.logs) > 1 or res.merge is not None
    for run in res.logs:
        lines = _replay_summary(run.result.metrics, run.result.relations)
        for line in lines:
            typer.echo(f"{run.stem}: {line}" if several else line)
    if res.merge is not None:
        m, folder = res.merge, out / MERGE_FOLDER
        merged = ", ".join(m.merged)
        typer.echo(f"merged {len(m.merged)}/{len(m.maps)} maps ({merged}) into {folder}")
        for p in m.maps:
            if not p.merged:
                typer.echo(f"  {p.name}: not merged: {p.reason}")
    if res.scores is not None:
        sc = res.scores
        typer.echo(
            f"against {truth}: {sc['successes']}/{sc['total']} maps within the success rule "
            f"({sc['success_rule']['rule']})"
        )
        for stem, s in sc["maps"].items():
            if s["reference"]:
                continue
            if s["merged"]:
                verdict = "success" if s["success"] else "FAILED"
                typer.echo(
                    f"  {stem}: {s['translation_error_m']:.3f} m, "
                    f"{s['rotation_error_deg']:.2f} deg: {verdict}"
                )
            else:
                typer.echo(f"  {stem}: not merged")
    typer.echo(f"wrote {out}")


dataset_app = typer.Typer(no_args_is_help=True, help="Build map data sets from a scenario.")
app.add_typer(dataset_app, name="dataset")


@dataset_app.command("heterogeneous")
def dataset_heterogeneous(
    scenario: str = typer.Argument(..., help="Scenario file or built-in name."),
    out: Path = typer.Option(..., "--out", parser=out_path, help="Output folder."),
    r: str = typer.Option(
        None,
        "--r",
        help=f"Resolutions, cells/m, each {MIN_R:g} <= r <= {MAX_R:g} (default 8,10,...,20).",
    ),
    T: str = typer.Option(
        None, "--T", help=f"Scan rates, Hz, each {MIN_T:g} <= T <= 100 (default 2.5,2,1.66,1.25)."
    ),
    duration: float = typer.Option(
        None,
        "--duration",
        parser=Duration,
        help=f"Override the simulated seconds (0 < S <= {MAX_DURATION:g}).",
    ),
    seed: int = typer.Option(None, "--seed", parser=Seed, help=SEED_HELP),
    robot: list[str] = typer.Option(None, "--robot", help="Only this car (repeatable)."),
    workers: int = workers_option(1, "Processes for the SLAM runs."),
) -> None:
    """Drive a scenario once at 10 Hz and build the maps M{r,T} with a table of Ns, m x n, Ct,
    ATE (the cooperative SLAM paper's Table I)."""
    from fleetslam.scenarios.dataset import RS, TS, build_heterogeneous_dataset
    from fleetslam.scenarios.progress import dataset_progress

    rs = numbers(r, "--r", MIN_R, MAX_R, " cells/m") or RS
    Ts = numbers(T, "--T", MIN_T, 100, " Hz") or TS
    with reported():
        with new_out_dir(out), dataset_progress() as update:
            res = build_heterogeneous_dataset(
                scenario,
                out,
                rs=rs,
                Ts=Ts,
                robots=robot or None,
                workers=workers,
                duration=duration,
                seed=seed,
                progress=update,
            )
    typer.echo(res.markdown_path.read_text())
    typer.echo(f"{len(res.rows)} maps, {len(res.failures)} failed; wrote {out}")


@dataset_app.command("split")
def dataset_split(
    log: Path = typer.Argument(..., help="A log (any format 'fleetslam replay' reads)."),
    parts: int = typer.Option(
        ...,
        "--parts",
        parser=integer("--parts", 1, 10_000),
        help="Number of parts: consecutive windows of equal numbers of scans (1..10000).",
    ),
    out: Path = typer.Option(
        ..., "--out", parser=out_path, help="Output folder for <stem>_part<k>.log."
    ),
    overlap: float = typer.Option(
        0.0,
        "--overlap",
        parser=number("--overlap", 0, 1e6, unit=" s"),
        help="Seconds each part shares with the one before (0..1e6).",
    ),
    max_scans: int = typer.Option(
        None,
        "--max-scans",
        parser=integer("--max-scans", 1, 10**9),
        help="Keep only the log's first scans.",
    ),
    until: float = typer.Option(
        None,
        "--until",
        parser=number("--until", 0, 1e9, lo_open=True, unit=" s"),
        help="Keep only the scans up to this many seconds after the first.",
    ),
    reference: str = typer.Option(
        "auto",
        "--reference",
        help="Write truth.json from the log's odometry: 'odometry', 'none', or 'auto' "
        "(odometry when the log's name says corrected or .gfs).",
    ),
    relations: Path = typer.Option(
        None, "--relations", help="Kuemmerle relations file: each part gets its own."
    ),
    rate: float = typer.Option(
        None,
        "--rate",
        parser=number("--rate", MIN_T, 1e6, unit=" Hz"),
        help=f"Re-stamp the scans at this rate, Hz ({MIN_T:g}..1e6; for logs whose stamps do "
        "not advance).",
    ),
    scan_topic: str = typer.Option("/scan", "--scan-topic", help="A bag's LaserScan topic."),
    odom_topic: str = typer.Option("/odom", "--odom-topic", help="A bag's odometry topic."),
) -> None:
    """Cut a log into the CARMEN logs of N robots, each re-based to start at the origin, and
    write truth.json (each part's frame in the first part's) when the odometry is a reference."""
    from fleetslam.slam.log_split import split_log

    with reported(), new_out_dir(out):
        res = split_log(
            log,
            parts,
            out,
            overlap=overlap,
            max_scans=max_scans,
            until=until,
            reference=reference,
            relations=relations,
            rate=rate,
            scan_topic=scan_topic,
            odom_topic=odom_topic,
        )
    kept = f"{res.scans_kept} of {res.scans_in_log} scans"
    restamped = f", re-stamped at {rate:g} Hz" if res.restamped else ""
    typer.echo(f"{log.name}: {kept} into {len(res.parts)} parts{restamped}")
    for part in res.parts:
        rel = f", {part.relations_count} relations" if relations is not None else ""
        typer.echo(
            f"  {part.path.name}: scans {part.first}..{part.last} ({part.scans}), "
            f"stamps {part.first_stamp}..{part.last_stamp}{rel}"
        )
    typer.echo(f"{res.reference_note}" + (f": {res.truth}" if res.truth is not None else ""))
    typer.echo(f"wrote {out}")


# --- merge (merge) --------------------------------------------------------------------------


@app.command("merge")
def merge_command(
    maps: list[str] = typer.Argument(..., help="map_server YAML files; the first is the reference"),
    out: str = typer.Option(
        ..., "--out", parser=out_path, help="folder for global.yaml, global.pgm, merge.json"
    ),
    method: str = typer.Option("feature", help="pair method: feature, histogram or baseline"),
    detector: str = typer.Option(
        None, help="feature method: kaze (default), akaze, sift, orb, superpoint (needs torch)"
    ),
    descriptor: str = typer.Option(
        None, help="feature method: sift (default), kaze, orb, akaze, superpoint"
    ),
    estimator: str = typer.Option(None, help="feature method: msac (default) or ransac"),
    model: str = typer.Option(
        None, help="feature method: rigid (default; scale from the YAMLs) or similarity"
    ),
    option: list[str] = typer.Option(
        [],
        "--option",
        "-o",
        help="a further option of the pair method as KEY=VALUE, e.g. -o ratio=0.8 "
        "(repeatable; see FeatureOptions, HistogramOptions, BaselineOptions)",
    ),
    resolution: float = typer.Option(
        None,
        parser=number("--resolution", 0.001, 10.0, unit=" m per cell"),
        help="global map resolution in metres per cell (map_server, 0.001..10); "
        "default: finest input",
    ),
    topology: str = typer.Option("auto", help="star, graph, or auto (graph for 3+ maps)"),
    seed: int = typer.Option(
        0, parser=integer("--seed", 0, MAX_SEED), help="random seed of the robust estimation"
    ),
    prior: Path = typer.Option(
        None,
        "--prior",
        help="PRIORS.yaml: map name -> {x, y, theta (or theta_deg), sigma_xy, sigma_theta "
        "(or sigma_theta_deg)}, each map frame's rough pose in the reference's frame (metres, "
        "radians): searched near first, never accepted without verification",
    ),
) -> None:
    """Merge occupancy maps into the first map's frame; writes the fused map and merge.json."""
    from fleetslam.merge.pipeline import map_names, merge_files
    from fleetslam.merge.prior import read_priors
    from fleetslam.scenarios.schema import key_values, merge_settings

    named = dict(detector=detector, descriptor=descriptor, estimator=estimator, model=model)
    with reported():
        # every option is checked here, before the output folder exists or a map is read
        given = {k: v for k, v in named.items() if v is not None} | key_values(option)
        options = merge_settings(method, topology, resolution, given)
        priors = None if prior is None else read_priors(prior, map_names(maps))
        with new_out_dir(Path(out)):
            result = merge_files(maps, out, seed=seed, options=options, priors=priors)
    merged = ", ".join(result.merged)
    typer.echo(f"merged {len(result.merged)}/{len(result.maps)} maps ({merged}) into {out}")
    for m in result.maps:
        if not m.merged:
            typer.echo(f"  {m.name}: not merged: {m.reason}")
        if m.prior is not None and m.prior.agrees is False:
            typer.echo(f"  {m.name}: {m.prior.reason}")


# --- plan (planning) ------------------------------------------------------------------------
@app.command()
def plan(
    map_yaml: Path = typer.Argument(..., help="A map_server map (YAML + PGM)."),
    start: str = typer.Option(..., "--start", help="Start X,Y[,YAW] in the map frame (m, rad)."),
    goal: str = typer.Option(
        ..., "--goal", help="Goal X,Y[,YAW] in the map frame (m, rad); YAW optional."
    ),
    out: Path = typer.Option(..., "--out", parser=out_path, help="Path JSON to write."),
    planner: str = typer.Option("rrt", "--planner", help="rrt, rrtconnect or rrtstar."),
    space: str = typer.Option("r2", "--space", help="r2, se2, reeds-shepp or dubins."),
    radius: float = typer.Option(
        0.25,
        "--radius",
        parser=number("--radius", 0, 10, lo_open=True, unit=" m"),
        help="Robot radius (m, 0 < R <= 10).",
    ),
    margin: float = typer.Option(
        0.05,
        "--margin",
        parser=number("--margin", 0, 10, unit=" m"),
        help="Extra clearance beyond the radius (m, 0..10).",
    ),
    time_limit: float = typer.Option(
        1.0,
        "--time",
        parser=number("--time", 0, 3600, lo_open=True, unit=" s"),
        help="Planning time limit (s, 0 < S <= 3600).",
    ),
    seed: int = typer.Option(
        0, "--seed", parser=integer("--seed", 0, MAX_SEED), help="OMPL random seed."
    ),
    allow_unknown: bool = typer.Option(
        False, "--allow-unknown", help="Plan through unknown cells."
    ),
) -> None:
    """Plan a collision-free path on a map with OMPL; exit 3 if none can be found."""
    from fleetslam.planning.plan import parse_pose, plan_file

    with reported():
        start_pose, goal_pose = parse_pose(start, "start"), parse_pose(goal, "goal")
        result = plan_file(
            map_yaml,
            out,
            start_pose,
            goal_pose,
            planner=planner,
            space=space,
            radius=radius,
            margin=margin,
            time_limit=time_limit,
            seed=seed,
            allow_unknown=allow_unknown,
        )
    typer.echo(
        f"{result.planner}/{result.space}: {result.length_m:.2f} m, clearance "
        f"{result.min_clearance_m:.2f} m, {result.seconds:.2f} s -> {out}"
    )


# --- sweep (experiments) --------------------------------------------------------------------
@app.command()
def sweep(
    experiment: str = typer.Argument(..., help="Experiment name (see the list in --help)."),
    out: Path = typer.Option(
        ..., "--out", parser=out_path, help="Sweep folder (case results and reports)."
    ),
    runs: int = typer.Option(
        None,
        "--runs",
        parser=integer("--runs", 1, 100_000),
        help="Monte Carlo runs (default: the experiment's).",
    ),
    workers: int = workers_option(),
    scheduler: str = scheduler_option(),
    quick: bool = typer.Option(False, "--quick", help="The reduced form (few cases)."),
) -> None:
    """Run an experiment's cases (resuming from stored results) and write its report:
    heterogeneous-maps, detectors, msac-vs-ransac, histogram-coverage, loop-closure-robustness,
    merge-methods, target-search."""
    from fleetslam.scenarios.sweep import run_sweep

    try:
        with reported(), new_out_dir(out):
            res = run_sweep(experiment, out, runs, workers, scheduler, quick)
    except KeyboardInterrupt as e:
        fail(
            f"interrupted: finished cases are kept in {out / 'cases'}; rerun to resume",
            exit_code_of(e),
        )
    typer.echo(
        f"{res.experiment}: {len(res.cases)} cases ({res.computed} computed, {res.reused} "
        f"reused, {len(res.errors)} raised); report {out / res.experiment / 'report.md'}"
    )


# --- the entry point ------------------------------------------------------------------------
def _one_line(text: str) -> str:
    return " ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _usage_error(e: UsageError) -> str:
    """click's boxed usage error as one line, with where to find help."""
    message = _one_line(e.format_message())
    ctx = getattr(e, "ctx", None)
    path = ctx.command_path if ctx is not None else "fleetslam"
    return f"{message} (see '{path} --help')"


def cli(argv: list[str] | None = None, hold_signals_at_exit: bool = False) -> int:
    """Run the command line ``argv`` (default: sys.argv[1:]) and return its exit code; every
    error is one line ``error: ...`` on stderr. SIGTERM is handled like Ctrl-C.
    ``hold_signals_at_exit``: ignore SIGINT and SIGTERM from the moment the command is done
    (``main``: the process is about to exit; an ignored signal stays ignored through the
    interpreter's shutdown, whichever thread the kernel hands it to)."""
    command = typer.main.get_command(app)
    args = sys.argv[1:] if argv is None else list(argv)
    previous = signal.signal(signal.SIGTERM, _interrupted)  # as sigterm_as_interrupt does
    try:
        return _invoke(command, args)
    finally:
        if hold_signals_at_exit:
            for sig in STOPS:
                signal.signal(sig, signal.SIG_IGN)
        else:
            signal.signal(signal.SIGTERM, previous)


def _interrupted(signum, frame):
    raise Interrupted(signum)


def _invoke(command, args: list[str]) -> int:
    """``cli``'s body: the command's exit code, every error as one line."""
    try:
        with command.make_context("fleetslam", args) as ctx:
            command.invoke(ctx)
        return 0
    except typer.Exit as e:
        return e.exit_code
    except NoArgsIsHelpError as e:  # "fleetslam" alone: its help, not an error
        typer.echo(e.ctx.get_help())
        return 0
    except UsageError as e:
        typer.echo(f"error: {_usage_error(e)}", err=True)
        return 2
    except ClickException as e:
        typer.echo(f"error: {_one_line(e.format_message())}", err=True)
        return e.exit_code
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        return 1
    except FleetslamError as e:
        typer.echo(f"error: {_one_line(str(e))}", err=True)
        return e.exit_code
    except KeyboardInterrupt as e:
        how = "SIGTERM" if exit_code_of(e) == 143 else "Ctrl-C"
        typer.echo(f"error: interrupted by {how}", err=True)
        return exit_code_of(e)
    except BrokenPipeError:  # e.g. 'fleetslam scenarios | head -1'
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


SHUTDOWN_SECONDS = 30.0  # wall s the interpreter's shutdown may take once a command is done


def main() -> None:
    """Console entry point (``fleetslam``). Once the command is done, SIGINT and SIGTERM are
    ignored until the process exits, so a signal during the interpreter's shutdown cannot turn
    the command's exit code into a death by signal (-15): it exits with its own code. As no
    signal can then cut a shutdown that hangs (a thread or a child that does not end), one that
    takes over SHUTDOWN_SECONDS is cut short, with the command's exit code."""
    try:
        code = cli(hold_signals_at_exit=True)
    except KeyboardInterrupt as e:  # a signal noted just as the command returned
        code = exit_code_of(e)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    deadline = threading.Timer(SHUTDOWN_SECONDS, os._exit, args=(code,))
    deadline.daemon = True  # not waited for: it only acts if the shutdown hangs
    deadline.start()
    sys.exit(code)


if __name__ == "__main__":
    main()
