"""What the simulated sensors give: one reading of every vehicle, stamped (:class:`Sample`)."""
from __future__ import annotations

from typing import NamedTuple


class Sample(NamedTuple):
    """One sensor's reading of every vehicle: ``sensor`` imu, sonar, odom or motors; ``stamp_ns`` the
    simulated time it was taken; ``values`` sonar (N,) [m]; imu (q (N,4), rates (N,3), specific force
    (N,3)); odom (position (N,3), q (N,4), body velocity (N,3), body rates (N,3)); motors (N,4) [rad/s]."""

    sensor: str
    stamp_ns: int
    values: object
