"""Plug-ins that break, for the tests: the testbed must name them, not print a traceback."""

from __future__ import annotations


class ExplodingSlam:
    """A SLAM method whose ``add_scan`` raises after ``after`` scans."""

    def __init__(self, r: float, T: float, after: int = 5):
        self.after, self.seen = after, 0

    def add_scan(self, stamp, scan, odometry) -> None:
        self.seen += 1
        if self.seen > self.after:
            raise RuntimeError("the plug-in gave up")

    def map(self):
        return None

    def trajectory(self):
        return [], []


class NotASlam:
    """Has no ``add_scan``: does not follow the protocol."""

    def __init__(self, r: float, T: float):
        pass
