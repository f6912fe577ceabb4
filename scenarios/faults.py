"""Faults and bad conditions of a run, all in one place: late joiners (parked and silent until
they join), lidar dropout bursts, lost links and late map updates to the merger, and kidnapping.

``CarFaults`` answers what a car's faults do to its data at a time (is it on, is its lidar blind,
has its map reached the merger); ``FaultSchedule`` applies the scheduled events to the simulation
once each, at their time (a joiner starts its route, a kidnapped car is carried off).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleetslam.scenarios.schema import FaultSpec, RobotSpec
from fleetslam.scenarios.world import driver_for
from fleetslam.sim.world import Simulation


@dataclass
class CarFaults:
    """One car's faults: ``join_at`` s (parked and silent until then) and its FaultSpec."""

    join_at: float = 0.0
    spec: FaultSpec = field(default_factory=FaultSpec)
    blind_scans: int = 0

    @classmethod
    def of(cls, robot: RobotSpec) -> CarFaults:
        return cls(robot.join_at, robot.faults)

    @property
    def late_joiner(self) -> bool:
        return self.join_at > 0

    def joined(self, t: float) -> bool:
        return t >= self.join_at - 1e-9

    def blind(self, t: float) -> bool:
        """Inside a lidar dropout burst at time ``t`` (s)."""
        b = self.spec.dropout_bursts
        return b is not None and t >= b.first and (t - b.first) % b.every < b.duration

    def seen_ranges(self, t: float, ranges: np.ndarray) -> np.ndarray:
        """The ranges (m) the car's SLAM gets at ``t``: none during a dropout burst."""
        if not self.blind(t):
            return ranges
        self.blind_scans += 1
        return np.full_like(ranges, np.nan)

    def link_up(self, t: float) -> bool:
        lost = self.spec.link_lost_at
        return lost is None or t < lost

    def arrived(self, sent_at: float, t: float) -> bool:
        """A map sent at ``sent_at`` has reached the merger by ``t`` (``map_delay`` s late)."""
        return sent_at + self.spec.map_delay <= t + 1e-9

    def metrics(self) -> dict:
        """What the car's faults did (empty when it had none)."""
        out = {}
        if self.late_joiner:
            out["joined_at_s"] = self.join_at
        if self.spec.dropout_bursts is not None:
            out["blind_scans"] = self.blind_scans
        if self.spec.link_lost_at is not None:
            out["link_lost_at_s"] = self.spec.link_lost_at
        if self.spec.map_delay > 0:
            out["map_delay_s"] = self.spec.map_delay
        return out


@dataclass
class FaultEvent:
    """Something that happened to a car: ``kind`` (join, kidnap, link_lost), at ``t`` s."""

    kind: str
    robot: str
    t: float
    message: str


class FaultSchedule:
    """The scheduled events of a scenario's cars, each applied once when its time comes."""

    def __init__(self, robots: list[RobotSpec]):
        self.robots = robots
        self.done: set[tuple[str, str]] = set()

    def apply(self, t: float, sim: Simulation) -> list[FaultEvent]:
        """Apply the events due by ``t`` (s) to ``sim``; returns them."""
        events = []
        for spec in self.robots:
            name, kidnap, lost = spec.name, spec.faults.kidnap, spec.faults.link_lost_at
            if spec.join_at > 0 and self._due("join", name, t, spec.join_at):
                sim.set_driver(name, driver_for(spec))
                events.append(FaultEvent("join", name, t, "joined the team"))
            if kidnap is not None and self._due("kidnap", name, t, kidnap.at):
                try:  # the target was checked against the walls; another car may stand there
                    sim.teleport(name, np.array(kidnap.to, float))
                    message = f"carried to {list(kidnap.to)}"
                except ValueError as e:
                    message = f"not carried off: {e}"
                events.append(FaultEvent("kidnap", name, t, message))
            if lost is not None and self._due("link_lost", name, t, lost):
                events.append(
                    FaultEvent("link_lost", name, t, "its map no longer reaches the merger")
                )
        return events

    def _due(self, kind: str, robot: str, t: float, at: float) -> bool:
        if (kind, robot) in self.done or t < at:
            return False
        self.done.add((kind, robot))
        return True
