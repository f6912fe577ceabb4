"""Terminal output of the CLI: the progress bar of a run, its summary table, scenario lists."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from importlib import import_module

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from fleetslam.scenarios.schema import builtin_scenarios, load_scenario

console = Console(stderr=True, width=None if sys.stderr.isatty() else 110)


COMPILING = "compiling numba kernels (first run only)..."

# numba kernels every grid-SLAM run compiles in its first seconds (the lidar, the SLAM front end,
# its scan matcher): while one of them has no fresh entry in numba's on-disk cache, a run is
# compiling (in this process or in its SLAM workers, which write the same cache)
FIRST_KERNELS = {
    "fleetslam.sim.lidar": ("_hit", "_cast_sweep"),
    "fleetslam.slam.grid": ("_integrate_rays",),
    "fleetslam.slam.scan_matcher": ("_splat",),
    "fleetslam.slam.correlative": ("rotated_cells", "branch_and_bound", "refine_bicubic"),
}
CHECK_EVERY = 0.5  # s of wall time between two looks at the cache
SETTLE_WALL = 2.0  # s of wall time ...
SETTLE_SIM = 1.0  # ... and simulated s without a kernel cached: compiling is over anyway
PLAIN_EVERY = 0.1  # without a terminal: a progress line every 10 % of the run ...
PLAIN_WALL = 30.0  # ... or every 30 s of wall time, whichever comes first


def uncompiled_kernels() -> list[str]:
    """The FIRST_KERNELS (module.name) that numba's on-disk cache holds no fresh entry for: they
    compile on their first call. [] when numba's internals are not as expected (then no
    compile message is shown rather than a wrong one)."""
    missing = []
    try:
        for module, names in FIRST_KERNELS.items():
            kernels = import_module(module)
            for name in names:
                if not getattr(kernels, name)._cache._cache_file._load_index():
                    missing.append(f"{module}.{name}")
    except Exception:  # a numba release that moved its cache: say nothing
        return []
    return missing


class CompileStatus:
    """Whether a run is still compiling its numba kernels: from the start while one of
    FIRST_KERNELS is not cached, until all of them are, or until no kernel got cached for
    SETTLE_WALL s of wall time and SETTLE_SIM simulated s (a run without the grid SLAM, a cache
    folder that cannot be written). ``update(t)`` at simulated time t (s) says whether it
    still is."""

    def __init__(self) -> None:
        self.pending = uncompiled_kernels()
        self.compiling = bool(self.pending)
        self.last_change = (time.monotonic(), 0.0)  # wall s, simulated s
        self.checked = time.monotonic()

    def update(self, t: float) -> bool:
        if not self.compiling:
            return False
        now = time.monotonic()
        if now - self.checked >= CHECK_EVERY:
            self.checked = now
            left = [k for k in uncompiled_kernels() if k in self.pending]
            if len(left) < len(self.pending):
                self.pending, self.last_change = left, (now, t)
            wall, sim = self.last_change
            settled = now - wall >= SETTLE_WALL and t - sim >= SETTLE_SIM
            self.compiling = bool(self.pending) and not settled
        return self.compiling


class PlainLines:
    """Progress for a stderr that is no terminal (a log file, CI, a pipe), where the rich bar
    shows nothing until the end: one plain line each time the work passes another PLAIN_EVERY
    of its total, or PLAIN_WALL s of wall time after the last line, whichever comes first."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.start = self.last = time.monotonic()
        self.marks = 1  # the next line is due at marks * PLAIN_EVERY of the total

    def due(self, done: float, total: float) -> bool:
        """Whether a line is due at ``done`` of ``total`` (the line at 100 % always is)."""
        now = time.monotonic()
        fraction = done / total + 1e-9 if total > 0 else 1.0
        if fraction < self.marks * PLAIN_EVERY and now - self.last < PLAIN_WALL:
            return False
        while self.marks * PLAIN_EVERY <= fraction:
            self.marks += 1
        self.last = now
        return True

    def print(self, text: str) -> None:
        """``text`` with the wall time since the start, as one line."""
        elapsed = time.monotonic() - self.start
        self.console.print(f"{text}, {elapsed:.0f} s elapsed", markup=False, highlight=False)


@contextmanager
def _progress(*columns):
    """A rich Progress on stderr that leaves its last line, except when the block fails with an
    error: then it vanishes, so the error stays the only line (an interrupt keeps it)."""
    with Progress(*columns, console=console, transient=False) as bar:
        try:
            yield bar
        except Exception:
            bar.live.transient = True
            bar.live.stop()
            bar.disable = True  # Progress.stop would print an empty line on a non-terminal
            raise


@contextmanager
def progress_bar(name: str, duration: float | None = None):
    """A rich progress bar over simulated time; yields ``update(t, duration, rtf)`` (t and
    duration simulated s, rtf the real-time factor). While the numba kernels compile (about
    25 s on a fresh install: CompileStatus) the bar says so, with a spinner. Without a terminal
    a plain line ``name: sim t/duration s (p %), rtf x real time, w s elapsed`` goes to stderr
    every 10 % of the run or 30 s (PlainLines)."""
    columns = [
        SpinnerColumn(finished_text=" "),
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("sim {task.completed:6.1f}/{task.total:.0f} s"),
        TextColumn("{task.fields[rtf]:5.1f}x real time"),
        TimeElapsedColumn(),
    ]
    status = CompileStatus()
    plain = None if console.is_terminal else PlainLines(console)
    with _progress(*columns) as bar:
        label = f"{name}: {COMPILING}" if status.compiling else name
        task = bar.add_task(label, total=duration or 1.0, rtf=0.0)
        if plain is not None and status.compiling:
            plain.print(f"{name}: {COMPILING}")
        last = [-1.0]

        def update(t: float, duration: float, rtf: float) -> None:
            first = last[0] < 0
            if first or t - last[0] >= 0.5 or t >= duration:  # at most every half sim second
                last[0] = t
                compiling = status.update(t)
                label = f"{name}: {COMPILING}" if compiling else name
                bar.update(task, description=label, completed=t, total=duration, rtf=rtf)
            if plain is not None and plain.due(t, duration):
                percent = 100 * t / duration if duration > 0 else 100.0
                plain.print(
                    f"{name}: sim {t:.1f}/{duration:g} s ({percent:.0f} %), {rtf:.1f}x real time"
                )

        update.bar, update.task, update.status = bar, task, status  # for tests and callers
        yield update


