"""The recording: rows held and sent in batches give the same content (entities, sim_time stamps,
values) as one log call a row, in a hand-made sequence and in a short run."""

from __future__ import annotations

import functools
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

import fleetslam.scenarios.runner as runner_module
from fleetslam.scenarios import recording
from fleetslam.scenarios.recording import Recording
from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import load_scenario

WALL_CLOCK = {"rerun.controls.RowId", "log_time", "log_tick"}  # differ run to run


def content(rrd: Path) -> dict:
    """By (entity, static): the sorted rows (sim_time ns, {component: values}) of a recording,
    without the row ids and the wall-clock timelines."""
    rows = defaultdict(list)
    for chunk in RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in WALL_CLOCK]
        columns = {
            n: batch.column(n).cast(pa.int64()) if n == "sim_time" else batch.column(n)
            for n in names
        }
        for i in range(batch.num_rows):
            row = {n: column[i].as_py() for n, column in columns.items()}
            row = {n: v for n, v in row.items() if v is not None}  # a component not logged
            rows[(str(chunk.entity_path), chunk.is_static)].append(row)
    return {key: sorted(r, key=repr) for key, r in rows.items() if key[0] != "/__properties"}


def log_a_sequence(path: Path, batch: bool) -> None:
    """Turns (one without returns), odometry and estimates of two cars over 12 s, with rows
    sent on the way (BATCH_SECONDS) and at close."""
    rec = Recording(path, ["a", "b"], batch=batch)
    rec.start(np.array([[0.0, 0.0, 4.0, 0.0]]))
    rng = np.random.default_rng(0)
    for step in range(120):
        t = 0.1 * step
        rec.set_time(t)
        for name in ("a", "b"):
            pose = rng.normal(size=3)
            scan = np.zeros((0, 2)) if step == 7 else rng.normal(size=(rng.integers(1, 50), 2))
            rec.turn(name, pose, scan)
            if step % 5 == 0:
                rec.odometry(name, pose + 0.1, 0.5 + t, 0.01 * step)
            if step % 3 == 0:
                rec.estimate(name, pose - 0.1, 0.02 * step)
        if step == 60:
            rec.event("a", "kidnapped", "WARN")
    rec.close()


def test_batched_rows_are_the_logged_rows(tmp_path):
    for batch in (False, True):
        log_a_sequence(tmp_path / f"{batch}.rrd", batch)
    logged, batched = content(tmp_path / "False.rrd"), content(tmp_path / "True.rrd")
    assert logged == batched
    assert len(logged[("/world/a/scan", False)]) == 120
    assert len(logged[("/metrics/slam_error_m/a", False)]) == 40
    assert {"Points3D:positions", "sim_time"} <= set(logged[("/world/b/scan", False)][0])


def test_a_short_run_records_the_same_with_and_without_batches(tmp_path, monkeypatch):
    spec, path = load_scenario("office_3qcars", duration=2.5)
    monkeypatch.setattr(recording, "BATCH_SECONDS", 1.0)  # several batches in 2.5 s
    for batch in (False, True):
        monkeypatch.setattr(runner_module, "Recording", functools.partial(Recording, batch=batch))
        run_scenario(spec, tmp_path / f"{batch}", path.parent, slam_workers=0)
    logged, batched = (content(tmp_path / f"{b}" / "recording.rrd") for b in (False, True))
    assert logged == batched
    assert len(logged[("/world/qcar1/pose", False)]) == 25  # 10 Hz for 2.5 s