@contextmanager
def replay_progress(name: str):
    """A rich progress bar over the scans of a log; yields ``update(done, total)``."""
    columns = [
        SpinnerColumn(finished_text=" "),
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("scans"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    ]
    with _progress(*columns) as bar:
        task = bar.add_task(f"replay {name}: reading the log", total=None)
        state = {"started": False, "last": 0.0}

        def update(done: int, total: int) -> None:
            now = time.monotonic()
            if not state["started"] or done >= total or now - state["last"] >= 0.1:
                state["started"], state["last"] = True, now
                bar.update(task, description=f"replay {name}", completed=done, total=total)

        yield update


@contextmanager
def dataset_progress():
    """Rich progress bars for ``build_heterogeneous_dataset``: the drive (simulated seconds),
    then the maps M{r,T} (one per robot, r and T); yields ``update(stage, done, total)`` with
    stage ``"drive"`` or ``"maps"``."""
    columns = [
        SpinnerColumn(finished_text=" "),
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[count]}"),
        TimeElapsedColumn(),
    ]
    with _progress(*columns) as bar:
        tasks: dict[str, int] = {}
        last = {"t": 0.0}
        labels = {"drive": "driving the scenario", "maps": "building the maps M{r,T}"}

        def update(stage: str, done: float, total: float) -> None:
            if stage not in tasks:
                for other in tasks.values():  # the previous stage is over
                    bar.update(other, completed=bar.tasks[other].total)
                label = f"{labels.get(stage, stage)} ({COMPILING})"
                tasks[stage] = bar.add_task(label, total=total, count="")
            now = time.monotonic()
            if done >= total or now - last["t"] >= 0.1 or done == 0:
                last["t"] = now
                count = f"{done:.1f}/{total:g} s" if stage == "drive" else f"{done:g}/{total:g}"
                if done > 0:
                    bar.update(tasks[stage], description=labels.get(stage, stage))
                bar.update(tasks[stage], completed=done, total=total, count=count)

        yield update


def _num(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def print_summary(result) -> None:
    """Per-robot summary of a run (SLAM, merge, faults), the plan, and the real-time factor."""
    m = result.metrics
    merge = m.get("merge", {}).get("robots", {})
    title = (
        f"{m['scenario']}  seed {m['seed']}  {m['sim_seconds']:.1f} s simulated in "
        f"{m['wall_seconds']:.1f} s = {m['realtime_factor']:.1f}x real time"
        + ("  (INTERRUPTED)" if m["interrupted"] else "")
    )
    table = Table(
        title=title,
        caption="r cells/m, T Hz, Ns scans used, bumps = wall collisions, "
        "merge errors against the true frames, omega = acceptance index",
    )
    for c in (  # fmt: skip
        "robot",
        "r",
        "T",
        "Ns",
        "ATE m",
        "loops",
        "bumps",
        "merged",
        "rot deg",
        "trans m",
        "omega",
    ):
        table.add_column(c)
    for name, r in m["robots"].items():
        g = merge.get(name, {})
        merged = "-" if not g else ("yes" if g.get("merged") else "no")
        table.add_row(
            name,
            _num(r.get("r"), "g"),
            _num(r.get("T"), "g"),
            _num(r.get("scans_used"), "d"),
            _num(r.get("ate_rmse_m"), ".3f"),
            _num(r.get("loop_closures"), "d"),
            str(r["collisions"]),
            merged,
            _num(g.get("rotation_error_deg"), ".2f"),
            _num(g.get("translation_error_m"), ".3f"),
            _num(g.get("acceptance_index"), ".3f"),
        )
    console.print(table)
    if "plan" in m:
        p = m["plan"]
        if p["found"]:
            console.print(
                f"plan for {p['robot']}: {p['length_m']:.1f} m in {p['seconds']:.2f} s; "
                f"reached goal: {'yes' if p['reached_goal'] else 'no'} "
                f"(final error {p['final_error_m']:.2f} m, {p['collisions']} collisions)"
            )
        else:
            why = p["failure"] or "the car was never placed on a global map"
            console.print(f"plan for {p['robot']}: not found ({why})")
    for event in m.get("events", []):
        console.print(f"event at {event['at_s']:.1f} s: {event['robot']} {event['kind']}")


def print_scenarios() -> None:
    """Table of the built-in scenarios."""
    table = Table(title="built-in scenarios")
    for c in ("name", "world", "robots", "duration s"):
        table.add_column(c)
    for name, path in sorted(builtin_scenarios().items()):
        spec, _ = load_scenario(str(path))
        world = spec.world.floorplan or spec.world.map or f"{len(spec.world.walls)} walls"
        table.add_row(name, world, str(len(spec.robots)), f"{spec.duration:g}")
    Console().print(table)
